"""``CavityReach-v0`` natively batched: B envs in one :class:`~cavity_env.envs.core.Batch`, one kernel call.

The vector entry point of ``CavityReach-v0`` (``gymnasium.make_vec(..., vectorization_mode=
"vector_entry_point")``). Every control step runs the whole batch through
:func:`cavity_env.envs.core.step_batch` - one batched physics call for all B envs - and every
reset through :func:`cavity_env.envs.core.reset`, so the task logic is the single env's, written
once. Env ``b`` draws only from its own generator (seeded ``seed + b``), which makes it equal, bit
for bit, to a single ``CavityReach-v0`` seeded ``seed + b`` and given the same actions.

:meth:`CavityReachVectorEnv.step_arrays` is the allocation-light path (plain arrays, no
Gymnasium info formatting) that the SB3 adapter in ``agents/sb3_vec.py`` builds on.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from gymnasium import error
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from cavity_env.envs import core
from cavity_env.envs import task as T
from cavity_env.envs.loading import load_task
from cavity_env.physics import State
from cavity_env.scene import DEFAULT_SCENARIO, Scene

VectorObs = dict[str, NDArray[np.float32]]
"""A batch of observations: ``observation``, ``achieved_goal``, ``desired_goal``, each (B, dim) float32."""

OBS_KEYS = ("achieved_goal", "desired_goal", "observation")
"""Keys of an observation dict in the observation space's (sorted) order, the order batched dicts take."""


@dataclass(frozen=True)
class StepArrays:
    """One vector step as plain arrays (the SB3 adapter's input); every array has the env axis first."""

    obs: VectorObs
    """Observations after the step, with ended envs already reset (same-step autoreset)."""
    reward: NDArray[np.float64]
    """Rewards, (B,)."""
    terminated: NDArray[np.bool_]
    """Episode ended by the task (divergence or held success), (B,)."""
    truncated: NDArray[np.bool_]
    """Episode ended by the time limit, (B,)."""
    info: dict[str, NDArray[Any]]
    """The step's :data:`~cavity_env.envs.core.INFO_KEYS` arrays, (B,), before any reset."""
    final_obs: VectorObs
    """Observations the step produced, before any reset, (B, dim): the ended envs' last observations."""
    reset_info: dict[str, NDArray[Any]]
    """Reset info arrays of the ended envs, (number ended,), in env order."""

    @property
    def done(self) -> NDArray[np.bool_]:
        """Ended envs, ``terminated | truncated``, (B,)."""
        return self.terminated | self.truncated


_PYTHON_SCALAR_DTYPE = {
    "b": np.dtype(np.bool_),
    "i": np.dtype(np.int64),
    "u": np.dtype(np.int64),
    "f": np.dtype(np.float64),
}
"""Dtype of Gymnasium's info arrays by the kind of a core array: the single env reports Python scalars."""


def _vector_info(
    size: int, arrays: Mapping[str, NDArray[Any]], rows: NDArray[np.int64] | slice, out: dict[str, Any]
) -> dict[str, Any]:
    """Gymnasium's dict-of-arrays info: ``out[key][rows] = arrays[key]`` and ``out["_key"][rows] = True``.

    Arrays start zero-filled with the dtype Gymnasium's ``VectorEnv._add_info`` derives from the
    single env's Python scalars (bool, float64, int64), so the result equals ``SyncVectorEnv``'s.
    """
    for key, value in arrays.items():
        if key not in out:
            out[key] = np.zeros(size, dtype=_PYTHON_SCALAR_DTYPE[value.dtype.kind])
            out[f"_{key}"] = np.zeros(size, dtype=np.bool_)
        out[key][rows] = value
        out[f"_{key}"][rows] = True
    return out


class CavityReachVectorEnv(VectorEnv[VectorObs, np.ndarray, np.ndarray]):
    """B ``CavityReach-v0`` envs stepped together: one batched physics call per control step.

    ## Description
    The task of :class:`~cavity_env.envs.reach.CavityReachEnv` (see its docstring for the physics,
    goals, rewards and termination) for ``num_envs`` independent envs sharing one scene. Each env has
    its own probe sites, goal, random stream, divergence flag and time limit; only the physics call
    is shared. Env ``b`` equals a single env seeded ``seed + b`` given the same actions, bit for bit
    (the kernel runs the same arithmetic in the same order at every batch size).

    ## Action Space
    ``Box(-1, 1, (num_envs, K * P), float32)``: one single-env action per row, checked and clipped
    as the single env does (a bad element raises ``ValueError`` naming ``action[env, index]``).

    ## Observation Space
    ``Dict`` of float32 ``Box(-1e6, 1e6, (num_envs, dim))``: ``observation`` (6 M + 9 K),
    ``achieved_goal`` (3 M), ``desired_goal`` (3 M), each row one env's observation.

    ## Rewards
    ``(num_envs,)`` float64, each the single env's sum of named terms; the terms are in ``infos``.

    ## Starting State
    Per env, the rest shape at zero velocity with new probe sites and a new goal from its own stream.

    ## Episode End
    Per env: terminated on divergence (``infos["unstable"]``, also when an implicit or adaptive
    integrator gives up; only that env's episode ends) or on held success (``[episode] hold_steps``);
    truncated after ``max_episode_steps`` steps (TimeLimit semantics). What follows an end is the
    ``autoreset_mode`` (Gymnasium's three, as ``SyncVectorEnv`` implements them):

    * ``NEXT_STEP`` (default, as Gymnasium's own vector envs): the step that ends an episode returns
      its last observation; the next ``step`` resets that env (its action is ignored) and returns the
      new episode's first observation with reward 0, ``terminated = truncated = False`` and the reset
      info.
    * ``SAME_STEP``: an env that ends is reset in the same ``step``; the returned observation is the
      new episode's, the ended episode's observation is in ``infos["final_obs"]`` (object array of
      per-env dicts) and its info in ``infos["final_info"]``, each with its ``_final_obs`` /
      ``_final_info`` mask; the reset envs' top-level info holds their reset info.
    * ``DISABLED``: ended envs wait for ``reset(options={"reset_mask": mask})``; stepping them first
      raises ``gymnasium.error.ResetNeeded``.

    A step is atomic: if it raises (a bad action, an autoreset whose goal cannot be settled), no env,
    counter or random stream has changed.

    ## Arguments
    * ``num_envs``: number of envs B (``make_vec`` passes it).
    * ``scenario``: scene name, TOML path or :class:`~cavity_env.scene.Scene` (default ``"sphere"``).
    * ``max_episode_steps``: time limit in steps; ``None`` takes the scene's ``[episode] max_steps``.
      A value is an outer limit as with ``gym.make`` (the single env's scene limit still applies), so
      the effective limit is the smaller; raise ``episode.max_steps`` for longer episodes.
    * ``autoreset_mode``: an ``AutoresetMode`` or its value (``"NextStep"``, ``"SameStep"``,
      ``"Disabled"``); default ``NEXT_STEP``.
    * ``render_mode``: ``"rgb_array"`` or ``None``; ``render_width``, ``render_height``: frame size.
    * ``render_envs``: which envs :meth:`render` draws: ``"all"`` (default: one frame per env, as
      Gymnasium's vector wrappers expect), ``"first"`` or indices.
    * ``overrides``: dotted scene keys, e.g. ``overrides={"material.ks": 80.0}``, validated like the
      file; dotted keywords are a shorthand; any other keyword raises ``TypeError``.

    ## Reset Options
    ``reset_mask`` (a (B,) bool array: reset those envs only), ``sites`` (probe site vertices, (K,) for
    every env reset or one row per env) and ``material_scale`` (every stiffness times ``s``, 0.001-1000;
    it changes the shared model, so only a reset of all envs may change it). Unknown keys raise
    ``ValueError``.

    ## Info
    Gymnasium's vector format: a dict of ``(num_envs,)`` arrays with ``_key`` masks, keys as the
    single env's (``reward_<term>``, ``is_success``, ``goal_error_m``, ``shape_error``,
    ``volume_ratio``, ``unstable``, ``action_clipped``, ``action_effort``, ``hold_count``).

    ## Version History
    * v0: initial version.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium declares it so)
        "render_modes": ["rgb_array"],
        "render_fps": 25,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    task_kind = "reach"
    """The scene kind this env runs (another kind is refused, naming its env)."""
    default_scenario = DEFAULT_SCENARIO
    """The scene of ``scenario=None``."""

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | os.PathLike[str] | Scene | None = None,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 320,
        render_envs: str | Sequence[int] = "all",
        overrides: Mapping[str, Any] | None = None,
        **dotted: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs: {num_envs!r} must be an int >= 1")
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(
                f"render_mode {render_mode!r}: the vector env renders 'rgb_array' only (or None); a window"
                " is the single env's 'human' mode"
            )
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, int | np.integer)
            or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps: {max_episode_steps!r} must be an int >= 1 or None")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode: {autoreset_mode!r} is not one of {allowed}") from None
        overrides = T.split_overrides(type(self).__name__, overrides, dotted)
        scenario = self.default_scenario if scenario is None else scenario
        self.task = load_task(scenario, overrides, kind=self.task_kind)
        self._tasks = {1.0: self.task}
        self.num_envs = int(num_envs)
        scene_limit = self.task.scene.episode.max_steps
        self.max_episode_steps = (
            scene_limit if max_episode_steps is None else min(int(max_episode_steps), scene_limit)
        )
        self.render_mode = render_mode
        self.render_size = (int(render_width), int(render_height))
        self.render_envs = self._render_indices(render_envs)
        self.single_observation_space = T.observation_space(self.task)
        self.single_action_space = T.action_space(self.task)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        fps = round(1.0 / self.task.scene.simulation.control_dt_s)
        self.metadata = {**self.metadata, "render_fps": fps, "autoreset_mode": self.autoreset_mode}
        self._batch = core.new_batch(self.task, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._seeds: list[int | None] = [None] * self.num_envs
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        """Envs that must be reset before they step: never reset, or ended in DISABLED mode."""
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        """NEXT_STEP: envs that ended on the last step and reset on this one."""
        self._renderer: Any = None
        self._empty_reset_info = core.reset(self.task, self._batch, [], [])

    def _render_indices(self, which: str | Sequence[int]) -> tuple[int, ...]:
        if which == "first":
            return (0,)
        if which == "all":
            return tuple(range(self.num_envs))
        if isinstance(which, str):
            raise ValueError(f"render_envs: {which!r} is not 'first', 'all' or a sequence of env indices")
        out = tuple(int(i) for i in which)
        bad = [i for i in out if not 0 <= i < self.num_envs]
        if bad or not out:
            raise ValueError(f"render_envs: {list(which)} must be indices in 0..{self.num_envs - 1}")
        return out

    @property
    def batch(self) -> core.Batch:
        """The core state of all B envs (read it, do not write it)."""
        return self._batch

    @property
    def elapsed_steps(self) -> NDArray[np.int64]:
        """Steps taken in each env's current episode, (B,), int64 (a copy)."""
        return self._elapsed.copy()

    @property
    def env_np_random(self) -> tuple[np.random.Generator, ...]:
        """Each env's generator (created unseeded where an env has none yet, as ``Env.np_random`` does)."""
        return tuple(self._rng(b) for b in range(self.num_envs))

    @property
    def env_np_random_seed(self) -> tuple[int | None, ...]:
        """The seed each env's generator was last seeded with (-1 once set directly, ``None`` before)."""
        return tuple(self._seeds)

    def set_env_np_random(self, env: int, rng: np.random.Generator) -> None:
        """Give env ``env`` the generator ``rng`` (its seed then reads -1, as with ``Env.np_random``)."""
        self._rngs[env] = rng
        self._seeds[env] = -1

    def _rng(self, b: int) -> np.random.Generator:
        rng = self._rngs[b]
        if rng is None:
            rng, self._seeds[b] = seeding.np_random()
            self._rngs[b] = rng
        return rng

    def _obs(self, rows: Any = slice(None)) -> VectorObs:
        batch = self._batch
        return {
            "achieved_goal": batch.achieved[rows].copy(),
            "desired_goal": batch.desired[rows].copy(),
            "observation": batch.obs[rows].copy(),
        }

    def _seed_list(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        """Per-env seeds from ``seed`` (checked whole before anything is reseeded)."""

        def valid(value: Any) -> bool:
            return value is None or bool(
                not isinstance(value, bool) and isinstance(value, int | np.integer) and value >= 0
            )

        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            if seed < 0:
                raise ValueError(f"seed: {seed!r} must be a non-negative int, a list of them, or None")
            return [int(seed) + b for b in range(self.num_envs)]
        if isinstance(seed, str | bytes) or not isinstance(seed, Sequence | np.ndarray):
            raise ValueError(f"seed: {seed!r} must be a non-negative int, a list of them, or None")
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: a list of {len(seeds)} seeds for num_envs = {self.num_envs}")
        bad = [(b, s) for b, s in enumerate(seeds) if not valid(s)]
        if bad:
            raise ValueError(f"seed[{bad[0][0]}] = {bad[0][1]!r}: must be a non-negative int or None")
        return [None if s is None else int(s) for s in seeds]

    def _snapshot(self) -> tuple[Any, ...]:
        """Everything a step or reset may change, to restore if it raises (steps are atomic)."""
        b = self._batch
        arrays = {f.name: getattr(b, f.name) for f in fields(b) if f.name != "physics"}
        return (
            self.task,
            State(x=b.physics.x.copy(), v=b.physics.v.copy()),
            {k: a.copy() for k, a in arrays.items()},
            self._elapsed.copy(),
            self._needs_reset.copy(),
            self._autoreset.copy(),
            list(self._rngs),
            list(self._seeds),
            [None if r is None else r.bit_generator.state for r in self._rngs],
            self._np_random,
            self._np_random_seed,
        )

    def _restore(self, saved: tuple[Any, ...]) -> None:
        (task, physics, arrays, elapsed, needs, auto, rngs, seeds, states, np_random, np_seed) = saved
        self.task = task
        self._batch.physics = physics
        for key, value in arrays.items():
            setattr(self._batch, key, value)
        self._elapsed, self._needs_reset, self._autoreset = elapsed, needs, auto
        self._rngs, self._seeds = rngs, seeds
        for rng, state in zip(rngs, states, strict=True):
            if rng is not None:
                rng.bit_generator.state = state
        self._np_random, self._np_random_seed = np_random, np_seed

    def _reset_envs(
        self, envs: NDArray[np.int64], seeds: Sequence[int | None], sites: NDArray[np.int64] | None = None
    ) -> dict[str, NDArray[Any]]:
        """Reseed (where a seed is given) and reset ``envs``; returns the core reset info arrays."""
        for b, s in zip(envs.tolist(), seeds, strict=True):
            if s is not None:
                # Exactly gymnasium.Env.reset(seed=s): a fresh generator from seeding.np_random.
                self._rngs[b], self._seeds[b] = seeding.np_random(s)
        rows = envs.tolist()
        info = core.reset(self.task, self._batch, rows, [self._rng(b) for b in rows], sites)
        self._elapsed[envs] = 0
        self._needs_reset[envs] = False
        self._autoreset[envs] = False
        return info

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[VectorObs, dict[str, Any]]:
        """Reset every env (or those in ``options["reset_mask"]``); env ``b`` is seeded ``seed + b``.

        ``seed``: ``None`` (keep each env's stream), an int ``s`` (env ``b`` gets ``s + b``) or a list
        of per-env seeds/``None``. ``options``: ``reset_mask``, ``sites``, ``material_scale`` (see the
        class docstring). A refused reset changes nothing.
        """
        seeds = self._seed_list(seed)
        chosen = T.reset_options(self.task, options, allowed_extra=("reset_mask",))
        mask = np.ones(self.num_envs, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(
                    f"options['reset_mask']: expected a numpy bool array of shape ({self.num_envs},),"
                    f" got {mask!r}"
                )
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one env")
        envs = np.flatnonzero(mask).astype(np.int64)
        sites = chosen.sites
        if sites is not None and sites.ndim == 2 and sites.shape[0] != envs.size:
            raise ValueError(f"reset options: sites has {sites.shape[0]} rows for {envs.size} envs reset")
        scale = 1.0 if chosen.material_scale is None else chosen.material_scale
        if scale not in self._tasks and not mask.all():
            raise ValueError(
                "reset options: material_scale changes the model every env shares; reset all envs"
            )
        saved = self._snapshot()
        try:
            if isinstance(seed, int | np.integer):
                super().reset(seed=int(seed))  # the VectorEnv's own np_random, as Gymnasium seeds it
            if mask.all():
                if scale not in self._tasks:
                    self._tasks[scale] = T.scaled_task(self._tasks[1.0], scale)
                if self._tasks[scale] is not self.task:
                    self.task, self._renderer = self._tasks[scale], None
            info = self._reset_envs(envs, [seeds[b] for b in envs.tolist()], sites)
        except BaseException:
            self._restore(saved)
            raise
        return self._obs(), _vector_info(self.num_envs, info, envs, {})

    def _step_core(
        self, actions: Any
    ) -> tuple[dict[str, NDArray[Any]], NDArray[np.bool_], NDArray[np.bool_]]:
        """Check actions, step every env once, count the steps: ``(info arrays, terminated, truncated)``."""
        task, batch = self.task, self._batch
        clipped, flag = task.check_action(actions, batch=self.num_envs)
        out = core.step_batch(task, batch, clipped, flag)
        self._elapsed += 1
        # TimeLimit semantics: truncated once the limit is reached, whether or not also terminated.
        truncated = self._elapsed >= self.max_episode_steps
        terminated = out.pop("terminated")
        return out, terminated, truncated

    def step_arrays(self, actions: Any) -> StepArrays:
        """SAME_STEP mode: step every env and reset the ones that ended; plain arrays (no info masks).

        The allocation-light path the SB3 adapter takes (SB3's VecEnv is same-step by contract).
        """
        if self.autoreset_mode != AutoresetMode.SAME_STEP:
            raise RuntimeError(f"step_arrays() is the SAME_STEP path; this env is {self.autoreset_mode}")
        self._check_reset()
        saved = self._snapshot()
        try:
            out, terminated, truncated = self._step_core(actions)
            reward = out.pop("reward")
            final_obs = self._obs()
            done = np.flatnonzero(terminated | truncated).astype(np.int64)
            if done.size:
                reset_info = self._reset_envs(done, [None] * done.size)
                obs = self._obs()
            else:
                reset_info = {key: value[:0] for key, value in self._empty_reset_info.items()}
                obs = final_obs
        except BaseException:
            self._restore(saved)
            raise
        return StepArrays(obs, reward, terminated, truncated, out, final_obs, reset_info)

    def _check_reset(self) -> None:
        if self._needs_reset.any():
            envs = np.flatnonzero(self._needs_reset).tolist()
            raise error.ResetNeeded(
                f"envs {envs} have not been reset since they "
                + ("were created" if not self._elapsed[envs].any() else "ended")
                + "; call reset() (with options={'reset_mask': ...} for some) before step()"
            )

    def step(
        self, actions: Any
    ) -> tuple[VectorObs, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Apply one action per env for one control period; what follows an end is ``autoreset_mode``."""
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            return self._step_same(actions)
        self._check_reset()
        saved = self._snapshot()
        try:
            resetting = self._autoreset.copy()
            out, terminated, truncated = self._step_core(actions)
            reward = out.pop("reward")
            stepped = np.flatnonzero(~resetting).astype(np.int64)
            infos: dict[str, Any] = {}
            if stepped.size:  # as SyncVectorEnv: no step keys when every env resets on this step
                _vector_info(self.num_envs, {k: v[stepped] for k, v in out.items()}, stepped, infos)
            if resetting.any():
                # NEXT_STEP: these envs ended last step; this step resets them instead (their physics
                # step above is discarded by the reset), with reward 0 and no end flags.
                envs = np.flatnonzero(resetting).astype(np.int64)
                reset_info = self._reset_envs(envs, [None] * envs.size)
                reward[envs], terminated[envs], truncated[envs] = 0.0, False, False
                _vector_info(self.num_envs, reset_info, envs, infos)
            ended = terminated | truncated
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                self._autoreset = ended
            else:
                self._needs_reset |= ended
        except BaseException:
            self._restore(saved)
            raise
        return self._obs(), reward, terminated, truncated, infos

    def _step_same(
        self, actions: Any
    ) -> tuple[VectorObs, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """SAME_STEP: :meth:`step_arrays` in Gymnasium's info format."""
        r = self.step_arrays(actions)
        done = np.flatnonzero(r.done).astype(np.int64)
        if done.size == 0:
            return (
                r.obs,
                r.reward,
                r.terminated,
                r.truncated,
                _vector_info(self.num_envs, r.info, slice(None), {}),
            )
        infos: dict[str, Any] = {}
        final_obs = np.full(self.num_envs, None, dtype=object)
        for b in done.tolist():
            final_obs[b] = {key: r.final_obs[key][b] for key in OBS_KEYS}
        infos["final_obs"], infos["_final_obs"] = final_obs, r.done.copy()
        infos["final_info"] = _vector_info(self.num_envs, {k: v[done] for k, v in r.info.items()}, done, {})
        infos["_final_info"] = r.done.copy()
        running = np.flatnonzero(~r.done).astype(np.int64)
        # SyncVectorEnv's keys and masks: a reset env's top-level info is its reset info only.
        if running.size:
            _vector_info(self.num_envs, {k: v[running] for k, v in r.info.items()}, running, infos)
        _vector_info(self.num_envs, r.reset_info, done, infos)
        return r.obs, r.reward, r.terminated, r.truncated, infos

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Reward of goal vectors (..., 3 M) with ``info``, as the single env computes it (HER-ready)."""
        return self.task.compute_reward(achieved_goal, desired_goal, info)

    def render_env(self, env: int) -> NDArray[np.uint8]:
        """An RGB frame (H, W, 3) uint8 of env ``env``, whatever the render mode."""
        from cavity_env.envs import render

        if self._renderer is None:
            self._renderer = render.Renderer(self.task, *self.render_size)
        frame: NDArray[np.uint8] = self._renderer.draw(self._batch, int(env), step=int(self._elapsed[env]))
        return frame

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """Frames of the envs in ``render_envs`` (first env by default) in ``rgb_array`` mode."""
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' at creation")
            return None
        return tuple(self.render_env(b) for b in self.render_envs)

    def close_extras(self, **kwargs: Any) -> None:
        """Drop the renderer (safe on an env whose constructor raised: Gymnasium 1.2 closes it)."""
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None
