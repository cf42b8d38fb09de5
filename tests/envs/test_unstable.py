"""Divergence is an outcome: the episode terminates with info["unstable"], a bounded penalty, finite obs."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from cavity_env.envs import REWARD_TERMS

from .conftest import make

HUGE_FORCE = {"probes.max_force_n": 1e6, "goal.force_fraction_range": [0.0, 0.0], "goal.min_goal_m": 0.0}
"""Goals at rest (so goal sampling is fine), but a full push of 1 MN tears the mesh apart."""
HUGE_DT = {
    "simulation.dt_s": 0.02,
    "simulation.allow_unstable_dt": True,
    "goal.force_fraction_range": [0.0, 0.0],
    "goal.min_goal_m": 0.0,
}
"""Five times the stable RK4 step: the exact rest state survives, any force explodes."""


@pytest.mark.parametrize("overrides", [HUGE_FORCE, HUGE_DT], ids=["huge_force", "huge_dt"])
def test_unstable_step_terminates_with_finite_observation(overrides: dict) -> None:
    """The diverging step returns the last finite observation, terminated, with the penalty term."""
    env = make(**overrides)
    env.reset(seed=0)
    last, *_ = env.step(np.zeros(2, dtype=np.float32))
    obs, reward, terminated, truncated, info = env.step(np.ones(2, dtype=np.float32))
    assert info["unstable"] and terminated and not truncated
    assert all(np.isfinite(v).all() for v in obs.values())
    assert all(np.array_equal(obs[k], last[k]) for k in obs)
    assert info["reward_unstable"] == -env.task.scene.reward.unstable_penalty
    assert not info["is_success"] and info["reward_success"] == 0.0
    assert reward == sum(info[f"reward_{n}"] for n in REWARD_TERMS)
    assert np.isfinite(reward) and reward >= -env.task.scene.reward.unstable_penalty - 10.0  # bounded
    assert np.isfinite(info["shape_error"]) and np.isfinite(info["volume_ratio"])
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
    # stepping on without a reset is an error that says so, and changes nothing; a reset starts anew
    before = env.unwrapped.batch.physics.x.copy()
    with pytest.raises(ResetNeeded, match=r"terminated .*diverged"):
        env.step(np.ones(2, dtype=np.float32))
    assert np.array_equal(env.unwrapped.batch.physics.x, before)
    env.reset(seed=1)
    obs, _, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert not terminated and not info["unstable"] and np.isfinite(obs["observation"]).all()


def test_goal_sampling_divergence_is_a_clear_error() -> None:
    """A goal whose own forces diverge is a scene error, raised at reset with what to change."""
    env = make(**{"simulation.dt_s": 0.02, "simulation.allow_unstable_dt": True})
    with pytest.raises(RuntimeError, match=r"goal sampling diverged.*lower \[probes\] max_force_n"):
        env.reset(seed=0)


def test_observation_out_of_bounds_counts_as_unstable() -> None:
    """A state whose scaled observation would leave the declared Box is treated as diverged."""
    env = make(
        **{"goal.displacement_scale_m": 1e-9, "goal.force_fraction_range": [0.0, 0.0], "goal.min_goal_m": 0.0}
    )
    env.reset(seed=0)
    obs, _, terminated, _, info = env.step(np.ones(2, dtype=np.float32))
    assert info["unstable"] and terminated
    assert obs in env.observation_space


def test_a_goal_beyond_the_observation_bound_is_refused() -> None:
    """A length scale so small that a settled goal overflows the bound is an error naming the key."""
    env = make(**{"goal.displacement_scale_m": 1e-9})
    with pytest.raises(RuntimeError, match=r"raise \[goal\] displacement_scale_m"):
        env.reset(seed=0)
