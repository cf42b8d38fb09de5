"""The tool task's scripted expert: it finds each tool's site from the observation, and reaches the goals
(the reachability check of CavityToolReach-v0) without seeing the env's hidden state."""

from __future__ import annotations

import numpy as np
import pytest

import cavity_env
from agents.evaluate import evaluate
from agents.policies import make_policy
from agents.tool_expert import ToolExpert
from cavity_env.envs.tool_reach import CavityToolReachEnv, make_tool_reach_env


@pytest.mark.parametrize("name", cavity_env.TOOL_SCENES)
def test_expert_finds_each_tools_site_and_reaches_the_goals(name: str) -> None:
    """On every tool scene, over 8 episodes: the sites it infers are the env's own, and it reaches at
    least 7 goals (it reached 20 of 20 on each scene), taking separate approach and push steps."""
    env = CavityToolReachEnv(name)
    expert = ToolExpert(cavity_env.envs.load_task(env.task.scene))
    reached, first = 0, []
    for seed in range(8):
        obs, _ = env.reset(seed=100 + seed)
        expert.reset(obs, seed)
        assert expert.sites is not None and np.array_equal(expert.sites, env.batch.sites[0])
        hit = None
        for k in range(env.task.scene.episode.max_steps):
            obs, _, terminated, _, info = env.step(expert.act(obs))
            assert not info["unsafe_force"] and not terminated
            if info["is_success"] and hit is None:
                hit = k
        reached += bool(info["is_success"])
        first.append(hit)
    assert reached >= 7
    assert min(k for k in first if k is not None) >= 3  # not one step: approach, touch, push


def test_expert_acts_from_the_observation_not_the_hidden_goal_configuration() -> None:
    """The env's goal tool positions (an oracle's target) are poisoned: the expert still succeeds."""
    env = make_tool_reach_env(scenario="sphere_tool")
    policy = make_policy("expert", env)
    assert isinstance(policy, ToolExpert)
    assert policy.task is not env.unwrapped.task  # type: ignore[attr-defined]
    obs, _ = env.reset(seed=9)
    env.unwrapped.batch.goal_position[:] = np.nan  # type: ignore[attr-defined]  (reading it would show)
    policy.reset(obs, 9)
    for _ in range(40):
        obs, _, _, _, info = env.step(policy.act(obs))
    assert info["is_success"]


def test_expert_evaluates_through_the_agents_cli_path() -> None:
    """agents.evaluate picks the tool env and the tool expert for a tool scene."""
    summary, episodes = evaluate("expert", "sphere_tool", episodes=5)
    assert summary["success_rate"] >= 0.8 and len(episodes) == 5
