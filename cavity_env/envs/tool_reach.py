"""``CavityToolReach-v0``: the tool task's single and native vector envs.

The same Gymnasium adapters as ``CavityReach-v0`` (:class:`~cavity_env.envs.reach.CavityReachEnv`,
:class:`~cavity_env.envs.vector.CavityReachVectorEnv`: seeding, reset options, atomic steps,
autoreset modes, rendering, HER's ``compute_reward``) over the tool task
(:class:`~cavity_env.envs.tools.ToolTask`) on the same batch core; they differ only in the scene kind
they accept and in their defaults.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import TimeLimit

from cavity_env.envs.reach import CavityReachEnv, ObsDict
from cavity_env.envs.vector import CavityReachVectorEnv
from cavity_env.scene import Scene

DEFAULT_TOOL_SCENARIO = "sphere_tool"
"""The default tool scene: the small sphere touched by one velocity-controlled sphere tool."""


class CavityToolReachEnv(CavityReachEnv):
    """Move rigid tools against a soft hollow organ until marked points reach a goal deformation.

    ## Description
    The organ of ``CavityReach-v0`` (a closed triangle surface mesh with lumped masses, damped edge
    springs and shape-preserving springs, Choi & Kim eq. 1-3), touched only by T rigid kinematic
    tools (sphere-tipped probes or capsules) the agent moves. Contact is computed against the mesh's
    triangles in every integrator stage (Hunt & Crossley normal force, regularised Coulomb
    friction); a support plane or other planes may hold the organ. Each episode draws a touch site per
    tool and a goal: the surface settled under the tools pushed into their sites, so every goal is
    reachable. The tools start off the surface above their sites; approaching, touching and pushing
    take separate steps. See :mod:`cavity_env.envs.tools` for the exact rules.

    ## Action Space
    ``Box(-1, 1, (3 T,), float32)``, three components per tool. ``[tools] control = "velocity"``:
    the tool's velocity, ``max_speed_m_s`` per full component. ``"force"`` (admittance): the push
    force along ``-axis`` (``max_force_n`` at 1), which the tool seeks at ``admittance_m_s_n`` m/s per
    newton of error, bounded by ``max_speed_m_s``, then two velocities across the axis. A motion
    that would leave the workspace stops at its boundary (``info["tool_at_limit"]``). Finite actions
    outside [-1, 1] are clipped (``info["action_clipped"]``); non-finite, wrongly shaped or
    non-numeric actions raise ``ValueError`` and change nothing.

    ## Observation Space
    ``Dict`` of float32 ``Box(-1e6, 1e6)`` vectors, scaled to order 1:

    * ``observation`` (6 M + 9 T,): marker displacements (3 M), marker velocities (3 M), tool tip
      positions (3 T), tool velocities (3 T), the sensed contact force on each tool over
      ``safe_force_n`` (3 T);
    * ``achieved_goal``, ``desired_goal`` (3 M,): marker displacements, actual and goal.

    ## Rewards
    The sum of named terms, each in ``info["reward_<name>"]``: ``goal_distance``
    (``-goal_distance_weight * rms_error / success_threshold_m``), ``effort``
    (``-effort_weight * mean_t |a_t|^2 / 3``), ``unsafe_force`` (``-unsafe_force_weight`` times the
    summed contact force above ``safe_force_n`` over it, at most 10 per tool: tissue damage),
    ``success`` and ``unstable``. :meth:`compute_reward` recomputes it from goal vectors and ``info``
    (``action_effort``, ``unsafe_excess``, ``unstable``; HER-ready).

    ## Starting State
    The rest shape at zero velocity, each tool ``standoff_range_m`` off the surface above its site.

    ## Episode End
    Terminated when the simulation diverges, after ``[episode] hold_steps`` of held success (if > 0),
    or, with ``[tools] terminate_on_unsafe``, when a tool's force exceeds ``safe_force_n``.
    Truncated by ``TimeLimit`` after ``[episode] max_steps``.

    ## Arguments
    As ``CavityReach-v0``; ``scenario`` defaults to ``"sphere_tool"`` and must be a ``kind =
    "tool_reach"`` scene.

    ## Reset Options
    ``sites`` (one touch site per tool, from ``task.candidates``) and ``material_scale``.

    ## Info
    As ``CavityReach-v0`` (``action_effort`` is ``mean_t |a_t|^2 / 3``), plus ``tool_force_n`` (the
    largest contact force on a tool, N), ``unsafe_force``, ``unsafe_excess`` and ``tool_at_limit``.

    ## Version History
    * v0: initial version.
    """

    task_kind = "tool_reach"

    def __init__(
        self,
        scenario: str | os.PathLike[str] | Scene = DEFAULT_TOOL_SCENARIO,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 320,
        overrides: Mapping[str, Any] | None = None,
        **dotted: Any,
    ) -> None:
        super().__init__(scenario, render_mode, render_width, render_height, overrides, **dotted)


class CavityToolReachVectorEnv(CavityReachVectorEnv):
    """B ``CavityToolReach-v0`` envs stepped together: one batched physics call per control step.

    Everything :class:`~cavity_env.envs.vector.CavityReachVectorEnv` says (seeding, autoreset
    modes, reset options, atomic steps, info format, bit-identity with single envs) holds; the task is
    :class:`CavityToolReachEnv`'s.
    """

    task_kind = "tool_reach"

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | os.PathLike[str] | Scene = DEFAULT_TOOL_SCENARIO,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 320,
        render_envs: str | Sequence[int] = "all",
        overrides: Mapping[str, Any] | None = None,
        **dotted: Any,
    ) -> None:
        super().__init__(
            num_envs,
            scenario,
            max_episode_steps,
            autoreset_mode,
            render_mode,
            render_width,
            render_height,
            render_envs,
            overrides,
            **dotted,
        )


def make_tool_reach_env(**kwargs: Any) -> gym.Env[ObsDict, np.ndarray]:
    """Entry point of ``CavityToolReach-v0``: the env in a ``TimeLimit`` of its scene's max_steps."""
    env = CavityToolReachEnv(**kwargs)
    return TimeLimit(env, env.task.scene.episode.max_steps)
