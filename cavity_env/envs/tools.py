"""The tool task (``CavityToolReach-v0``): rigid tools the agent moves, forces that come from touching.

:class:`ToolTask` is the reach task's sibling on the same batch core (:mod:`cavity_env.envs.core`)
and the same goals (:class:`~cavity_env.envs.task.GoalTask`: markers, scaling, success, HER). What
differs is how the agent acts: it moves ``[tools]`` kinematic tools (the physics'
:class:`~cavity_env.physics.contact.Tools`, in contact with the surface's triangles in every RK4
stage), and the surface is pushed only where a tool touches it.

Episodes
--------
Per env, in this order from its generator: one touch site per tool (free vertices whose rest normal
lies within ``region_angle_deg`` of ``region_direction``, drawn apart by more than the tools'
diameter plus a radius), then per tool a goal depth, a start stand-off and a start offset. The goal
configuration puts each tool's ball ``depth`` below the rest surface at its site, along the rest
normal; the goal is the surface settled under it with the scene's own physics (the tools slide in
from first touch over the first half of ``settle_time_s`` and hold), so holding the tools there
reaches the goal. Each tool starts ``standoff`` off the surface along its site's normal (plus the
offset across it): approaching, touching and pushing are separate control steps.

Control
-------
``velocity``: action ``(T, 3)`` in [-1, 1] times ``max_speed_m_s`` is each tool's velocity over the
control period. ``force`` (admittance): component 0 commands a push force ``a0 * max_force_n`` along
``-axis``; the tool moves along ``-axis`` at ``admittance_m_s_n * (commanded - sensed)`` m/s, bounded
by ``max_speed_m_s``, where "sensed" is the contact force on the tool along ``axis`` at the start of
the step; components 1 and 2 move it across the axis at ``a * max_speed_m_s``. Either way a tool's
tip stays in the workspace (the rest bounding box grown by ``workspace_margin_m``): a motion that
would leave it stops at the boundary, and ``info["tool_at_limit"]`` says so.

Observation (float32, order 1): the achieved goal (3 M), marker velocities (3 M, as the reach task
scales them), the tools' tip positions relative to the rest centroid over the bounding radius
(3 T), their velocities in length-scale units per control period (3 T) and the sensed contact force
on each tool over ``safe_force_n`` (3 T): 6 M + 9 T.

A step in which a tool sinks past half its radius into the surface (a kinematic tool driven on against
more than the contact law can hold) is refused like a divergence: not committed, the episode ends with
``info["unstable"]`` and ``info["tool_overload"]`` set, before the tool could cross the membrane.

Reward: ``goal_distance``, ``effort`` (``-effort_weight * mean_t |a_t|^2 / 3``), ``unsafe_force``
(``-unsafe_force_weight * sum_t min(max(0, |f_t| - safe) / safe, 10)``: the contact force above the
safe limit, tissue damage), ``success`` and ``unstable``, summed in that order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from cavity_env.arrays import BoolArray, FloatArray, IntArray
from cavity_env.envs import goals, probes
from cavity_env.envs import task as T
from cavity_env.envs.batch import Batch, shared_fields
from cavity_env.physics import Control
from cavity_env.physics.model import State
from cavity_env.physics.stable_step import TUNNEL_PENETRATION_FRACTION, max_tool_speed
from cavity_env.scene import BuiltScene
from cavity_env.scene.errors import SceneError
from cavity_env.scene.spec import ToolSpec

TOOL_REWARD_TERMS = ("goal_distance", "effort", "unsafe_force", "success", "unstable")
"""Names of the tool task's reward terms, in the order they are summed."""

OVERLOAD_FRACTION = TUNNEL_PENETRATION_FRACTION
"""A tool that sinks more than this fraction of its radius into the surface has overpowered the penalty
contact (a kinematic tool pushed on against a membrane stiffer than the law): the step is refused as
beyond the model, like a divergence (``info["tool_overload"]``), before the tool's centre can cross
the surface. The scene's ``safe_force_n`` must lie below the law's force at this depth (checked)."""

UNSAFE_CAP = 10.0
"""Largest unsafe-force term per tool, in units of ``safe_force_n`` above it: keeps every reward
finite and bounded however hard a tool presses."""

COMPONENTS = {
    "velocity": ("velocity x", "velocity y", "velocity z"),
    "force": ("push force", "velocity t1", "velocity t2"),
}
"""Names of a tool's three action components per control mode."""


@dataclass(frozen=True)
class ToolEpisodes:
    """What :meth:`ToolTask.sample_episodes` draws for E envs, each with that env axis first."""

    sites: IntArray
    """Touch site vertices, (E, T), int64."""
    start: FloatArray
    """Tip centres at the start, (E, T, 3), m."""
    goal_position: FloatArray
    """Tip centres of the configuration that produced each goal, (E, T, 3), m (what an oracle holds)."""
    desired: NDArray[np.float32]
    """Scaled goal marker displacements, (E, 3 M), float32."""


@dataclass
class ToolBatch(Batch):
    """The tool task's batch: the tools' sites, pose, motion and sensed force."""

    sites: IntArray
    """Touch site of each tool's goal, (B, T), int64."""
    tool_position: FloatArray
    """Tip centre of each tool now, (B, T, 3), m."""
    tool_velocity: FloatArray
    """Velocity of each tool over the last control period, (B, T, 3), m/s."""
    tool_force: FloatArray
    """Contact force on each tool at the end of the last step, (B, T, 3), N (its force sensor)."""
    goal_position: FloatArray
    """Tip centres that produced each goal, (B, T, 3), m (an oracle's target; not observed)."""


def tool_frame(axis: Sequence[float]) -> FloatArray:
    """Rows ``(axis, t1, t2)``: the unit shaft axis and two unit directions across it, (3, 3)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    return np.stack([a, *_across(a)])


@dataclass(frozen=True, eq=False)
class ToolTask(T.GoalTask):
    """Everything a ``tool_reach`` scene fixes for the tool task; shared by all envs of a batch."""

    candidates: IntArray
    """Vertices a tool's goal may touch, (C,), int64."""
    workspace: FloatArray
    """Lowest and highest tip position, (2, 3), m: the rest bounding box grown by the margin."""
    frame: FloatArray
    """The tools' axis and two directions across it, (3, 3) (:func:`tool_frame`)."""
    centroid: FloatArray
    """Rest centroid, (3,), m."""
    bounding_radius: float
    """Rest bounding radius, m."""

    kind: ClassVar[str] = "tool_reach"
    reward_names: ClassVar[tuple[str, ...]] = TOOL_REWARD_TERMS
    extra_info_keys: ClassVar[tuple[str, ...]] = (
        "tool_force_n",
        "unsafe_force",
        "unsafe_excess",
        "tool_at_limit",
        "tool_overload",
    )

    @classmethod
    def from_built(cls, built: BuiltScene) -> ToolTask:
        """Derive the task constants of a built ``tool_reach`` scene (refusing what the schema cannot)."""
        scene = built.scene
        T.check_kind(scene, cls.kind)
        spec = scene.tools
        assert spec is not None  # check_scene: a tool_reach scene has [tools]
        constants = T.task_constants(built)
        geometry = constants["geometry"]
        rest = geometry.rest_positions
        candidates = probes.region_vertices(geometry, spec.region_direction, spec.region_angle_deg)
        if candidates.size < spec.count:
            raise SceneError(
                f"{scene.source}: [tools] region_angle_deg = {spec.region_angle_deg:g}: the region around"
                f" region_direction = {list(spec.region_direction)} holds {candidates.size} free vertices,"
                f" fewer than count = {spec.count} tools; widen the region or use fewer tools",
                ("tools.region_angle_deg", "tools.count"),
            )
        reach = spec.radius_m + spec.standoff_range_m[1] + spec.start_offset_m
        if reach >= spec.workspace_margin_m:
            raise SceneError(
                f"{scene.source}: [tools] workspace_margin_m = {spec.workspace_margin_m:g}: a tool may start"
                f" {reach:.3g} m off the surface (radius_m + the largest stand-off + start_offset_m),"
                " outside its workspace; allowed: workspace_margin_m above that",
                ("tools.workspace_margin_m", "tools.standoff_range_m", "tools.start_offset_m"),
            )
        _check_settle_speed(built, spec, constants["settle_steps"])
        law = scene.contact
        capacity = law.stiffness * (OVERLOAD_FRACTION * spec.radius_m) ** law.exponent
        if spec.safe_force_n >= capacity:
            raise SceneError(
                f"{scene.source}: [tools] safe_force_n = {spec.safe_force_n:g}: the contact law pushes back"
                f" {capacity:.3g} N when a tool has sunk {OVERLOAD_FRACTION:g} of its radius, where a step is"
                f" refused as beyond the model; allowed: safe_force_n < {capacity:.3g}, or stiffen [contact]"
                " stiffness",
                ("tools.safe_force_n", "contact.stiffness", "tools.radius_m"),
            )
        margin = spec.workspace_margin_m
        workspace = np.stack([rest.min(axis=0) - margin, rest.max(axis=0) + margin])
        return cls(
            candidates=candidates,
            workspace=workspace,
            frame=tool_frame(spec.axis),
            centroid=rest.mean(axis=0),
            bounding_radius=float(geometry.bounding_radius),
            **constants,
        )

    @property
    def tools(self) -> ToolSpec:
        """The scene's ``[tools]`` table."""
        spec = self.scene.tools
        assert spec is not None
        return spec

    @property
    def n_tools(self) -> int:
        """Number of tools T."""
        return self.tools.count

    @property
    def n_sites(self) -> int:
        """Sites per episode (one per tool)."""
        return self.n_tools

    @property
    def action_dim(self) -> int:
        """Length of the action vector, 3 T."""
        return 3 * self.n_tools

    @property
    def obs_dim(self) -> int:
        """Length of the ``observation`` vector, 6 M + 9 T (see :func:`observation_layout`)."""
        return 6 * self.n_markers + 9 * self.n_tools

    def action_layout(self) -> str:
        """``"T tools x 3 components"``."""
        return f"{self.n_tools} tools x 3 components ({', '.join(COMPONENTS[self.tools.control])})"

    def component_name(self, index: int) -> str:
        """``"tool t <component>"`` for flat action element ``index``."""
        return f"tool {index // 3} {COMPONENTS[self.tools.control][index % 3]}"

    # -- episodes --------------------------------------------------------------------------------
    def draw_episodes(
        self, rngs: Sequence[np.random.Generator], sites: IntArray | None = None
    ) -> ToolEpisodes:
        """Sites, goal depths, stand-offs and offsets per env (``rngs[i]`` for env i, in that order);
        then every goal settles in one batched simulation with the tools pushed in and held."""
        spec, rest = self.tools, self.geometry.rest_positions
        e, t = len(rngs), self.n_tools
        if sites is None:
            apart = 3.0 * spec.radius_m
            drawn = [probes.draw_apart(r, self.candidates, rest, t, apart) for r in rngs]
            sites = np.stack(drawn) if drawn else np.zeros((0, t), np.int64)
        else:
            sites = np.broadcast_to(np.asarray(sites, dtype=np.int64), (e, t)).copy()
        depth = np.empty((e, t))
        standoff = np.empty((e, t))
        offset = np.empty((e, t, 2))
        for i, r in enumerate(rngs):
            depth[i] = r.uniform(*spec.goal_depth_range_m, size=t)
            standoff[i] = r.uniform(*spec.standoff_range_m, size=t)
            angle = r.uniform(0.0, 2.0 * math.pi, size=t)
            radius = spec.start_offset_m * np.sqrt(r.uniform(0.0, 1.0, size=t))
            offset[i] = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
        x_s, n_s = rest[sites], self.normals[sites]
        r_tool = spec.radius_m
        touch = x_s + n_s * r_tool
        goal = x_s + n_s * (r_tool - depth)[..., None]
        across = _across(n_s)
        start = x_s + n_s * (r_tool + standoff)[..., None]
        start = start + offset[..., :1] * across[0] + offset[..., 1:] * across[1]
        desired = self.achieved_goal(self._settle(touch, goal)).astype(np.float32)
        if not T.in_bounds(desired).all():
            raise RuntimeError(
                f"{self.scene.source}: a settled goal exceeds the observation bound {T.OBS_LIMIT:g}; raise"
                " [goal] displacement_scale_m"
            )
        return ToolEpisodes(sites=sites, start=start, goal_position=goal, desired=desired)

    def _settle(self, touch: FloatArray, goal: FloatArray) -> FloatArray:
        """The surface settled with each tool slid from ``touch`` to ``goal`` (E, T, 3) over the first
        half of the settling time and held there for the rest, (E, N, 3), m."""
        sim = self.settle_simulator
        approach = max(1, self.settle_steps // 2)
        speed = (goal - touch) / (approach * sim.dt_s)
        stages = [(Control(tool_position=touch, tool_velocity=speed), approach)]
        if self.settle_steps > approach:
            stages.append((Control(tool_position=goal), self.settle_steps - approach))
        return goals.settle_stages(sim, stages, self.scene.source, "pushing the tools to a goal", self.model)

    # -- hooks of the batch core -----------------------------------------------------------------
    def new_batch(self, size: int) -> ToolBatch:
        """B envs at rest, every tool at the workspace's top corner, zero goals (reset before use)."""
        t = self.n_tools
        parked = np.broadcast_to(self.workspace[1], (size, t, 3)).copy()
        return ToolBatch(
            **shared_fields(self, size),
            sites=np.broadcast_to(self.candidates[:t], (size, t)).copy(),
            tool_position=parked,
            tool_velocity=np.zeros((size, t, 3)),
            tool_force=np.zeros((size, t, 3)),
            goal_position=parked.copy(),
        )

    def start(self, batch: Any, idx: IntArray, episodes: Any, rest: State) -> FloatArray:
        """Sites, start poses and goals of ``episodes`` into rows ``idx``; observations at rest."""
        batch.sites[idx] = episodes.sites
        batch.tool_position[idx] = episodes.start
        batch.tool_velocity[idx] = 0.0
        batch.tool_force[idx] = 0.0
        batch.goal_position[idx] = episodes.goal_position
        batch.desired[idx] = episodes.desired
        return self.observe(rest.x, rest.v, episodes.start, batch.tool_velocity[idx], batch.tool_force[idx])

    def act(self, batch: Any, action: FloatArray) -> T.StepValues:
        """The tools' velocities over the control period from clipped actions, kept in the workspace."""
        spec = self.tools
        b, t = action.shape[0], self.n_tools
        a = action.reshape(b, t, 3)
        axis, t1, t2 = self.frame
        if spec.control == "velocity":
            velocity = a * spec.max_speed_m_s
        else:
            sensed = batch.tool_force @ axis  # (B, T): how hard each tool pushes along -axis
            axial = np.clip(
                spec.admittance_m_s_n * (a[..., 0] * spec.max_force_n - sensed),
                -spec.max_speed_m_s,
                spec.max_speed_m_s,
            )
            velocity = (
                -axial[..., None] * axis
                + (a[..., 1:2] * spec.max_speed_m_s) * t1
                + (a[..., 2:3] * spec.max_speed_m_s) * t2
            )
        period = self.simulator.control_dt_s
        p = batch.tool_position
        end = p + period * velocity
        kept = np.clip(end, self.workspace[0], self.workspace[1])
        limited = (kept != end).any(axis=2, keepdims=True)
        velocity = np.where(limited, (kept - p) / period, velocity)
        control = Control(tool_position=p, tool_velocity=velocity)
        # The pose the tools reach: exactly on the boundary where it stopped them.
        values = {"tool_position": np.where(limited, kept, end), "tool_velocity": velocity}
        report = {
            "action_effort": (a * a).sum(axis=2).sum(axis=1) / (3.0 * t),
            "tool_at_limit": limited.any(axis=(1, 2)),
        }
        return T.StepValues(control, values, report)

    def observe_step(self, new: State, batch: Any, step: T.StepValues) -> FloatArray:
        """:meth:`observe` of the new state, the tools where the step left them, and their sensors."""
        contact = self.simulator.sense(new, step.control)
        sensed = contact.tool_force.astype(np.float64)
        step.values["tool_force"] = sensed
        with np.errstate(invalid="ignore"):  # a diverged state's penetration may be NaN: the guard flags it
            step.report["tool_overload"] = (
                contact.penetration.max(axis=1) > OVERLOAD_FRACTION * self.tools.radius_m
            )
        v = step.values
        return self.observe(new.x, new.v, v["tool_position"], v["tool_velocity"], sensed)

    def observation_parts(self) -> list[tuple[str, int]]:
        """The parts of the ``observation`` vector in order, with their lengths."""
        m3, t3 = 3 * self.n_markers, 3 * self.n_tools
        names = ("marker_displacement", "marker_velocity", "tool_position", "tool_velocity", "tool_force")
        return list(zip(names, (m3, m3, t3, t3, t3), strict=True))

    def refused(self, step: T.StepValues) -> BoolArray:
        """Steps beyond the model: a tool sank past :data:`OVERLOAD_FRACTION` of its radius."""
        overload: BoolArray = step.report["tool_overload"]
        return overload

    def observe(
        self, x: FloatArray, v: FloatArray, position: FloatArray, velocity: FloatArray, force: FloatArray
    ) -> FloatArray:
        """The flat ``observation`` vectors, (B, 6 M + 9 T), float64 (cast to float32 by the caller).

        ``x``, ``v``: node positions and velocities (B, N, 3); the tools' ``position`` (B, T, 3), m,
        ``velocity`` (B, T, 3), m/s, and sensed ``force`` (B, T, 3), N.
        """
        b = x.shape[0]
        parts = [
            self.achieved_goal(x),
            v[:, self.markers].reshape(b, -1) * self.velocity_scale,
            ((position - self.centroid) / self.bounding_radius).reshape(b, -1),
            velocity.reshape(b, -1) * self.velocity_scale,
            force.reshape(b, -1) / self.tools.safe_force_n,
        ]
        return np.concatenate(parts, axis=1)

    # -- reward, success, ending -----------------------------------------------------------------
    def unsafe_excess(self, force: FloatArray) -> FloatArray:
        """``sum_t min(max(0, |f_t| - safe) / safe, UNSAFE_CAP)``, (B,), from forces (B, T, 3) in N."""
        safe = self.tools.safe_force_n
        over = np.maximum(np.sqrt((force * force).sum(axis=2)) - safe, 0.0) / safe
        return np.minimum(over, UNSAFE_CAP).sum(axis=1)

    def evaluate_step(self, batch: Any, step: T.StepValues, unstable: BoolArray) -> T.Evaluation:
        """One step's reward terms, success, hold and termination for B envs."""
        force = np.where(unstable[:, None, None], 0.0, step.values["tool_force"])  # a diverged step's is junk
        magnitude = np.sqrt((force * force).sum(axis=2)).max(axis=1)
        excess = self.unsafe_excess(force)
        unsafe = magnitude > self.tools.safe_force_n
        effort, at_limit = step.report["action_effort"], step.report["tool_at_limit"]
        err = self.goal_error_m(batch.achieved, batch.desired)
        success = self.is_success(err, unstable, batch.desired)
        terms = {**self.goal_terms(err, success, unstable, batch.desired), **self._weighted(effort, excess)}
        extra = {
            "tool_force_n": magnitude,
            "unsafe_force": unsafe,
            "unsafe_excess": excess,
            "tool_at_limit": at_limit,
            "tool_overload": step.report["tool_overload"],
        }
        ends = unsafe if self.tools.terminate_on_unsafe else False
        return self.outcome(terms, err, success, effort, unstable, batch.hold, ends, extra)

    def _weighted(self, effort: Any, excess: Any) -> dict[str, FloatArray]:
        w = self.scene.reward
        return {
            "effort": -w.effort_weight * np.asarray(effort, dtype=np.float64),
            "unsafe_force": -w.unsafe_force_weight * np.asarray(excess, dtype=np.float64),
        }

    def info_terms(self, info: Any, shape: tuple[int, ...]) -> dict[str, FloatArray]:
        """The effort and unsafe-force terms from ``info["action_effort"]`` and ``info["unsafe_excess"]``
        (0 where absent)."""
        effort = T._info_field(info, "action_effort", shape, np.float64, 0.0)
        excess = T._info_field(info, "unsafe_excess", shape, np.float64, 0.0)
        for name, value in (("action_effort", effort), ("unsafe_excess", excess)):
            if not np.all(np.isfinite(value)) or np.any(value < 0.0):
                raise ValueError(f"info[{name!r}] must be finite and >= 0 (the step's unweighted value)")
        return self._weighted(effort, excess)


def _across(normals: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit directions across each normal (..., 3), orthogonal to it and to each other."""
    helper = np.where(np.abs(normals[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    t1 = np.cross(normals, helper)
    t1 = t1 / np.linalg.norm(t1, axis=-1, keepdims=True)
    return t1, np.cross(normals, t1)


def _check_settle_speed(built: BuiltScene, spec: ToolSpec, settle_steps: int) -> None:
    """Refuse a goal push that settling would drive faster than the no-tunnelling speed."""
    sim = built.scene.simulation
    approach = max(1, settle_steps // 2) * sim.dt_s
    speed = spec.goal_depth_range_m[1] / approach
    limit = max_tool_speed(built.model, sim.dt_s)
    if speed > limit:
        raise SceneError(
            f"{built.scene.source}: [goal] settle_time_s = {built.scene.goal.settle_time_s:g}: pushing a tool"
            f" {spec.goal_depth_range_m[1]:g} m deep in half of it moves at {speed:.3g} m/s, past the"
            f" no-tunnelling speed {limit:.3g} m/s; allowed: settle_time_s >="
            f" {2.0 * spec.goal_depth_range_m[1] / limit:.3g}",
            ("goal.settle_time_s", "tools.goal_depth_range_m"),
        )
