"""The reward is the sum of its named terms, and compute_reward reproduces it (vectorised, for HER)."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.envs import REWARD_TERMS

from .conftest import SCENARIOS, make


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_reward_is_the_sum_of_its_terms(scenario: str) -> None:
    """info["reward_<term>"] for each term sums (in order) to the returned reward, exactly."""
    env = make(scenario)
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(10):
        _, reward, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        total = 0.0
        for name in REWARD_TERMS:
            total = total + info[f"reward_{name}"]
        assert reward == total
        assert isinstance(reward, float)


def test_terms_have_their_documented_meaning() -> None:
    """Distance is -error/threshold, effort -w * (|F|/Fmax)^2, success a bonus below threshold."""
    env = make()
    scene = env.task.scene
    env.reset(seed=4)
    action = np.ones(env.action_space.shape, dtype=np.float32)
    *_, info = env.step(action)
    assert info["reward_goal_distance"] == pytest.approx(
        -info["goal_error_m"] / scene.goal.success_threshold_m
    )
    assert info["action_effort"] == pytest.approx(1.0)  # every probe at full force
    assert info["reward_effort"] == pytest.approx(-scene.reward.effort_weight)
    assert info["reward_unstable"] == 0.0
    assert info["reward_success"] == (scene.reward.success_bonus if info["is_success"] else 0.0)
    # the oracle action (the goal's own forces) reaches the goal: success and its bonus
    goal_action = env.batch.goal_action[0].astype(np.float32)
    for _ in range(20):
        *_, info = env.step(goal_action)
    assert info["is_success"] and info["reward_success"] == scene.reward.success_bonus
    assert info["goal_error_m"] < 0.1 * scene.goal.success_threshold_m


@pytest.mark.parametrize("scenario", ["sphere", "balloon"])
def test_compute_reward_matches_step_and_is_vectorised(scenario: str) -> None:
    """Single call, a batch of info dicts (SB3 HER) and a dict of arrays all give the step reward."""
    env = make(scenario)
    env.reset(seed=1)
    rng = np.random.default_rng(3)
    rows, infos, rewards = [], [], []
    for _ in range(6):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
        rows.append(obs)
        infos.append(info)
        rewards.append(reward)
    achieved = np.stack([o["achieved_goal"] for o in rows])
    desired = np.stack([o["desired_goal"] for o in rows])
    batched = env.compute_reward(achieved, desired, np.array(infos, dtype=object))
    assert batched.shape == (6,)
    assert np.array_equal(batched, np.array(rewards))
    as_arrays = {k: np.array([i[k] for i in infos]) for k in ("action_effort", "unstable")}
    assert np.array_equal(env.compute_reward(achieved, desired, as_arrays), batched)


def test_relabelled_goal_is_a_success() -> None:
    """HER relabelling: with desired = achieved the distance term is 0 and the bonus is paid."""
    env = make()
    env.reset(seed=2)
    obs, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    reward = env.compute_reward(obs["achieved_goal"], obs["achieved_goal"], info)
    assert reward == env.task.scene.reward.success_bonus - env.task.scene.reward.effort_weight * 0.0


def test_compute_reward_refuses_a_bad_info() -> None:
    """An info that is neither a dict nor a sequence of dicts is a TypeError."""
    env = make()
    obs, _ = env.reset(seed=0)
    with pytest.raises(TypeError, match="info must be a dict"):
        env.compute_reward(obs["achieved_goal"], obs["desired_goal"], 3.0)


def test_compute_reward_with_empty_infos_keeps_the_goal_terms() -> None:
    """Empty info dicts (SB3 HER's default) count as no effort and no divergence."""
    env = make()
    env.reset(seed=0)
    obs, reward, _, _, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
    goal_only = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})
    assert goal_only == pytest.approx(reward - info["reward_effort"] - info["reward_unstable"])
    batch = env.compute_reward(
        np.stack([obs["achieved_goal"]] * 2), np.stack([obs["desired_goal"]] * 2), [{}, {}]
    )
    assert np.array_equal(batch, [goal_only, goal_only])
