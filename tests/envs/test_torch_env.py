"""A scene on the torch backend runs the env unchanged and agrees with the NumPy reference to round-off."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from tests.envs.conftest import make


def test_sphere_rollout_on_torch_equals_the_reference() -> None:
    """Seeded reset (goal settling included, in float64 here: its default float32 would add float32
    round-off to the goals) and six steps: the float64 state to round-off, the float32 observations and
    goals to a float32 rounding, the rewards and the outcome flags alike."""
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (6, 2)).astype(np.float32)
    runs = {}
    for backend in ("numpy", "torch"):
        env = make("sphere", overrides={"simulation.backend": backend, "goal.settle_dtype": "float64"})
        assert env.action_space.shape == actions.shape[1:]
        obs, _ = env.reset(seed=3)
        states, observations, rewards = [env.batch.physics.x.copy()], [obs], []
        for a in actions:
            obs, reward, terminated, truncated, info = env.step(a)
            states.append(env.batch.physics.x.copy())
            observations.append(obs)
            rewards.append((reward, terminated, truncated, info["unstable"]))
        runs[backend] = (np.array(states), observations, rewards, env.batch.desired.copy())
    (x_ref, obs_ref, rew_ref, goal_ref), (x_t, obs_t, rew_t, goal_t) = runs["numpy"], runs["torch"]
    assert np.max(np.abs(x_ref[-1] - x_ref[0])) > 1e-4  # the probes moved the surface
    scale = np.max(np.abs(x_ref - x_ref[0]))
    assert np.max(np.abs(x_t - x_ref)) <= 1e-12 * scale
    for a, b in zip(obs_ref, obs_t, strict=True):
        for key in a:
            np.testing.assert_allclose(
                b[key], a[key], rtol=0, atol=4 * np.finfo(np.float32).eps * np.abs(a[key]).max()
            )
    np.testing.assert_allclose(
        goal_t, goal_ref, rtol=0, atol=4 * np.finfo(np.float32).eps * np.abs(goal_ref).max()
    )
    for (r, *flags), (s, *flags_t) in zip(rew_ref, rew_t, strict=True):
        assert r == pytest.approx(s, rel=1e-5, abs=1e-6) and flags == flags_t
