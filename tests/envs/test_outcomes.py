"""One rule for every outcome: a step returns finite values with honest flags, or raises before it
changes anything.

Each class of failure a user met is here: an integrator that gives up (an outcome of that env alone),
refusals that must leave no trace (bad actions, bad seeds, an autoreset whose goal cannot be
settled), stepping an ended episode, rewards that must stay finite, ``compute_reward`` inputs. The
hypothesis test at the end drives random scene overrides, actions, seeds and call orders and checks
the rule itself.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cavity_env.envs import CavityReachEnv, CavityReachVectorEnv
from cavity_env.scene import SceneError

GAVE_UP = {
    "simulation.integrator": "adaptive_rk",
    "simulation.options": {"max_steps": 2, "rtol": 1e-9, "atol": 1e-12},
    "probes.max_force_n": 50.0,
    "goal.force_fraction_range": [0.0, 0.0],
    "goal.min_goal_m": 0.0,
}
"""An adaptive scheme allowed two internal steps: at rest it needs one, a 50 N push far more."""


def _state(env: Any) -> tuple[Any, ...]:
    """What a refused call must leave as it was."""
    b = env.batch
    return (b.physics.x.copy(), b.physics.v.copy(), b.obs.copy(), b.desired.copy(), b.hold.copy())


def _same(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_an_integrator_that_gives_up_ends_that_env_alone() -> None:
    """The adaptive step limit raises inside the physics; the env reports it as divergence (finite
    observation, bounded penalty, terminated), and in a batch only the env that pushed is affected:
    the others equal their single envs bit for bit."""
    single = CavityReachEnv(overrides=GAVE_UP)
    single.reset(seed=0)
    rest_obs, reward, terminated, _, info = single.step(np.zeros(2, dtype=np.float32))
    assert not info["unstable"] and not terminated
    obs, reward, terminated, _, info = single.step(np.ones(2, dtype=np.float32))
    assert info["unstable"] and terminated and np.isfinite(reward)
    assert all(np.isfinite(v).all() for v in obs.values())
    assert np.array_equal(obs["achieved_goal"], rest_obs["achieved_goal"])  # the failed step was not applied

    vec = CavityReachVectorEnv(3, overrides=GAVE_UP, autoreset_mode=AutoresetMode.SAME_STEP)
    vec.reset(seed=0)
    action = np.zeros((3, 2), dtype=np.float32)
    action[1] = 1.0
    _, _, terminated, _, infos = vec.step(action)
    assert terminated.tolist() == [False, True, False]
    assert infos["final_info"]["unstable"].tolist() == [False, True, False]
    for b in (0, 2):
        alone = CavityReachEnv(overrides=GAVE_UP)
        alone.reset(seed=b)
        obs_b, *_ = alone.step(action[b])
        assert np.array_equal(vec.batch.obs[b], obs_b["observation"])


def test_stepping_an_ended_or_never_reset_env_is_an_error_that_says_so() -> None:
    """Before the first reset and after termination: ResetNeeded, and nothing changes."""
    env = CavityReachEnv(
        overrides={"probes.max_force_n": 1e6, "goal.force_fraction_range": [0.0, 0.0], "goal.min_goal_m": 0.0}
    )
    with pytest.raises(ResetNeeded, match="not reset yet"):
        env.step(np.zeros(2, dtype=np.float32))
    env.reset(seed=0)
    *_, terminated, _, info = env.step(np.ones(2, dtype=np.float32))
    assert terminated and info["unstable"]
    before = _state(env)
    with pytest.raises(ResetNeeded, match="terminated"):
        env.step(np.zeros(2, dtype=np.float32))
    assert _same(before, _state(env))


@pytest.mark.parametrize("seed", [[1, "a", 3], [1, 2.5, 3], [1, -4, 3], [1, True, 3], "12", 1.5, -1])
def test_a_refused_vector_reset_leaves_no_trace(seed: Any) -> None:
    """Bad seeds are refused before any env is reseeded (env 0's stream included)."""
    vec = CavityReachVectorEnv(3)
    vec.reset(seed=7)
    streams = [r.bit_generator.state for r in vec.env_np_random]
    before = _state(vec)
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=seed)
    assert [r.bit_generator.state for r in vec.env_np_random] == streams
    assert _same(before, _state(vec))


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_an_autoreset_that_cannot_settle_its_goal_is_atomic(mode: AutoresetMode, monkeypatch: Any) -> None:
    """If the autoreset's goal settling raises inside step(), nothing of that step is committed:
    physics, counters and streams are as before, and the next step can succeed."""
    vec = CavityReachVectorEnv(2, autoreset_mode=mode, overrides={"episode.max_steps": 2})
    vec.reset(seed=0)
    zero = np.zeros((2, 2), dtype=np.float32)
    vec.step(zero)
    if mode is AutoresetMode.NEXT_STEP:
        vec.step(zero)  # ends the episodes; the next step resets them
    before = (_state(vec), vec.elapsed_steps, [r.bit_generator.state for r in vec.env_np_random])
    task = vec.task

    def diverges(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("goal sampling diverged (injected)")

    monkeypatch.setattr(type(task), "sample_episodes", diverges)
    with pytest.raises(RuntimeError, match="injected"):
        vec.step(zero)
    after = (_state(vec), vec.elapsed_steps, [r.bit_generator.state for r in vec.env_np_random])
    assert _same(before[0], after[0]) and np.array_equal(before[1], after[1]) and before[2] == after[2]
    monkeypatch.undo()
    vec.step(zero)
    assert (vec.elapsed_steps <= vec.max_episode_steps).all()


def test_a_refused_single_reset_keeps_the_generator() -> None:
    """A reset that fails while sampling (a goal that diverges) leaves the episode and stream intact."""
    env = CavityReachEnv()
    env.reset(seed=1)
    state, before = env.np_random.bit_generator.state, _state(env)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-3)
    assert env.np_random.bit_generator.state == state and _same(before, _state(env))


def test_compute_reward_validates_its_inputs() -> None:
    """Shapes, finiteness and the info's form are checked, with messages that name the problem."""
    env = CavityReachEnv()
    obs, info = env.reset(seed=0)
    ag, dg = obs["achieved_goal"], obs["desired_goal"]
    assert np.isfinite(env.compute_reward(ag, dg, info))
    with pytest.raises(ValueError, match=r"desired_goal.*shape"):
        env.compute_reward(ag, dg[:-1], info)
    with pytest.raises(ValueError, match=r"achieved_goal.*last axis"):
        env.compute_reward(ag[:-3], dg[:-3], info)
    with pytest.raises(ValueError, match=r"achieved_goal.*finite"):
        env.compute_reward(np.full_like(ag, np.nan), dg, info)
    with pytest.raises(TypeError, match="info"):
        env.compute_reward(ag, dg, 3)
    with pytest.raises(ValueError, match="action_effort"):
        env.compute_reward(ag, dg, {"action_effort": "lots"})
    batch = np.stack([ag, dg])
    assert env.compute_reward(batch, batch[::-1], [info, info]).shape == (2,)


@pytest.mark.parametrize(
    "overrides",
    [
        {"reward.goal_distance_weight": 1e300},
        {"reward.success_bonus": float("inf")},
        {"goal.success_threshold_m": 5e-324},
        {"reward.effort_weight": -1.0},
    ],
)
def test_reward_settings_that_could_overflow_are_refused_at_load(overrides: dict) -> None:
    """Rewards are finite by construction: weights and the threshold are bounded at load."""
    with pytest.raises(SceneError, match="allowed"):
        CavityReachEnv(overrides=overrides)


OVERRIDES = st.fixed_dictionaries(
    {},
    optional={
        "material.ks": st.floats(1e-2, 1e5),
        "material.ks_shape": st.floats(0.0, 1e4),
        "probes.max_force_n": st.floats(1e-3, 1e6),
        "probes.friction_coefficient": st.floats(0.0, 1.0),
        "simulation.dt_s": st.floats(1e-4, 0.05),
        "simulation.allow_unstable_dt": st.booleans(),
        "reward.goal_distance_weight": st.floats(0.0, 1e6),
        "reward.unstable_penalty": st.floats(0.0, 1e6),
        "episode.max_steps": st.integers(1, 6),
    },
)
ACTION_VALUES = st.one_of(st.floats(-1e9, 1e9), st.sampled_from([float("nan"), float("inf"), -1e30]))
"""Action components: ordinary, huge, non-finite."""
CALLS = st.lists(
    st.one_of(
        st.tuples(st.just("step"), st.lists(ACTION_VALUES, min_size=2)),
        st.tuples(st.just("reset"), st.one_of(st.none(), st.integers(-2, 2**40), st.text(max_size=2))),
    ),
    max_size=8,
)


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(overrides=OVERRIDES, calls=CALLS)
def test_fuzz_every_call_returns_honest_finite_values_or_raises_without_a_trace(
    overrides: dict[str, Any], calls: list[tuple[str, Any]]
) -> None:
    """Random scenes, actions (huge, NaN, wrong length), seeds and call orders: each call either
    returns finite values in their spaces with honest flags, or raises a clear error (SceneError,
    ValueError, TypeError, ResetNeeded, RuntimeError for an unreachable goal) and changes nothing."""
    try:
        # Gymnasium's passive checker keeps the first reset's output to compare with the first step's
        # and fails on its own (a TypeError after our step ran) when that first reset was refused.
        env = gym.make("CavityReach-v0", overrides=overrides, disable_env_checker=True)
    except (SceneError, ValueError):
        return
    base = env.unwrapped
    for name, arg in calls:
        before = _state(base)
        try:
            if name == "reset":
                obs, info = env.reset(seed=arg)
                assert not info["unstable"]
            else:
                obs, reward, terminated, truncated, info = env.step(
                    np.asarray(arg[: base.task.action_dim + (len(arg) % 2)], dtype=np.float32)
                )
                assert np.isfinite(reward) and isinstance(terminated, bool) and isinstance(truncated, bool)
                assert terminated or not info["unstable"]
                assert all(np.isfinite(v) for k, v in info.items() if isinstance(v, float))
            assert obs in base.observation_space
        except (ValueError, TypeError, ResetNeeded, RuntimeError) as err:
            assert str(err)
            assert _same(before, _state(base)), f"{name}({arg!r}) raised {err!r} but changed the state"
