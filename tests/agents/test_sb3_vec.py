"""The SB3 adapter: SB3's DummyVecEnv conventions exactly, PPO on it, VecNormalize/VecMonitor on top."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import FlattenObservation
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

import cavity_env  # noqa: F401  (registers the ids)
from agents.sb3_vec import CavityReachSB3VecEnv, make_sb3_vec_env
from cavity_env.envs.vector import CavityReachVectorEnv

SAME = AutoresetMode.SAME_STEP
"""The adapter's mode (SB3's VecEnv is same-step)."""

KWARGS = {
    "probes.max_force_n": 1e6,
    "goal.force_fraction_range": [0.0, 0.0],
    "goal.min_goal_m": 0.0,
    "episode.max_steps": 4,
}
"""Four-step episodes in which a full push (1 MN) diverges: terminations and truncations both occur."""


def _same(a: Any, b: Any) -> bool:
    """Bitwise equality of arrays, dicts of arrays and scalars (Python types included)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("flatten", [False, True], ids=["dict", "flat"])
def test_adapter_equals_dummy_vec_env_of_single_envs(flatten: bool) -> None:
    """Obs, float32 rewards, dones, infos (terminal_observation, TimeLimit.truncated), reset_infos."""
    n = 3

    def single() -> gym.Env:
        env = gym.make("CavityReach-v0", **KWARGS)
        return FlattenObservation(env) if flatten else env

    dummy = DummyVecEnv([single for _ in range(n)])
    ours = CavityReachSB3VecEnv(CavityReachVectorEnv(n, autoreset_mode=SAME, **KWARGS), flatten=flatten)
    assert ours.observation_space == dummy.observation_space and ours.action_space == dummy.action_space
    assert ours.seed(5) == dummy.seed(5) == [5, 6, 7]
    assert _same(dict(enumerate([ours.reset()])), dict(enumerate([dummy.reset()])))
    assert all(_same(a, b) for a, b in zip(ours.reset_infos, dummy.reset_infos, strict=True))
    actions = np.random.default_rng(0).uniform(0.0, 1e-7, (10, n, 2)).astype(np.float32)
    actions[1, 1] = 1.0  # env 1 diverges: terminated, not truncated
    kinds = set()
    for a in actions:
        obs, rewards, dones, infos = ours.step(a)
        d_obs, d_rewards, d_dones, d_infos = dummy.step(a)
        assert _same(obs if flatten else dict(obs), d_obs if flatten else dict(d_obs))
        assert _same(rewards, d_rewards) and _same(dones, d_dones)
        assert isinstance(infos, list) and len(infos) == n
        for info, d_info in zip(infos, d_infos, strict=True):
            assert _same(info, d_info)
            if "terminal_observation" in info:
                kinds.add(info["TimeLimit.truncated"])
        assert all(_same(a, b) for a, b in zip(ours.reset_infos, dummy.reset_infos, strict=True))
    assert kinds == {True, False}  # both a time-limit end and a termination were compared


def test_attributes_methods_seeds_and_wrapping() -> None:
    """get_attr/set_attr/env_method/has_attr/env_is_wrapped/seed behave as SB3 expects of a VecEnv."""
    env = make_sb3_vec_env(num_envs=3, seed=20, monitor=False)
    assert isinstance(env, CavityReachSB3VecEnv)
    obs = env.reset()
    assert env.get_attr("np_random_seed") == [20, 21, 22]
    assert env.get_attr("render_mode") == [None] * 3 and env.has_attr("task") and not env.has_attr("nope")
    assert env.get_attr("action_space", indices=[1]) == [env.action_space]
    assert env.env_is_wrapped(Monitor) == [False] * 3
    achieved, desired = obs["achieved_goal"], obs["desired_goal"]
    rewards = env.env_method("compute_reward", achieved, desired, {}, indices=[0])
    assert rewards[0].shape == (3,)
    env.set_attr("np_random", np.random.default_rng(1), indices=[2])
    assert env.get_attr("np_random_seed") == [20, 21, -1]
    with pytest.raises(ValueError, match="set it for all envs"):
        env.set_attr("max_episode_steps", 3, indices=[0])
    env.set_attr("max_episode_steps", 3)
    assert env.vector_env.max_episode_steps == 3
    env.seed(7)  # used by the next reset only
    seeded, fresh = env.reset(), make_sb3_vec_env(num_envs=3, seed=7, monitor=False).reset()
    assert all(np.array_equal(seeded[k], fresh[k]) for k in fresh)
    assert env.get_attr("np_random_seed") == [7, 8, 9]


def test_ppo_trains_on_dict_and_flat_observations() -> None:
    """PPO with MultiInputPolicy (Dict) and MlpPolicy (flatten=True) runs a few updates on the adapter."""
    torch.set_num_threads(1)
    for policy, flatten in (("MultiInputPolicy", False), ("MlpPolicy", True)):
        env = make_sb3_vec_env(num_envs=4, seed=0, flatten=flatten)
        model = PPO(policy, env, n_steps=16, batch_size=32, n_epochs=2, device="cpu", seed=0, verbose=0)
        model.learn(total_timesteps=3 * 16 * 4)
        assert (
            model.num_timesteps >= 192 and len(model.ep_info_buffer) == 4
        )  # 48 steps per env: one 25-step episode each
        assert all(info["l"] == 25 for info in model.ep_info_buffer)


def test_vec_normalize_and_vec_monitor_on_top() -> None:
    """VecNormalize over VecMonitor over the adapter: normalised finite obs, episode stats, PPO learns."""
    torch.set_num_threads(1)
    base = CavityReachSB3VecEnv(CavityReachVectorEnv(4, autoreset_mode=SAME, **{"episode.max_steps": 5}))
    env = VecNormalize(VecMonitor(base), norm_obs=True, norm_reward=True)
    env.seed(0)
    env.reset()
    episodes = []
    for _ in range(10):
        obs, rewards, dones, infos = env.step(
            np.random.default_rng(0).uniform(-1, 1, (4, 2)).astype(np.float32)
        )
        assert all(np.isfinite(v).all() for v in obs.values()) and np.isfinite(rewards).all()
        episodes += [info["episode"] for info in infos if "episode" in info]
        assert all("terminal_observation" in info for info, d in zip(infos, dones, strict=True) if d)
    assert len(episodes) == 8 and all(e["l"] == 5 for e in episodes)
    model = PPO("MultiInputPolicy", env, n_steps=8, batch_size=16, n_epochs=1, device="cpu", seed=0)
    model.learn(total_timesteps=64)
    assert model.num_timesteps >= 64


def test_render_tiles_every_env() -> None:
    """rgb_array: get_images has one frame per env; render tiles them as SB3 does; env_method renders one."""
    env = make_sb3_vec_env(num_envs=2, seed=0, render_mode="rgb_array", monitor=False)
    assert isinstance(env, VecEnv)
    env.reset()
    frames = env.get_images()
    assert len(frames) == 2 and all(f is not None and f.shape == (320, 320, 3) for f in frames)
    tiled = env.render()
    assert tiled is not None and tiled.shape == (640, 320, 3)  # tile_images: 2 frames in a column
    assert np.array_equal(env.env_method("render", indices=[1])[0], frames[1])


def test_adapter_runs_the_tool_task_as_dummy_vec_env_does() -> None:
    """A tool scene through make_sb3_vec_env is CavityToolReach-v0's native env, equal to DummyVecEnv of
    single tool envs (obs, rewards, dones, infos) across a time-limit end, unsafe-force terms included."""
    from cavity_env.envs.tool_reach import CavityToolReachVectorEnv

    n, overrides = 2, {"episode.max_steps": 6, "tools.safe_force_n": 0.01}
    ours = make_sb3_vec_env("sphere_tool", num_envs=n, seed=4, overrides=overrides, monitor=False)
    assert isinstance(ours, CavityReachSB3VecEnv) and isinstance(ours.vector_env, CavityToolReachVectorEnv)
    dummy = DummyVecEnv([lambda: gym.make("CavityToolReach-v0", overrides=overrides) for _ in range(n)])
    dummy.seed(4)
    assert _same(dict(ours.reset()), dict(dummy.reset()))
    actions = np.tile(np.array([0.0, 0.0, -1.0], np.float32), (8, n, 1))
    ended = 0
    for a in actions:
        obs, rewards, dones, infos = ours.step(a)
        d_obs, d_rewards, d_dones, d_infos = dummy.step(a)
        assert _same(dict(obs), dict(d_obs)) and _same(rewards, d_rewards) and _same(dones, d_dones)
        assert all(_same(i, d) for i, d in zip(infos, d_infos, strict=True))
        ended += int(dones.sum())
    assert ended == n
