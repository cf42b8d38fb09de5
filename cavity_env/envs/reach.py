"""``CavityReach-v0``: the single Gymnasium env, a B = 1 adapter over the task and its batch core."""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.wrappers import TimeLimit

from cavity_env.envs import core
from cavity_env.envs import task as T
from cavity_env.envs.loading import load_task
from cavity_env.scene import DEFAULT_SCENARIO, Scene

ObsDict = dict[str, Any]
"""An observation: ``observation``, ``achieved_goal``, ``desired_goal`` float32 vectors."""


def display_available() -> bool:
    """Whether a window can open here (macOS, Windows, or an X11/Wayland display is set)."""
    return sys.platform in ("darwin", "win32") or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


HUMAN_AVAILABLE = display_available()
"""Checked once at import: "human" is declared only where a window can open, because Gymnasium's
checker builds an env for every declared render mode and renders it."""


class CavityReachEnv(gym.Env[ObsDict, np.ndarray]):
    """Push a soft hollow organ with contact probes until marked points reach a goal deformation.

    ## Description
    The cavity is a closed triangle surface mesh with lumped masses, damped edge springs and
    shape-preserving springs (Choi & Kim, eq. 1-3), supported by pinned vertices and simulated with
    the scene's integrator. K probes touch it at sites drawn per episode from a region of the surface
    (or fixed by the scene). The goal is the displacement of M marker vertices that some admissible
    set of probe forces, held until the body settles, produces: every goal is reachable.

    ## Action Space
    ``Box(-1, 1, (K * P,), float32)``: per probe ``(a_n, a_t1, a_t2)`` (P = 3), or ``a_n`` alone
    (P = 1) for a frictionless push. Scaled to newtons inside: in ``push`` mode the normal force is
    ``max_force_n * max(a_n, 0)`` inwards and the tangential part ``mu f_n (a_t1, a_t2)`` (projected
    into the unit disk, so inside the friction cone); in ``grasp`` mode the normal force may pull
    (``max_force_n * a_n``). Each probe's force spreads over a smooth patch of radius
    ``patch_radius_m``. Finite actions outside [-1, 1] are clipped (``info["action_clipped"]``);
    non-finite, wrongly shaped or non-numeric actions raise ``ValueError`` and change nothing.

    ## Observation Space
    ``Dict`` of float32 ``Box(-1e6, 1e6)`` vectors, scaled to order 1 (see :mod:`~cavity_env.envs.task`):

    * ``observation`` (6 M + 9 K,): marker displacements (3 M), marker velocities (3 M), probe sites
      (3 K), their outward normals (3 K), current probe forces over ``max_force_n`` (3 K);
    * ``achieved_goal`` (3 M,): marker displacements from rest over ``length_scale_m``;
    * ``desired_goal`` (3 M,): the goal's marker displacements, scaled the same way.

    ## Rewards
    The sum of named terms, each in ``info["reward_<name>"]``: ``goal_distance`` =
    ``-goal_distance_weight * rms_error / success_threshold_m``; ``effort`` =
    ``-effort_weight * mean_k (|F_k| / max_force_n)^2``; ``success`` = ``success_bonus`` while
    ``rms_error < success_threshold_m``; ``unstable`` = ``-unstable_penalty`` on a diverging step.
    :meth:`compute_reward` recomputes it from goal vectors and ``info`` (vectorised; HER-ready).

    ## Starting State
    The rest shape at zero velocity; new probe sites and a new goal each episode.

    ## Episode End
    Terminated when the simulation diverges (``info["unstable"]``, also when an implicit or
    adaptive integrator gives up; the last finite observation is returned) or, with ``[episode]
    hold_steps > 0``, after holding success that many steps.
    Truncated by Gymnasium's ``TimeLimit`` after the scene's ``[episode] max_steps``: the registered
    entry point applies it with the loaded scene's value, so ``gym.make("CavityReach-v0",
    scenario="colon")`` or ``**{"episode.max_steps": 200}`` gets the right limit. (Passing
    ``max_episode_steps=`` to ``gym.make`` adds a second, outer limit that can only shorten episodes.)
    Stepping a terminated episode (or before the first reset) raises ``gymnasium.error.ResetNeeded``.

    ## Arguments
    * ``scenario``: a shipped scene's name (default ``"sphere"``; ``cavity-env scenes`` lists them), a
      path to a TOML file, or a :class:`~cavity_env.scene.Scene`. An experiment scene (``kind =
      "experiment"``) is refused with an error that says so.
    * ``render_mode``: ``"rgb_array"`` (headless) or ``"human"`` (where a display exists).
    * ``render_width``, ``render_height``: frame size in pixels.
    * ``overrides``: dotted scene keys, e.g. ``overrides={"material.ks": 80.0}``, validated like the
      file; dotted keywords (``**{"material.ks": 80.0}``) are a shorthand. Any other keyword raises
      ``TypeError``.

    ## Reset Options
    ``reset(options={"sites": [v0, ...], "material_scale": s})``: probe site vertices for the episode
    (one per probe, from ``task.candidates``) and a factor on every stiffness of the material for the
    episode (0.001-1000). Unknown keys raise ``ValueError``; a refused reset changes nothing.

    ## Info
    ``reward_<term>``, ``is_success``, ``goal_error_m`` (RMS marker error, m), ``shape_error`` (RMS
    displacement over bounding radius), ``volume_ratio``, ``unstable``, ``action_clipped``,
    ``action_effort`` (the unweighted effort used by ``compute_reward``), ``hold_count``.

    ## Version History
    * v0: initial version.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium declares it so)
        "render_modes": ["human", "rgb_array"] if HUMAN_AVAILABLE else ["rgb_array"],
        "render_fps": 25,
    }
    task_kind = "reach"
    """The scene kind this env runs (another kind is refused, naming its env)."""
    default_scenario = DEFAULT_SCENARIO
    """The scene of ``scenario=None``."""

    def __init__(
        self,
        scenario: str | os.PathLike[str] | Scene | None = None,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 320,
        overrides: Mapping[str, Any] | None = None,
        **dotted: Any,
    ) -> None:
        if render_mode is not None and render_mode not in ("human", "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not one of {['human', 'rgb_array']}")
        if render_mode == "human" and not HUMAN_AVAILABLE:
            raise ValueError(
                "render_mode='human' needs a display (none found: DISPLAY and WAYLAND_DISPLAY are unset);"
                " use render_mode='rgb_array' on a headless machine"
            )
        overrides = T.split_overrides(type(self).__name__, overrides, dotted)
        scenario = self.default_scenario if scenario is None else scenario
        self.task = load_task(scenario, overrides, kind=self.task_kind)
        self._tasks = {1.0: self.task}
        self.render_mode = render_mode
        self.render_size = (int(render_width), int(render_height))
        self.observation_space = T.observation_space(self.task)
        self.action_space = T.action_space(self.task)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.task.scene.simulation.control_dt_s)}
        self._batch = core.new_batch(self.task, 1)
        self._info_keys = core.info_keys(self.task)
        """The step info's keys (a task at another material scale has the same)."""
        self._renderer: Any = None
        self._steps = 0
        self._ended: str | None = "not reset yet"
        """Why stepping must wait for a reset: ``None`` while an episode runs."""

    @property
    def batch(self) -> core.Batch:
        """The B = 1 core state (read it, do not write it)."""
        return self._batch

    def _obs(self) -> ObsDict:
        b = self._batch
        return {
            "observation": b.obs[0].copy(),
            "achieved_goal": b.achieved[0].copy(),
            "desired_goal": b.desired[0].copy(),
        }

    def _task_for(self, scale: float | None) -> T.Task:
        """The task at ``material_scale`` (built once per scale; the scene's own at 1 or None)."""
        key = 1.0 if scale is None else scale
        if key not in self._tasks:
            self._tasks[key] = T.scaled_task(self._tasks[1.0], key)
        return self._tasks[key]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsDict, dict]:
        """Start an episode: new probe sites and goal from ``self.np_random``; returns (obs, info).

        ``options``: ``{"sites": [v0, v1, ...]}`` (probe site vertices for this episode, one per probe,
        from ``task.candidates``) and ``{"material_scale": s}`` (every stiffness of the material times
        ``s``, 0.001-1000, for this episode; the next reset without it returns to the scene's). Unknown
        keys raise ``ValueError``. A refused reset changes nothing.
        """
        chosen = T.reset_options(self.task, options)
        task = self._task_for(chosen.material_scale)
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
        ):
            raise ValueError(f"seed: {seed!r} must be a non-negative int or None")
        rng_state = None if seed is not None else self.np_random.bit_generator.state
        previous = (self._np_random, self._np_random_seed)
        super().reset(seed=seed)
        try:
            info = core.reset(task, self._batch, [0], [self.np_random], chosen.sites)
        except BaseException:
            self._np_random, self._np_random_seed = previous  # a refused reset leaves no trace
            if rng_state is not None:
                self.np_random.bit_generator.state = rng_state
            raise
        if task is not self.task:
            self.task = task
            self._renderer = None
        self._steps = 0
        self._ended = None
        if self.render_mode == "human":
            self.render()
        return self._obs(), {key: value[0].item() for key, value in info.items()}

    def step(self, action: np.ndarray) -> tuple[ObsDict, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply probe forces for one control period; returns (obs, reward, terminated, truncated, info).

        Stepping before the first reset, or after the episode terminated, raises
        ``gymnasium.error.ResetNeeded`` and changes nothing.
        """
        if self._ended is not None:
            raise ResetNeeded(f"{type(self).__name__}.step(): {self._ended}; call reset() first")
        clipped, flag = self.task.check_action(action)
        out = core.step_batch(self.task, self._batch, clipped, flag)
        info = {key: out[key].item() for key in self._info_keys}  # (1,) arrays -> Python scalars
        self._steps += 1
        terminated = bool(out["terminated"][0])
        if terminated:
            self._ended = "the episode terminated" + (
                " (the simulation diverged)" if info["unstable"] else ""
            )
        if self.render_mode == "human":
            self.render()
        return self._obs(), float(out["reward"][0]), terminated, False, info

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Reward of goal vectors (..., 3 M) with ``info`` (a dict or array of dicts); vectorised for HER."""
        return self.task.compute_reward(achieved_goal, desired_goal, info)

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """An RGB frame (H, W, 3) uint8 in ``rgb_array`` mode; draws into a window in ``human`` mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' at creation")
            return None
        from cavity_env.envs import render

        if self._renderer is None:
            self._renderer = render.Renderer(self.task, *self.render_size)
        frame = self._renderer.draw(self._batch, 0, step=self._steps)
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self) -> None:
        """Close the window, if any; safe to call twice."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_reach_env(**kwargs: Any) -> gym.Env[ObsDict, np.ndarray]:
    """Entry point of ``CavityReach-v0``: the env in a ``TimeLimit`` of its scene's episode.max_steps."""
    env = CavityReachEnv(**kwargs)
    return TimeLimit(env, env.task.scene.episode.max_steps)
