"""Stable-Baselines3 ``VecEnv`` over the native vector env: all envs in one batched physics call.

SB3 does not accept a Gymnasium ``VectorEnv`` (SB3 issues #1608, #1568), and wrapping single envs
in its ``DummyVecEnv`` / ``SubprocVecEnv`` steps the physics once per env. :class:`CavityReachSB3VecEnv`
adapts :class:`~cavity_env.envs.vector.CavityReachVectorEnv` to SB3's conventions exactly as
``DummyVecEnv`` over single ``CavityReach-v0`` envs produces them:

* ``step_wait`` returns ``(obs, rewards float32, dones bool, infos)`` with ``infos`` a list of one
  dict per env: the single env's step info plus ``TimeLimit.truncated`` (``truncated and not
  terminated``), and for an env that ended ``terminal_observation`` (its last observation); the
  returned observation is already the new episode's (same-step reset), whose reset info is in
  ``reset_infos``;
* ``seed`` (applied at the next ``reset``: env ``b`` gets ``seed + b``), ``set_options``,
  ``get_attr`` / ``set_attr`` / ``env_method`` through per-env views, ``env_is_wrapped`` (no
  Gymnasium wrappers: always ``False``), ``render`` / ``get_images``;
* Dict observations as they are (``MultiInputPolicy``), or flattened with ``flatten=True``
  (``MlpPolicy``; the layout of ``gymnasium.spaces.flatten``, as ``FlattenObservation`` gives).

SB3's ``VecNormalize``, ``VecMonitor`` and the other ``VecEnvWrapper``s go on top.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from cavity_env.envs.vector import OBS_KEYS, CavityReachVectorEnv, VectorObs
from cavity_env.scene import DEFAULT_SCENARIO, Scene


class SubEnvView:
    """One env of the native vector env, as ``get_attr`` / ``env_method`` see a sub-env.

    Per-env: ``np_random`` (readable and settable), ``np_random_seed``, ``render()`` (this env's
    frame), ``index``. Shared by all envs: the single ``observation_space`` / ``action_space``,
    ``compute_reward`` and any other attribute of the vector env (``task``, ``render_mode``, ...).
    """

    PER_ENV = frozenset({"np_random", "np_random_seed", "index"})
    """Attributes that differ between envs (``set_attr`` may set them for some envs only)."""

    def __init__(self, venv: CavityReachVectorEnv, index: int) -> None:
        self._venv = venv
        self.index = index

    @property
    def observation_space(self) -> spaces.Space[Any]:
        """One env's observation space."""
        return self._venv.single_observation_space

    @property
    def action_space(self) -> spaces.Space[Any]:
        """One env's action space."""
        return self._venv.single_action_space

    @property
    def np_random(self) -> np.random.Generator:
        """This env's generator."""
        return self._venv.env_np_random[self.index]

    @np_random.setter
    def np_random(self, rng: np.random.Generator) -> None:
        self._venv.set_env_np_random(self.index, rng)

    @property
    def np_random_seed(self) -> int | None:
        """The seed of this env's generator (-1 once set directly)."""
        return self._venv.env_np_random_seed[self.index]

    @property
    def unwrapped(self) -> SubEnvView:
        """The view itself (a sub-env has no wrappers)."""
        return self

    def render(self) -> np.ndarray | None:
        """This env's RGB frame in ``rgb_array`` mode, else ``None``."""
        return None if self._venv.render_mode is None else self._venv.render_env(self.index)

    def __getattr__(self, name: str) -> Any:
        # Everything else is shared by all envs: the vector env's own attribute.
        return getattr(self._venv, name)


class CavityReachSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over a :class:`~cavity_env.envs.vector.CavityReachVectorEnv` (see the module doc)."""

    def __init__(self, venv: CavityReachVectorEnv, flatten: bool = False) -> None:
        if venv.autoreset_mode is not AutoresetMode.SAME_STEP:
            raise ValueError(
                f"the SB3 adapter needs a same-step vector env (SB3's VecEnv contract), got"
                f" {venv.autoreset_mode}: build it with CavityReachVectorEnv(..., autoreset_mode='SameStep')"
                " or use make_sb3_vec_env()"
            )
        self.vector_env = venv
        """The native vector env this adapts."""
        self.flatten = bool(flatten)
        self._views = [SubEnvView(venv, b) for b in range(venv.num_envs)]
        single = venv.single_observation_space
        assert isinstance(single, spaces.Dict)
        self._keys = tuple(single.spaces)
        assert self._keys == OBS_KEYS  # the flat layout below is gymnasium.spaces.flatten's
        obs_space = spaces.flatten_space(single) if self.flatten else single
        super().__init__(venv.num_envs, obs_space, venv.single_action_space)
        self.metadata = dict(venv.metadata)  # as DummyVecEnv takes its first env's metadata
        self._actions: np.ndarray | None = None

    def _convert(self, obs: VectorObs) -> VecEnvObs:
        if self.flatten:
            return np.concatenate([obs[k] for k in self._keys], axis=1)
        return {k: obs[k] for k in self._keys}

    def _row(self, obs: VectorObs, b: int) -> Any:
        if self.flatten:
            return np.concatenate([obs[k][b] for k in self._keys])
        return {k: obs[k][b].copy() for k in self._keys}

    @staticmethod
    def _rows(arrays: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
        """Per-env dicts of Python scalars from (n,) arrays, as the single env's ``.item()`` gives them."""
        keys = list(arrays)
        columns = [arrays[k].tolist() for k in keys]
        return [dict(zip(keys, values, strict=True)) for values in zip(*columns, strict=True)]

    def reset(self) -> VecEnvObs:
        """Reset every env with the seeds from :meth:`seed` (used once) and return the observations."""
        options = next((o for o in self._options if o), None)
        obs, info = self.vector_env.reset(seed=list(self._seeds), options=options)
        # Every env was reset: the Gymnasium masks are all True, the arrays are the per-env values.
        self.reset_infos = self._rows({k: v for k, v in info.items() if not k.startswith("_")})
        self._reset_seeds()
        self._reset_options()
        return self._convert(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (B, K * P) for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step all envs in one batched call; ended envs reset at once (SB3's same-step convention)."""
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        r = self.vector_env.step_arrays(self._actions)
        self._actions = None
        infos = self._rows(r.info)
        truncated_only = (r.truncated & ~r.terminated).tolist()
        for info, flag in zip(infos, truncated_only, strict=True):
            info["TimeLimit.truncated"] = flag
        done = r.done
        if done.any():
            ended = np.flatnonzero(done).tolist()
            for b, reset_info in zip(ended, self._rows(r.reset_info), strict=True):
                infos[b]["terminal_observation"] = self._row(r.final_obs, b)
                self.reset_infos[b] = reset_info
        return self._convert(r.obs), r.reward.astype(np.float32), done.copy(), infos

    def close(self) -> None:
        """Close the vector env."""
        self.vector_env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One RGB frame per env (``rgb_array`` mode), for SB3's tiled ``render``."""
        if self.render_mode != "rgb_array":
            import warnings

            warnings.warn(
                f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array`"
                " to obtain images.",
                stacklevel=2,
            )
            return [None for _ in range(self.num_envs)]
        return [self.vector_env.render_env(b) for b in range(self.num_envs)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each env in ``indices`` (shared attributes repeat the vector env's)."""
        return [getattr(self._views[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set a per-env attribute (``np_random``) for ``indices``, or a shared one for all envs at once."""
        targets = list(self._get_indices(indices))
        if attr_name in SubEnvView.PER_ENV:
            for i in targets:
                setattr(self._views[i], attr_name, value)
            return
        if sorted(targets) != list(range(self.num_envs)):
            raise ValueError(
                f"set_attr({attr_name!r}): the envs share it in one batch; set it for all envs"
                f" (indices=None), not {targets}"
            )
        setattr(self.vector_env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method on each env view in ``indices`` (e.g. ``compute_reward``, ``render``)."""
        return [
            getattr(self._views[i], method_name)(*method_args, **method_kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No env is wrapped in a Gymnasium wrapper (use ``VecMonitor`` rather than ``Monitor``)."""
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(
    scenario: str | os.PathLike[str] | Scene | None = None,
    num_envs: int = 8,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    flatten: bool = False,
    monitor: bool = True,
    max_episode_steps: int | None = None,
    render_mode: str | None = None,
) -> VecEnv:
    """``num_envs`` natively batched envs of ``scenario`` (``CavityReach-v0``, or ``CavityToolReach-v0`` for a
    tool scene) as an SB3 ``VecEnv`` (in ``VecMonitor``).

    ``seed`` seeds env ``b`` with ``seed + b`` at the first ``reset`` (as SB3's ``make_vec_env``
    does); ``overrides`` are dotted scene keys; ``flatten`` gives one Box for ``MlpPolicy``;
    ``monitor`` wraps ``VecMonitor`` (episode returns and lengths in ``info["episode"]``, as
    ``make_vec_env``'s per-env ``Monitor`` gives them).
    """
    from cavity_env.envs.tool_reach import CavityToolReachVectorEnv
    from cavity_env.scene import Scene, load_scene

    name = DEFAULT_SCENARIO if scenario is None else scenario
    scene = name if isinstance(name, Scene) else load_scene(name, overrides)
    cls = CavityToolReachVectorEnv if scene.kind == "tool_reach" else CavityReachVectorEnv
    venv = cls(
        num_envs=num_envs,
        scenario=DEFAULT_SCENARIO if scenario is None else scenario,
        max_episode_steps=max_episode_steps,
        autoreset_mode=AutoresetMode.SAME_STEP,  # SB3's VecEnv contract
        render_mode=render_mode,
        overrides=overrides,
    )
    env: VecEnv = CavityReachSB3VecEnv(venv, flatten=flatten)
    if seed is not None:
        env.seed(seed)
    if monitor:
        env = VecMonitor(env)
    return env
