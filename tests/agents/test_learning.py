"""PPO learns the default scene: its final goal error beats random and zero force beyond evaluation noise.

"Beyond noise": on the same fixed evaluation seeds, the paired per-episode difference (baseline error
minus PPO error) has a mean larger than its 95 % half-width across the seeds. The same check run on
an untrained PPO must fail, so the test cannot pass by a policy that learned nothing.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from agents.config import load_config
from agents.envs import make_env, make_vec_env, normalize
from agents.evaluate import Episode, ci95, eval_seeds, run_episodes
from agents.policies import PPOPolicy, RandomPolicy, ZeroPolicy, load_ppo
from agents.train import build_model, train

BUDGET = 30_000
"""Env steps of the learning test: about 22 CPU seconds with the shipped sphere hyper-parameters;
measured margins at this budget (training seeds 1, 2) were about twice the noise, at 15k only about one."""
EPISODES = 30


def margin(baseline: list[Episode], ppo: list[Episode]) -> tuple[float, float]:
    """Mean paired error reduction (mm) over the evaluation seeds and its 95 % half-width."""
    assert [e.seed for e in baseline] == [e.seed for e in ppo]
    diff = np.array([b.goal_error_m - p.goal_error_m for b, p in zip(baseline, ppo, strict=True)]) * 1e3
    return float(diff.mean()), ci95(diff)


def beats(baseline: list[Episode], ppo: list[Episode]) -> bool:
    """PPO's final goal error is lower than the baseline's by more than the evaluation noise."""
    mean, half = margin(baseline, ppo)
    return mean > half


@pytest.fixture(scope="module")
def references() -> dict[str, list[Episode]]:
    """Random and zero force on the fixed evaluation seeds."""
    env = make_env("sphere")
    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    seeds = eval_seeds(EPISODES)
    return {
        "random": run_episodes(env, RandomPolicy(space), seeds),
        "zero": run_episodes(env, ZeroPolicy(space), seeds),
    }


def _evaluate(policy: Any) -> list[Episode]:
    return run_episodes(make_env("sphere"), policy, eval_seeds(EPISODES))


@pytest.mark.slow
def test_untrained_ppo_does_not_pass(references: dict[str, list[Episode]], tmp_path: Path) -> None:
    """The check has teeth: a PPO that learned nothing does not beat both references."""
    config = load_config("sphere", {"out_dir": str(tmp_path), "progress_bar": False})
    venv = normalize(config, make_vec_env(config, n_envs=1))
    space = make_env("sphere").observation_space
    assert isinstance(space, gym.spaces.Dict)
    untrained = _evaluate(PPOPolicy(build_model(config, venv), venv, space))
    assert not (beats(references["random"], untrained) and beats(references["zero"], untrained))


@pytest.mark.slow
def test_ppo_beats_random_and_zero_beyond_noise(references: dict[str, list[Episode]], tmp_path: Path) -> None:
    """After BUDGET steps with the shipped hyper-parameters, PPO beats random and zero force."""
    config = load_config(
        "sphere",
        {
            "total_timesteps": BUDGET,
            "eval_freq": 0,
            "checkpoint_freq": 0,
            "progress_bar": False,
            "out_dir": str(tmp_path),
        },
    )
    train(config)
    space = make_env("sphere").observation_space
    assert isinstance(space, gym.spaces.Dict)
    ppo = _evaluate(load_ppo(config.run_dir, space))
    for name, baseline in references.items():
        mean, half = margin(baseline, ppo)
        assert mean > half, f"PPO vs {name}: error reduction {mean:.3f} ± {half:.3f} mm"
    assert all(math.isfinite(e.goal_error_m) for e in ppo)
