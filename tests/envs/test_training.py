"""A flat variant through Gymnasium's wrappers trains with SB3's PPO and MlpPolicy."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import FlattenObservation
from stable_baselines3 import PPO

import cavity_env  # noqa: F401  (registers the ids)


def test_flattened_env_runs_ppo_updates() -> None:
    """FlattenObservation gives one float32 Box; PPO runs a few updates and its policy acts."""
    torch.set_num_threads(1)
    env = FlattenObservation(gym.make("CavityReach-v0"))
    assert isinstance(env.observation_space, gym.spaces.Box) and env.observation_space.dtype == np.float32
    dims = {k: s.shape[0] for k, s in env.unwrapped.observation_space.spaces.items()}
    assert env.observation_space.shape == (sum(dims.values()),)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, device="cpu", seed=0, verbose=0)
    model.learn(total_timesteps=192)
    assert model.num_timesteps >= 192
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == env.action_space.shape
    env.step(action)


@pytest.mark.parametrize("copy_info_dict", [False, True])
def test_dict_env_trains_with_her(copy_info_dict: bool) -> None:
    """The goal-conditioned Dict env works with SB3's HerReplayBuffer, with and without info dicts."""
    from stable_baselines3 import SAC, HerReplayBuffer

    torch.set_num_threads(1)
    env = gym.make("CavityReach-v0", **{"episode.max_steps": 10})
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={
            "n_sampled_goal": 4,
            "goal_selection_strategy": "future",
            "copy_info_dict": copy_info_dict,
        },
        learning_starts=40,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=80)
    assert model.num_timesteps >= 80 and model.replay_buffer.size() >= 70
