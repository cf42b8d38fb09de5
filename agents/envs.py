"""Vector envs for training: the chosen backend, optional flattening, episode statistics, normalisation.

``vec_env = "native"`` uses the batched core through the SB3 adapter ``agents.sb3_vec`` (one
physics call for all envs); ``"dummy"`` and ``"subproc"`` are SB3's vector envs of single
``CavityReach-v0`` envs. All three give the same transitions for the same seeds (the adapter's
tests check it against ``DummyVecEnv``). Every backend is wrapped the same way afterwards:
flattened observations for ``MlpPolicy``, :class:`~stable_baselines3.common.vec_env.VecMonitor`
(episode return, length and ``is_success``, which SB3 logs as ``rollout/success_rate``), then
``VecNormalize`` when asked.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from functools import partial
from typing import TYPE_CHECKING, Any

import gymnasium as gym
from gymnasium.wrappers import FlattenObservation

import cavity_env  # noqa: F401  (registers CavityReach-v0)
from agents.config import TrainConfig

if TYPE_CHECKING:  # SB3 (and torch) load only where a vector env is built: evaluation starts faster
    from stable_baselines3.common.vec_env import VecEnv

ENV_ID = "CavityReach-v0"
"""The env of the reach scenes; :func:`env_id` gives any scene's."""


def env_id(scenario: str) -> str:
    """The env id that runs ``scenario``: ``CavityToolReach-v0`` for a tool scene, else ``CavityReach-v0``."""
    from cavity_env.envs.task import KIND_ENVS
    from cavity_env.scene import load_scene

    return KIND_ENVS.get(load_scene(scenario).kind, ENV_ID)


def native_available() -> bool:
    """Whether the native SB3 adapter (``agents/sb3_vec.py``) is installed in this checkout."""
    return importlib.util.find_spec("agents.sb3_vec") is not None


def make_env(
    scenario: str, flatten: bool = False, overrides: Mapping[str, Any] | None = None
) -> gym.Env[Any, Any]:
    """One env of ``scenario`` (:func:`env_id`; its TimeLimit included) with scene ``overrides``
    (dotted keys), flattened if asked."""
    env: gym.Env[Any, Any] = gym.make(env_id(scenario), scenario=scenario, overrides=dict(overrides or {}))
    return FlattenObservation(env) if flatten else env


def _native_vec_env(config: TrainConfig, n_envs: int, flatten: bool) -> VecEnv:
    """The batched core as an SB3 VecEnv (``agents.sb3_vec.make_sb3_vec_env``), unmonitored."""
    if not native_available():
        raise RuntimeError(
            "vec_env = 'native' needs agents/sb3_vec.py (the native vector env's SB3 adapter), which this"
            " checkout does not have; use --vec-env dummy or subproc"
        )
    from agents.sb3_vec import make_sb3_vec_env

    return make_sb3_vec_env(config.scenario, num_envs=n_envs, flatten=flatten, monitor=False)


def make_vec_env(config: TrainConfig, n_envs: int | None = None) -> VecEnv:
    """The training vector env of ``config``: backend, flattening, VecMonitor (not yet normalised)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    n = config.n_envs if n_envs is None else n_envs
    flat = config.policy == "MlpPolicy"
    venv: VecEnv
    if config.vec_env == "native":
        venv = _native_vec_env(config, n, flat)
    else:
        factory = partial(make_env, config.scenario, flat)
        cls = DummyVecEnv if config.vec_env == "dummy" else SubprocVecEnv
        venv = cls([factory] * n)
    return VecMonitor(venv, info_keywords=("is_success",))


def normalize(config: TrainConfig, venv: VecEnv) -> VecEnv:
    """``venv`` in a fresh ``VecNormalize`` if the config normalises anything, else as it is."""
    from stable_baselines3.common.vec_env import VecNormalize

    if not (config.normalize_obs or config.normalize_reward):
        return venv
    return VecNormalize(
        venv,
        norm_obs=config.normalize_obs,
        norm_reward=config.normalize_reward,
        clip_obs=config.clip_obs,
        gamma=config.gamma,
    )
