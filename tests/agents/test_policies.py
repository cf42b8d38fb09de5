"""Reference policies: the expert reaches the goals (the reachability check), random and zero are fixed."""

from __future__ import annotations

import numpy as np
import pytest

from agents.evaluate import eval_seeds, evaluate, run_episodes
from agents.expert import decode_sites
from agents.policies import ExpertPolicy, RandomPolicy, ZeroPolicy, make_policy, resolve_run
from cavity_env.envs import CavityReachEnv, load_task
from cavity_env.envs.reach import make_reach_env

from .conftest import SCENARIOS


@pytest.mark.parametrize("name", SCENARIOS)
def test_expert_decodes_the_probe_sites_from_the_observation(name: str) -> None:
    """The sites the expert plans for are the env's own, found from the observation alone."""
    env = CavityReachEnv(name)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        assert np.array_equal(decode_sites(env.task, obs["observation"]), env.batch.sites[0])


def test_expert_reaches_most_goals_of_the_default_scene() -> None:
    """The reachability check: the expert succeeds on at least 90 % of 20 goals (it reached 100 %)."""
    summary, episodes = evaluate("expert", "sphere", episodes=20)
    assert summary["success_rate"] >= 0.9, summary
    assert summary["goal_error_mm"] < 0.5
    assert all(e.goal_error_m < 2e-3 for e in episodes)


def test_expert_sees_no_hidden_goal_action() -> None:
    """The expert's physics is its own copy built from the scene, not the env's state."""
    env = make_reach_env(scenario="sphere")
    policy = make_policy("expert", env)
    assert isinstance(policy, ExpertPolicy)
    assert policy.expert.task is not env.unwrapped.task  # type: ignore[attr-defined]
    obs, _ = env.reset(seed=3)
    hidden = env.unwrapped.batch.goal_action.copy()  # type: ignore[attr-defined]
    env.unwrapped.batch.goal_action[:] = np.nan  # type: ignore[attr-defined]  (reading it would show)
    policy.reset(obs, 3)
    action = policy.act(obs)
    assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
    assert np.allclose(action, hidden, atol=0.1)


def test_expert_respects_the_friction_cone_and_box() -> None:
    """On a friction scene the plan stays in the action box (the env's map keeps it in the cone)."""
    env = CavityReachEnv("stomach")
    policy = ExpertPolicy(load_task(env.task.scene))
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        policy.reset(obs, seed)
        a = policy.act(obs)
        assert a.shape == env.action_space.shape and np.all(np.abs(a) <= 1.0)
        _, _, _, _, info = env.step(a)
        assert not info["action_clipped"]


def test_random_and_zero_are_reproducible() -> None:
    """Random is seeded by the episode seed; zero applies no force."""
    env = make_reach_env(scenario="sphere")
    seeds = eval_seeds(3)
    first = run_episodes(env, RandomPolicy(env.action_space), seeds)  # type: ignore[arg-type]
    again = run_episodes(env, RandomPolicy(env.action_space), seeds)  # type: ignore[arg-type]
    assert first == again
    zero = run_episodes(env, ZeroPolicy(env.action_space), seeds)  # type: ignore[arg-type]
    assert all(e.effort == 0.0 for e in zero)


def test_unknown_policy_and_missing_model() -> None:
    """Bad policy specs fail with what is allowed."""
    env = make_reach_env(scenario="sphere")
    with pytest.raises(ValueError, match="expected ppo:PATH, sac:PATH or one of"):
        make_policy("greedy", env)
    with pytest.raises(FileNotFoundError, match="no model archive"):
        resolve_run("/nonexistent/run")
