"""Bad actions are refused without side effects; out-of-range ones are clipped; no action breaks the sim."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from .conftest import SCENARIOS, make


def _snapshot(env) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    b = env.batch
    return [a.copy() for a in (b.physics.x, b.physics.v, b.forces, b.obs, b.achieved, b.desired, b.hold)]


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (
            np.array([0.1, np.nan, 0.2, 0.0, 0.0, 0.0], dtype=np.float32),
            r"action\[1\] \(probe 0 tangential t1\)",
        ),
        (
            np.array([0.1, 0.0, 0.2, np.inf, 0.0, 0.0]),
            r"action\[3\] \(probe 1 normal\) = inf: must be finite",
        ),
        (np.array([-np.inf, 0, 0, 0, 0, 0], dtype=np.float32), r"action\[0\] \(probe 0 normal\) = -inf"),
        (np.zeros(5, dtype=np.float32), r"shape \(5,\), expected \(6,\)"),
        (np.zeros((1, 6), dtype=np.float32), r"shape \(1, 6\), expected \(6,\)"),
        (np.float32(0.5), r"shape \(\), expected \(6,\)"),
        (np.zeros(6, dtype=bool), "dtype bool is not a real number type"),
        (np.zeros(6, dtype=np.complex64), "dtype complex64 is not a real number type"),
        (np.array(["a"] * 6), "is not a real number type"),
        (np.array([None] * 6), "dtype object is not a real number type"),
    ],
)
def test_bad_action_raises_and_changes_nothing(action: np.ndarray, message: str) -> None:
    """ValueError names the element and why; the env state is untouched and the next step works."""
    env = make("stomach")  # 2 probes x 3 components: every component name is reachable
    env.reset(seed=0)
    env.step(np.full(6, 0.5, dtype=np.float32))
    before = _snapshot(env)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    assert all(np.array_equal(a, b) for a, b in zip(before, _snapshot(env), strict=True))
    obs, reward, *_ = env.step(np.full(6, 0.5, dtype=np.float32))
    assert np.isfinite(obs["observation"]).all() and np.isfinite(reward)


def test_bad_action_then_valid_step_equals_a_clean_run() -> None:
    """A refused action leaves no trace: the following trajectory equals one that never saw it."""
    env_a, env_b = make(), make()
    for env in (env_a, env_b):
        env.reset(seed=5)
    with pytest.raises(ValueError):
        env_a.step(np.array([np.nan, 0.0], dtype=np.float32))
    a = np.array([0.3, 0.9], dtype=np.float32)
    assert np.array_equal(env_a.step(a)[0]["observation"], env_b.step(a)[0]["observation"])


def test_integer_and_float64_actions_are_accepted() -> None:
    """Any real dtype of the right shape works; values are taken as they are."""
    env = make()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1, 0]))
    assert not info["action_clipped"]
    _, _, _, _, info = env.step([0.5, 0.25])
    assert not info["action_clipped"]


def test_out_of_range_action_is_clipped_and_reported() -> None:
    """A finite action outside [-1, 1] acts exactly like its clipped value, with action_clipped set."""
    env_a, env_b = make(), make()
    env_a.reset(seed=1)
    env_b.reset(seed=1)
    obs_a, r_a, _, _, info_a = env_a.step(np.array([3.0, -7.5], dtype=np.float32))
    obs_b, r_b, _, _, info_b = env_b.step(np.array([1.0, -1.0], dtype=np.float32))
    assert info_a["action_clipped"] and not info_b["action_clipped"]
    assert np.array_equal(obs_a["observation"], obs_b["observation"]) and r_a == r_b
    assert np.linalg.norm(env_a.batch.forces, axis=-1).max() == pytest.approx(
        env_a.task.scene.probes.max_force_n
    )


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_random_and_extreme_actions_never_give_non_finite_observations(scenario: str) -> None:
    """2,000 steps per scene of uniform-random actions and of every corner of the box, each corner held
    for 5 steps, episodes of 200 steps (past max_steps: the raw env has no time limit): always finite,
    never unstable."""
    env = make(scenario)
    dim = env.action_space.shape[0]
    corners = np.array(list(itertools.product([-1.0, 1.0], repeat=dim)), dtype=np.float32)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for t in range(2000):
        if t % 200 == 0:
            env.reset()
        if (t // 200) % 2:
            action = corners[(t // 5) % len(corners)]
        else:
            action = rng.uniform(-1, 1, dim).astype(np.float32)
        obs, reward, terminated, _, info = env.step(action)
        assert np.isfinite(obs["observation"]).all() and np.isfinite(obs["achieved_goal"]).all()
        assert np.isfinite(reward) and obs in env.observation_space
        assert not info["unstable"] and not terminated
