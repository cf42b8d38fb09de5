"""Seeded episodes are bit-identical; different seeds give different goals; observations are sane."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import SCENARIOS, make, rollout


def _same(a: object, b: object) -> bool:
    """Exact (bitwise for floats) equality of nested tuples/dicts/arrays."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        x, y = np.asarray(a), np.asarray(b)
        return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_seeded_trajectories_are_bit_identical(scenario: str) -> None:
    """Goals, probe sites, observations, rewards and infos repeat exactly, across envs too."""
    env_a, env_b = make(scenario), make(scenario)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(12, env_a.action_space.shape[0]))
    actions = actions.astype(np.float32)
    first = rollout(env_a, 7, actions)
    assert _same(first, rollout(env_b, 7, actions))
    rollout(env_a, 99, actions)  # another episode in between must not leak into the next
    assert _same(first, rollout(env_a, 7, actions))


def test_reset_without_seed_continues_the_stream() -> None:
    """reset() without a seed draws a new episode from the same generator, reproducibly."""
    env_a, env_b = make(), make()
    for env in (env_a, env_b):
        env.reset(seed=3)
    goals_a = [env_a.reset()[0]["desired_goal"] for _ in range(3)]
    goals_b = [env_b.reset()[0]["desired_goal"] for _ in range(3)]
    assert all(np.array_equal(a, b) for a, b in zip(goals_a, goals_b, strict=True))
    assert not np.array_equal(goals_a[0], goals_a[1])


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_goals_and_sites_differ_across_seeds(scenario: str) -> None:
    """Each seed draws its own goal (and, for sampled placement, its own probe sites)."""
    env = make(scenario)
    goals, sites = [], []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        goals.append(obs["desired_goal"])
        sites.append(tuple(env.batch.sites[0]))
    for i in range(4):
        for j in range(i + 1, 4):
            assert not np.array_equal(goals[i], goals[j])
    assert len(set(sites)) > 1


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_observations_finite_float32_and_not_constant(scenario: str) -> None:
    """Every part of the observation moves under random pushes, and stays finite float32."""
    env = make(scenario)
    obs, _ = env.reset(seed=0)
    seen = [obs]
    rng = np.random.default_rng(1)
    for _ in range(15):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        seen.append(obs)
    for key in ("observation", "achieved_goal", "desired_goal"):
        values = np.stack([o[key] for o in seen])
        assert values.dtype == np.float32
        assert np.isfinite(values).all()
    obs_values = np.stack([o["observation"] for o in seen])
    assert np.ptp(obs_values, axis=0).max() > 0.05  # the state moves
    assert np.std(np.stack([o["achieved_goal"] for o in seen])) > 1e-3
    # scaled to order 1: neither vanishing nor huge
    assert 0.05 < np.abs(obs_values).max() < 50.0
