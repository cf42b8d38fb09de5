"""Gymnasium's and SB3's env checkers pass with no warnings on every shipped scenario."""

from __future__ import annotations

import warnings

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cavity_env  # noqa: F401  (registers the ids)

from .conftest import SCENARIOS


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_gymnasium_check_env_no_warnings(scenario: str) -> None:
    """Spaces, seeding, determinism, fresh arrays, render modes: all clean, warnings are errors."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("CavityReach-v0", scenario=scenario, render_mode="rgb_array")
        check_env(env.unwrapped)
        env.close()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_sb3_check_env_no_warnings(scenario: str) -> None:
    """SB3's checker (goal-env compute_reward, Python float/bool returns, NaN check) is clean."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("CavityReach-v0", scenario=scenario, render_mode="rgb_array")
        sb3_check_env(env.unwrapped, warn=True, skip_render_check=False)
