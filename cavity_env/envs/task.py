"""The reach task: one object that owns its episodes, observation, reward terms, success and ending.

:class:`Task` holds what one scene fixes for every episode and every env of a batch (model and its
simulators, markers, probe candidates, scales) and the task's logic, written once over batches
``(B, ...)``: :meth:`Task.sample_episodes` (probe sites and a reachable goal per env),
:meth:`Task.observe`, :meth:`Task.probe_forces` and :meth:`Task.evaluate` (reward terms, success,
hold and termination, computed once per step). The batch core (:mod:`cavity_env.envs.core`) runs
the physics and calls these; the single env runs it at B = 1, the vector env at B = num_envs. The
step hooks run the reach task's arithmetic through compiled twins (:mod:`cavity_env.envs.fused`),
bit for bit these NumPy methods, which stay the definitions.

Scaling (all observations order 1, float32):

* displacements are divided by ``length_scale_m`` (``[goal] displacement_scale_m``, or 0.1 x the
  bounding radius when that is 0);
* velocities are multiplied by the control period and divided by the same length: the distance a
  marker would travel in one env step, in length-scale units;
* probe sites are rest positions relative to the rest centroid over the bounding radius;
* probe forces are divided by ``max_force_n``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from cavity_env.arrays import BoolArray, FloatArray, IntArray
from cavity_env.envs import fused, goals, probes
from cavity_env.envs.batch import ReachBatch, shared_fields
from cavity_env.physics import Control, Simulator
from cavity_env.physics import probes as physics_probes
from cavity_env.physics.kernels import notify_compile
from cavity_env.physics.model import Model, State
from cavity_env.scene import BuiltScene, Scene, build_model, build_scene, load_scene
from cavity_env.scene.errors import SceneError
from cavity_env.scene.spec import RewardSpec

MAX_GOAL_DRAWS = 20
"""Most draws of one env's goal under ``[goal] min_goal_m`` before its reset is refused."""

OBS_LIMIT = 1.0e6
"""Bound of every observation component. A scaled observation past it (or non-finite) means the
simulation has left any physical regime: the step counts as unstable, never as a clipped value."""

REWARD_TERMS = ("goal_distance", "effort", "success", "unstable")
"""Names of the reward terms, in the order they are summed; ``info["reward_<name>"]`` holds each."""


@dataclass(frozen=True)
class Episodes:
    """What :meth:`Task.sample_episodes` draws for a set of envs, each array with that env axis first."""

    sites: IntArray
    """Probe site vertices, (E, K), int64."""
    frames: FloatArray
    """Contact frames (n, t1, t2) of the sites, (E, K, 3, 3)."""
    weights: FloatArray
    """Force share of every vertex for each probe, (E, K, N); rows sum to 1."""
    goal_action: FloatArray
    """The admissible action that produced each goal, (E, K * P)."""
    desired: NDArray[np.float32]
    """Scaled goal marker displacements, (E, 3 M), float32."""


@dataclass(frozen=True)
class Evaluation:
    """:meth:`Task.evaluate` of one step for B envs, each (B,)."""

    terms: dict[str, FloatArray]
    """The weighted reward terms by name (:data:`REWARD_TERMS`)."""
    reward: FloatArray
    """Their sum, float64."""
    success: BoolArray
    """Goal reached on a step that did not diverge."""
    goal_error_m: FloatArray
    """RMS marker error, m."""
    effort: FloatArray
    """Unweighted effort ``mean_k (|F_k| / max_force_n)^2``."""
    hold: IntArray
    """Consecutive successful steps including this one, int64."""
    terminated: BoolArray
    """Diverged, or held success for ``[episode] hold_steps`` steps (or, with tools, went unsafe where
    the scene ends on it)."""
    extra: dict[str, NDArray[Any]] = field(default_factory=dict)
    """The task's own per-step info arrays (its ``extra_info_keys``), each (B,)."""


@dataclass(frozen=True)
class StepValues:
    """What a task's action does in one step of B envs: the physics' :class:`Control` and the per-env
    arrays the batch adopts for the envs whose step is committed (each with the env axis first)."""

    control: Control
    """External forces and tool motion over the control period."""
    values: dict[str, NDArray[Any]]
    """Batch field name -> new value, (B, ...): e.g. the probe forces, or the tools' pose and force."""
    report: dict[str, NDArray[Any]] = field(default_factory=dict)
    """What the step's evaluation reads besides (e.g. the action's effort), never stored in the batch."""


def task_constants(built: BuiltScene) -> dict[str, Any]:
    """The constants every task derives alike from a built scene (keywords of :class:`GoalTask`)."""
    scene, model = built.scene, built.model
    geometry = model
    if model.dtype != "float64":
        wide = replace(scene, simulation=replace(scene.simulation, dtype="float64"))
        geometry = build_model(wide, built.mesh)
    centroid = geometry.rest_positions.mean(axis=0)
    scale = scene.goal.displacement_scale_m or 0.1 * geometry.bounding_radius
    settle_model = goals.settle_model(model, geometry, scene.goal)
    settle_steps = goals.settle_steps(scene.goal, scene.simulation)
    if scene.episode.start_settle_s > 0.0:
        start = goals.settled_start(built, settle_model, geometry)
        model, geometry = model.replace(start_positions=start), geometry.replace(start_positions=start)
        settle_model = goals.settle_model(model, geometry, scene.goal)
        built = replace(built, model=model)
    return {
        "built": built,
        "markers": goals.marker_vertices(geometry, scene.goal, scene.source),
        "normals": physics_probes.rest_normals(geometry),
        "length_scale_m": float(scale),
        "settle_steps": settle_steps,
        "settle_model": settle_model,
        "site_positions": (geometry.rest_positions - centroid) / geometry.bounding_radius,
        "geometry": geometry,
        "simulator": built.simulator(),
        "settle_simulator": built.simulator(settle_model, substeps=settle_steps),
    }


KIND_ENVS = {"reach": "CavityReach-v0", "tool_reach": "CavityToolReach-v0"}
"""The env id that runs each RL scene kind."""


def check_kind(scene: Scene, kind: str) -> None:
    """Refuse a scene of another kind than ``kind``, naming the env or command that runs it."""
    if scene.kind == kind:
        return
    if scene.kind == "experiment":
        raise SceneError(
            f"{scene.source}: scene {scene.name!r} is an experiment (kind = {scene.kind!r}), not an RL"
            f" task: run it with `cavity-env press-release --scenario {scene.name}`; RL scenes have"
            " kind = 'reach' or 'tool_reach' (`cavity-env scenes` lists them)",
            ("kind",),
        )
    raise SceneError(
        f"{scene.source}: scene {scene.name!r} has kind = {scene.kind!r}: it is a task of"
        f" {KIND_ENVS.get(scene.kind, '?')}, not of {KIND_ENVS.get(kind, kind)} (which takes kind ="
        f" {kind!r} scenes)",
        ("kind",),
    )


@dataclass(frozen=True, eq=False)
class GoalTask:
    """What every task shares: a scene's markers and scales, goal vectors, success, the reward sum and
    HER's relabelling. The reach task (:class:`Task`, force probes) and the tool task
    (:class:`cavity_env.envs.tools.ToolTask`) add how the agent acts and what it observes, through
    the hooks the batch core calls (:meth:`new_batch`, :meth:`start`, :meth:`act`,
    :meth:`observe_step`, :meth:`evaluate_step`)."""

    built: BuiltScene
    """The scene with its mesh and physics model."""
    markers: IntArray
    """Marker vertices whose displacement is the goal, (M,), int64."""
    normals: FloatArray
    """Outward unit normals of the rest shape, (N, 3), float64."""
    length_scale_m: float
    """Length dividing displacements in observations and goals, m."""
    settle_steps: int
    """Physics steps that settle a goal."""
    settle_model: Model
    """The model that settles goals: the physics model in ``[goal] settle_dtype``."""
    site_positions: FloatArray
    """Every vertex's rest position relative to the rest centroid over the bounding radius, (N, 3),
    float64: what the observation reports for a site (from :attr:`geometry`)."""
    geometry: Model
    """The physics model's float64 twin, built from the mesh's own positions and masses. The task's
    geometry comes from it (markers, sites, normals, patch weights, observed site positions, the
    length scale), so ``[simulation] dtype`` changes the precision of the physics and not which
    episodes a seed draws."""
    simulator: Simulator
    """The scene's physics: one advance is one control period."""
    settle_simulator: Simulator
    """Goal settling: :attr:`settle_model` advanced :attr:`settle_steps` steps in one call."""

    kind: ClassVar[str] = ""
    """The scene ``kind`` this task runs."""
    reward_names: ClassVar[tuple[str, ...]] = REWARD_TERMS
    """Names of the reward terms, in the order they are summed; ``info["reward_<name>"]`` holds each."""
    extra_info_keys: ClassVar[tuple[str, ...]] = ()
    """Per-step info keys of this task beyond the shared ones (:func:`cavity_env.envs.core.info_keys`)."""

    @classmethod
    def from_built(cls, built: BuiltScene) -> Any:
        """The task of a built scene."""
        raise NotImplementedError

    @classmethod
    def load(
        cls, scenario: str | os.PathLike[str] | Scene, overrides: Mapping[str, Any] | None = None
    ) -> Any:
        """Load (name, path or :class:`Scene`), override, validate and build a scene into a task."""
        if isinstance(scenario, Scene):
            if overrides:
                raise ValueError("overrides apply to a scene name or path, not to a Scene object")
            scene = scenario
        else:
            scene = load_scene(scenario, overrides)
        return cls.from_built(build_scene(scene))

    @property
    def scene(self) -> Scene:
        """The validated scene."""
        return self.built.scene

    @property
    def model(self) -> Model:
        """The frozen physics model."""
        return self.built.model

    @property
    def n_markers(self) -> int:
        """Number of markers M."""
        return int(self.markers.size)

    @property
    def goal_dim(self) -> int:
        """Length of achieved/desired goal vectors, 3 M."""
        return 3 * self.n_markers

    @property
    def action_dim(self) -> int:
        """Length of the action vector."""
        raise NotImplementedError

    @property
    def obs_dim(self) -> int:
        """Length of the ``observation`` vector."""
        raise NotImplementedError

    @cached_property
    def reward_keys(self) -> tuple[str, ...]:
        """``reward_<name>`` of each reward term, in :attr:`reward_names` order (the step info's keys)."""
        return tuple(f"reward_{name}" for name in self.reward_names)

    @cached_property
    def velocity_scale(self) -> float:
        """Factor turning a velocity (m/s) into length-scale units per control period."""
        return self.scene.simulation.control_dt_s / self.length_scale_m

    @cached_property
    def marker_rest(self) -> FloatArray:
        """Start positions of the markers (the rest shape, or the settled start of ``[episode]
        start_settle_s``), (M, 3), in the model's dtype (gathered once, not per step)."""
        return self.model.start[self.markers]

    def observation_parts(self) -> list[tuple[str, int]]:
        """The parts of the ``observation`` vector in order, with their lengths."""
        raise NotImplementedError

    # -- hooks of the batch core (cavity_env.envs.core) -------------------------------------------
    def new_batch(self, size: int) -> Any:
        """B envs at rest with placeholder episodes (a :class:`cavity_env.envs.core.Batch`)."""
        raise NotImplementedError

    def sample_episodes(self, rngs: Sequence[np.random.Generator], sites: IntArray | None = None) -> Any:
        """New episodes for ``len(rngs)`` envs, env i drawing from ``rngs[i]`` (:meth:`draw_episodes`).

        With ``[goal] min_goal_m`` > 0, an env whose settled goal's RMS marker displacement is below it
        draws again from its own generator (sites too, unless given), up to :data:`MAX_GOAL_DRAWS` draws;
        past that the reset is refused naming the key (nothing has changed: the batch core starts
        episodes only after they are drawn)."""
        episodes = self.draw_episodes(rngs, sites)
        least = self.scene.goal.min_goal_m
        if least <= 0.0:
            return episodes
        given = (
            None if sites is None else np.broadcast_to(np.asarray(sites), (len(rngs), *np.shape(sites)[-1:]))
        )
        for draw in range(1, MAX_GOAL_DRAWS + 1):
            size = self.goal_size_m(episodes.desired)
            small = np.flatnonzero(size < least)
            if small.size == 0:
                return episodes
            if draw == MAX_GOAL_DRAWS:
                break
            again = self.draw_episodes([rngs[int(i)] for i in small], None if given is None else given[small])
            for f in fields(episodes):
                getattr(episodes, f.name)[small] = getattr(again, f.name)
        raise SceneError(
            f"{self.scene.source}: [goal] min_goal_m = {least:g}: {small.size} of {len(rngs)} goals"
            f" stayed below it after {MAX_GOAL_DRAWS} draws (their RMS marker displacement, m:"
            f" {np.round(size[small], 6).tolist()[:4]}); lower it, or raise the goal forces or depths",
            ("goal.min_goal_m",),
        )

    def draw_episodes(self, rngs: Sequence[np.random.Generator], sites: IntArray | None = None) -> Any:
        """One draw of new episodes for ``len(rngs)`` envs (no goal-size check): the task's sampler."""
        raise NotImplementedError

    def start(self, batch: Any, idx: IntArray, episodes: Any, rest: State) -> FloatArray:
        """Put ``episodes`` into rows ``idx`` of ``batch`` (physics already at ``rest``); returns their
        observations at rest, (E, obs_dim), float64."""
        raise NotImplementedError

    def check_action(self, action: Any, batch: int | None = None) -> tuple[FloatArray, BoolArray]:
        """Validate actions and clip them to [-1, 1]: ``(clipped (B, A) float64, clipped_flag (B,))``.

        ``batch=None`` expects one action of shape (A,); an int B expects (B, A). A wrong shape, a
        non-numeric dtype or a non-finite element raises ``ValueError`` naming it; nothing is changed,
        so the next valid step works.
        """
        dim = self.action_dim
        expected = (dim,) if batch is None else (batch, dim)
        arr = np.asarray(action)
        if arr.dtype.kind not in "fiu":
            raise ValueError(
                f"action: dtype {arr.dtype} is not a real number type; expected float32 (the action space)"
                " or another float/int type"
            )
        if arr.shape != expected:
            raise ValueError(f"action: shape {arr.shape}, expected {expected} ({self.action_layout()})")
        values = arr.astype(np.float64).reshape(-1, dim)
        notify_compile(fused.clip_unit, (values,), None)  # a first call that compiles says so
        clipped, flag, first_bad = fused.clip_unit(values)  # np.clip's values, one compiled pass
        if first_bad >= 0:
            b, i = divmod(int(first_bad), dim)
            where = f"action[{i}]" if batch is None else f"action[{b}, {i}]"
            raise ValueError(f"{where} ({self.component_name(i)}) = {float(values[b, i])}: must be finite")
        return clipped, flag

    def action_layout(self) -> str:
        """The action's layout in words, for error messages."""
        raise NotImplementedError

    def component_name(self, index: int) -> str:
        """The name of flat action element ``index``, for error messages."""
        raise NotImplementedError

    def act(self, batch: Any, action: FloatArray) -> StepValues:
        """What clipped actions (B, A) do over the next control period."""
        raise NotImplementedError

    def observe_step(self, new: State, batch: Any, step: StepValues) -> FloatArray:
        """Observations (B, obs_dim), float64, of the state a step reached (may add sensed values to
        ``step.values``)."""
        raise NotImplementedError

    def evaluate_step(self, batch: Any, step: StepValues, unstable: BoolArray) -> Evaluation:
        """One step's reward terms, success, hold and termination (``batch`` holds the committed goals)."""
        raise NotImplementedError

    def outcome(
        self,
        terms: Mapping[str, FloatArray],
        error_m: FloatArray,
        success: BoolArray,
        effort: FloatArray,
        unstable: BoolArray,
        hold: IntArray,
        ends: BoolArray | bool = False,
        extra: dict[str, NDArray[Any]] | None = None,
    ) -> Evaluation:
        """A step's :class:`Evaluation` from its weighted ``terms`` (summed in :attr:`reward_names` order)
        and success: the hold count after it (``hold`` before), and termination on divergence, on held
        success (``[episode] hold_steps``) or where the task says (``ends``)."""
        ordered = {name: terms[name] for name in self.reward_names}
        held = np.where(success, hold + 1, 0)
        hold_limit = self.scene.episode.hold_steps
        return Evaluation(
            terms=ordered,
            reward=total_reward(ordered),
            success=success,
            goal_error_m=error_m,
            effort=effort,
            hold=held,
            terminated=unstable | ((hold_limit > 0) & (held >= hold_limit)) | ends,
            extra={} if extra is None else extra,
        )

    def refused(self, step: StepValues) -> BoolArray | bool:
        """Envs whose step went beyond what the model can answer (refused like a divergence); none here."""
        return False

    # -- goals, success, reward ---------------------------------------------------------------------
    def achieved_goal(self, x: FloatArray) -> FloatArray:
        """Scaled marker displacements from rest, (B, 3 M), float64, from positions (B, N, 3) in m."""
        d = x[:, self.markers] - self.marker_rest
        return d.reshape(x.shape[0], -1) / self.length_scale_m

    def goal_size_m(self, desired: Any) -> FloatArray:
        """RMS marker displacement of goals (..., 3 M) in metres: the error of staying at rest."""
        return self.goal_error_m(desired, np.zeros(np.shape(desired)))

    def goal_error_m(self, achieved: Any, desired: Any) -> FloatArray:
        """RMS marker error in metres, (...,), from scaled goal vectors (..., 3 M)."""
        diff = np.asarray(achieved, dtype=np.float64) - np.asarray(desired, dtype=np.float64)
        per_marker = (diff * diff).reshape(*diff.shape[:-1], -1, 3).sum(axis=-1)
        # sum / M is np.mean's own arithmetic (the same pairwise sum, one division), without its overhead.
        return np.sqrt(per_marker.sum(axis=-1) / per_marker.shape[-1]) * self.length_scale_m

    def is_success(self, error_m: FloatArray, unstable: BoolArray, desired: Any = None) -> BoolArray:
        """Success: the RMS marker error is below ``success_threshold_m`` (and, with ``[goal]
        success_fraction`` f > 0, at most f times the RMS marker displacement of the ``desired`` goal
        (..., 3 M)), on a step that did not diverge."""
        goal = self.scene.goal
        ok = np.asarray(error_m) < goal.success_threshold_m
        if goal.success_fraction > 0.0:
            if desired is None:
                raise ValueError("is_success: [goal] success_fraction > 0 needs the desired goals")
            # <=: a goal equal to the achieved one (HER's relabelling) is reached even at rest, size 0
            ok = ok & (np.asarray(error_m) <= goal.success_fraction * self.goal_size_m(desired))
        return ok & ~np.asarray(unstable, dtype=bool)

    def goal_tolerance_m(self, desired: Any) -> FloatArray:
        """The RMS marker error a goal (..., 3 M) allows, m: ``success_threshold_m``, or with ``[goal]
        success_fraction`` f > 0 ``min(success_threshold_m, f * max(goal size, min_goal_m))`` (the
        floor keeps a relabelled goal at rest, size 0, from dividing by 0)."""
        goal = self.scene.goal
        size = self.goal_size_m(desired)
        if goal.success_fraction == 0.0:
            return np.full(np.shape(size), goal.success_threshold_m)
        return np.minimum(goal.success_threshold_m, goal.success_fraction * np.maximum(size, goal.min_goal_m))

    def goal_distance_scale_m(self, desired: Any) -> Any:
        """What divides the error in the goal_distance term (``[reward] goal_distance_scale``), m."""
        if self.scene.reward.goal_distance_scale == "tolerance":
            return self.goal_tolerance_m(desired)
        return self.scene.goal.success_threshold_m

    def goal_terms(self, error_m: Any, success: Any, unstable: Any, desired: Any) -> dict[str, FloatArray]:
        """The weighted terms every task has, each (...,) float64:

        * ``goal_distance = -goal_distance_weight * error / scale``, the scale being
          ``success_threshold_m`` or the ``desired`` goal's tolerance (:meth:`goal_distance_scale_m`):
          dense, 1 at the edge of success (of every goal, with the tolerance);
        * ``success = success_bonus`` while the goal is reached (``success``, from :meth:`is_success`);
        * ``unstable = -unstable_penalty`` on the step that diverged (bounded).
        """
        w: RewardSpec = self.scene.reward
        err = np.asarray(error_m, dtype=np.float64)
        bad = np.asarray(unstable, dtype=bool)
        return {
            "goal_distance": -w.goal_distance_weight * err / self.goal_distance_scale_m(desired),
            "success": w.success_bonus * np.asarray(success, dtype=np.float64),
            "unstable": -w.unstable_penalty * bad.astype(np.float64),
        }

    def info_terms(self, info: Any, shape: tuple[int, ...]) -> dict[str, FloatArray]:
        """The weighted goal-independent terms (all but :meth:`goal_terms`) of steps, from their ``info``."""
        raise NotImplementedError

    def compute_reward(self, achieved: Any, desired: Any, info: Any) -> FloatArray:
        """Reward for goal vectors (..., 3 M), vectorised: HER relabels goals and calls this.

        The goal-independent terms come from ``info`` (:meth:`info_terms`; ``unstable`` too). An info
        without them (SB3's ``HerReplayBuffer`` passes empty dicts unless ``copy_info_dict=True``) counts
        as no effort and no divergence, so the relabelled reward is then its goal terms only; pass
        ``copy_info_dict=True`` for the exact step reward.
        """
        a = self._goal_array("achieved_goal", achieved)
        d = self._goal_array("desired_goal", desired)
        if a.shape != d.shape:
            raise ValueError(f"desired_goal: shape {d.shape} differs from achieved_goal's {a.shape}")
        err = self.goal_error_m(a, d)
        fixed = self.info_terms(info, err.shape)
        unstable = _info_field(info, "unstable", err.shape, bool, False)
        terms = {**self.goal_terms(err, self.is_success(err, unstable, d), unstable, d), **fixed}
        return total_reward({name: terms[name] for name in self.reward_names})

    def _goal_array(self, name: str, value: Any) -> FloatArray:
        """A goal vector (..., 3 M) as float64, checked: numeric, the right last axis, finite."""
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name}: not an array of numbers ({err})") from None
        if arr.ndim == 0 or arr.shape[-1] != self.goal_dim:
            raise ValueError(f"{name}: shape {arr.shape}: its last axis must be 3 M = {self.goal_dim}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name}: must be finite (it holds NaN or inf)")
        return arr


@dataclass(frozen=True, eq=False)
class Task(GoalTask):
    """Everything a scene fixes for the reach task (force probes); shared by all envs of a batch."""

    candidates: IntArray
    """Vertices a probe may touch, (C,), int64 (the K fixed sites for fixed placement)."""

    kind: ClassVar[str] = "reach"

    @classmethod
    def from_built(cls, built: BuiltScene) -> Task:
        """Derive the task constants of a built scene (refusing sizes the schema cannot check)."""
        scene = built.scene
        check_kind(scene, cls.kind)
        constants = task_constants(built)
        geometry = constants["geometry"]
        probes.check_patch_radius(geometry, scene.probes, scene.source)
        return cls(candidates=probes.site_candidates(geometry, scene.probes, scene.source), **constants)

    @property
    def n_probes(self) -> int:
        """Number of probes K."""
        return self.scene.probes.count

    @property
    def n_sites(self) -> int:
        """Sites per episode (one per probe)."""
        return self.n_probes

    @property
    def components(self) -> int:
        """Action components per probe P (1 or 3)."""
        return probes.components_per_probe(self.scene.probes)

    @property
    def action_dim(self) -> int:
        """Length of the action vector, K * P."""
        return self.n_probes * self.components

    @property
    def obs_dim(self) -> int:
        """Length of the ``observation`` vector, 6 M + 9 K (see :func:`observation_layout`)."""
        return 6 * self.n_markers + 9 * self.n_probes

    def observation_parts(self) -> list[tuple[str, int]]:
        """The parts of the ``observation`` vector in order, with their lengths."""
        m3, k3 = 3 * self.n_markers, 3 * self.n_probes
        names = ("marker_displacement", "marker_velocity", "probe_site", "probe_normal", "probe_force")
        return list(zip(names, (m3, m3, k3, k3, k3), strict=True))

    def action_layout(self) -> str:
        """``"K probes x P components"``."""
        return f"{self.n_probes} probes x {self.components} components"

    def component_name(self, index: int) -> str:
        """``"probe k <component>"`` for flat action element ``index``."""
        return probes.component_name(self.scene.probes, index)

    # -- hooks of the batch core ------------------------------------------------------------------
    def new_batch(self, size: int) -> Any:
        """B envs at rest, placeholder sites, zero goals: a :class:`~cavity_env.envs.core.ReachBatch`."""
        k = self.n_probes
        sites = np.broadcast_to(self.candidates[:k], (size, k)).copy()
        return ReachBatch(
            **shared_fields(self, size),
            sites=sites,
            frames=physics_probes.contact_frames(self.normals, sites),
            weights=physics_probes.patch_weights(self.geometry, sites, self.scene.probes.patch_radius_m),
            forces=np.zeros((size, k, 3)),
            goal_action=np.zeros((size, self.action_dim)),
        )

    def start(self, batch: Any, idx: IntArray, episodes: Any, rest: State) -> FloatArray:
        """Probe sites, frames, weights and goals of ``episodes`` into rows ``idx``; observations at rest."""
        batch.sites[idx] = episodes.sites
        batch.frames[idx] = episodes.frames
        batch.weights[idx] = episodes.weights
        batch.forces[idx] = 0.0
        batch.goal_action[idx] = episodes.goal_action
        batch.desired[idx] = episodes.desired
        return self.observe(rest.x, rest.v, episodes.sites, batch.forces[idx])

    def act(self, batch: Any, action: FloatArray) -> StepValues:
        """Probe forces from clipped actions, spread over their patches as external forces.

        :meth:`probe_forces` and :func:`~cavity_env.physics.probes.vertex_forces` in one compiled
        call (:func:`cavity_env.envs.fused.probe_step`, the same values)."""
        spec = self.scene.probes
        args = (
            batch.frames,
            action,
            batch.weights,
            spec.mode == "push",
            spec.max_force_n,
            spec.friction_coefficient,
        )
        notify_compile(fused.probe_step, args, batch.weights.dtype.char)
        forces, f_ext = fused.probe_step(*args)
        return StepValues(Control(f_ext), {"forces": forces})

    def observe_step(self, new: State, batch: Any, step: StepValues) -> FloatArray:
        """:meth:`observe` of the new state with the step's probe forces (its compiled twin,
        :func:`cavity_env.envs.fused.reach_observe`: the same values)."""
        args = (
            new.x,
            new.v,
            self.markers,
            self.marker_rest,
            self._observe_scales,
            self.site_positions,
            self.normals,
            batch.sites,
            step.values["forces"],
            self.scene.probes.max_force_n,
        )
        notify_compile(fused.reach_observe, args, new.x.dtype.char)
        result: FloatArray = fused.reach_observe(*args)
        return result

    def evaluate_step(self, batch: Any, step: StepValues, unstable: BoolArray) -> Evaluation:
        """:meth:`evaluate` with the step's probe forces (its compiled twin,
        :func:`cavity_env.envs.fused.reach_evaluate`: the same values)."""
        args = (
            batch.achieved,
            batch.desired,
            step.values["forces"],
            unstable,
            batch.hold,
            self._evaluate_par,
            self.scene.episode.hold_steps,
        )
        notify_compile(fused.reach_evaluate, args, batch.achieved.dtype.char)
        values, success, held, terminated = fused.reach_evaluate(*args)
        return Evaluation(
            terms=dict(zip(REWARD_TERMS, values[2:6], strict=True)),
            reward=values[6],
            success=success,
            goal_error_m=values[0],
            effort=values[1],
            hold=held,
            terminated=terminated,
        )

    @cached_property
    def _observe_scales(self) -> FloatArray:
        """``(length_scale_m, velocity_scale)`` in the model dtype, as NumPy rounds the Python scalars
        of :meth:`observe` against the model's arrays."""
        return np.array([self.length_scale_m, self.velocity_scale], dtype=self.model.float_dtype)

    @cached_property
    def _evaluate_par(self) -> FloatArray:
        """The scene's numbers :func:`cavity_env.envs.fused.reach_evaluate` takes, float64."""
        goal, w = self.scene.goal, self.scene.reward
        return np.array(
            [
                self.length_scale_m,
                goal.success_threshold_m,
                goal.success_fraction,
                -w.goal_distance_weight,
                w.success_bonus,
                -w.unstable_penalty,
                -w.effort_weight,
                self.scene.probes.max_force_n,
                1.0 if w.goal_distance_scale == "tolerance" else 0.0,
                goal.min_goal_m,
            ],
            dtype=np.float64,
        )

    # -- episodes -------------------------------------------------------------------------------
    def draw_episodes(self, rngs: Sequence[np.random.Generator], sites: IntArray | None = None) -> Episodes:
        """Probe sites, then an admissible goal action, per env (``rngs[i]`` for env i, in that order);
        then every goal settles in one batched simulation of the scene's own physics.

        ``sites`` (K,) or (E, K): given probe sites (checked by :func:`reset_options`); then only the
        goal actions are drawn.
        """
        scene = self.scene
        rest = self.geometry.rest_positions
        if sites is None:
            sites = np.stack([probes.sample_sites(r, self.candidates, rest, scene.probes) for r in rngs])
        else:
            sites = np.broadcast_to(np.asarray(sites, dtype=np.int64), (len(rngs), self.n_probes)).copy()
        goal_action = np.stack(
            [goals.sample_goal_action(r, scene.goal, scene.probes, self.components) for r in rngs]
        )
        frames = physics_probes.contact_frames(self.normals, sites)
        weights = physics_probes.patch_weights(self.geometry, sites, scene.probes.patch_radius_m)
        f_ext = physics_probes.vertex_forces(weights, self.probe_forces(frames, goal_action))
        settled = goals.settle(self.settle_simulator, f_ext, scene.source, self.model)
        desired = self.achieved_goal(settled).astype(np.float32)
        if not in_bounds(desired).all():
            raise RuntimeError(
                f"{scene.source}: a settled goal exceeds the observation bound {OBS_LIMIT:g}; raise [goal]"
                " displacement_scale_m"
            )
        return Episodes(sites=sites, frames=frames, weights=weights, goal_action=goal_action, desired=desired)

    # -- actions ---------------------------------------------------------------------------------
    def probe_forces(self, frames: FloatArray, action: FloatArray) -> FloatArray:
        """Probe forces in the world frame, (B, K, 3), N, from clipped actions (B, K * P)."""
        return probes.action_to_forces(self.scene.probes, frames, action)

    # -- observation -----------------------------------------------------------------------------
    def observe(self, x: FloatArray, v: FloatArray, sites: IntArray, forces: FloatArray) -> FloatArray:
        """The flat ``observation`` vectors, (B, 6 M + 9 K), float64 (cast to float32 by the caller).

        ``x``, ``v``: positions and velocities (B, N, 3); ``sites`` (B, K); ``forces`` (B, K, 3), N.
        """
        b = x.shape[0]
        parts = [
            self.achieved_goal(x),
            v[:, self.markers].reshape(b, -1) * self.velocity_scale,
            self.site_positions[sites].reshape(b, -1),
            self.normals[sites].reshape(b, -1),
            forces.reshape(b, -1) / self.scene.probes.max_force_n,
        ]
        return np.concatenate(parts, axis=1)

    # -- reward, success, ending -----------------------------------------------------------------
    def effort(self, forces: FloatArray) -> FloatArray:
        """Mean over probes of ``(|F_k| / max_force_n)^2``, (B,), from forces (B, K, 3) in N."""
        f = forces / self.scene.probes.max_force_n
        per_probe = (f * f).sum(axis=-1)
        return per_probe.sum(axis=-1) / per_probe.shape[-1]

    def reward_terms(
        self,
        error_m: FloatArray,
        effort_value: FloatArray,
        unstable: BoolArray,
        success: BoolArray,
        desired: Any,
    ) -> dict[str, FloatArray]:
        """The named reward terms, weighted, each (...,) float64; the reward is their sum.

        :meth:`GoalTask.goal_terms` (goal_distance, success, unstable) and
        ``effort = -effort_weight * mean_k (|F_k| / max_force_n)^2``.
        """
        terms = self.goal_terms(error_m, success, unstable, desired)
        effort = -self.scene.reward.effort_weight * np.asarray(effort_value, dtype=np.float64)
        return {name: effort if name == "effort" else terms[name] for name in self.reward_names}

    def evaluate(
        self,
        achieved: NDArray[np.float32],
        desired: NDArray[np.float32],
        forces: FloatArray,
        unstable: BoolArray,
        hold: IntArray,
    ) -> Evaluation:
        """One step's reward terms, success, hold count and termination, for B envs (once per step).

        ``achieved``/``desired`` (B, 3 M) scaled goals after the step; ``forces`` (B, K, 3) N applied;
        ``unstable`` (B,) the step diverged; ``hold`` (B,) the consecutive successes before it.
        """
        err = self.goal_error_m(achieved, desired)
        effort_value = self.effort(forces)
        success = self.is_success(err, unstable, desired)
        terms = self.reward_terms(err, effort_value, unstable, success, desired)
        return self.outcome(terms, err, success, effort_value, unstable, hold)

    def info_terms(self, info: Any, shape: tuple[int, ...]) -> dict[str, FloatArray]:
        """The effort term from ``info["action_effort"]`` (the step's unweighted effort; 0 if absent)."""
        effort_value = _info_field(info, "action_effort", shape, np.float64, 0.0)
        if not np.all(np.isfinite(effort_value)) or np.any(effort_value < 0.0):
            raise ValueError("info['action_effort'] must be finite and >= 0 (the step's unweighted effort)")
        return {"effort": -self.scene.reward.effort_weight * np.asarray(effort_value, dtype=np.float64)}


def observation_space(task: GoalTask) -> spaces.Dict:
    """One env's goal-conditioned observation space: float32 vectors bounded by :data:`OBS_LIMIT`."""
    bound = np.float32(OBS_LIMIT)

    def box(n: int) -> spaces.Box:
        return spaces.Box(-bound, bound, shape=(n,), dtype=np.float32)

    return spaces.Dict(
        {
            "observation": box(task.obs_dim),
            "achieved_goal": box(task.goal_dim),
            "desired_goal": box(task.goal_dim),
        }
    )


def action_space(task: GoalTask) -> spaces.Box:
    """One env's action space: float32 in [-1, 1] (scaled to newtons or metres per second inside)."""
    return spaces.Box(-1.0, 1.0, shape=(task.action_dim,), dtype=np.float32)


def observation_layout(task: GoalTask) -> dict[str, slice]:
    """Where each part lies in the flat ``observation`` vector (the task's ``observation_parts``)."""
    parts = task.observation_parts()
    bounds = np.cumsum([0, *(size for _, size in parts)])
    return {name: slice(int(bounds[i]), int(bounds[i + 1])) for i, (name, _) in enumerate(parts)}


def in_bounds(values: FloatArray) -> BoolArray:
    """Per-row test that every component of ``values`` (B, D) is finite and within ``OBS_LIMIT``, (B,)."""
    args = (np.asarray(values), OBS_LIMIT)
    notify_compile(fused.rows_in_bounds, args, args[0].dtype.char)
    result: BoolArray = fused.rows_in_bounds(*args)
    return result


def total_reward(terms: Mapping[str, FloatArray]) -> FloatArray:
    """Sum of the terms in their order (the task's ``reward_names``; a fixed order keeps it
    bit-reproducible)."""
    names = list(terms)
    out = np.asarray(terms[names[0]], dtype=np.float64)
    for name in names[1:]:
        out = out + terms[name]
    return out


def _info_field(info: Any, key: str, shape: tuple[int, ...], dtype: Any, missing: Any) -> NDArray[Any]:
    """``info[key]`` from one info dict, a dict of arrays, or a sequence/array of info dicts.

    A dict without ``key`` gives ``missing``: SB3's HER passes empty dicts unless
    ``copy_info_dict=True`` (see :meth:`Task.compute_reward`). A malformed info is a clear error.
    """
    try:
        if isinstance(info, Mapping):
            value = np.asarray(info.get(key, missing), dtype=dtype)
        elif isinstance(info, np.ndarray | Sequence) and not isinstance(info, str | bytes):
            flat = np.asarray(info, dtype=object).reshape(-1)
            if not all(isinstance(i, Mapping) for i in flat):
                raise TypeError("info: a sequence of infos must hold dicts")
            value = np.asarray([i.get(key, missing) for i in flat], dtype=dtype).reshape(np.shape(info))
        else:
            raise TypeError(f"info must be a dict or a sequence of dicts, got {type(info).__name__}")
    except ValueError as err:
        raise ValueError(f"info[{key!r}]: not a {np.dtype(dtype).name} value ({err})") from None
    try:
        return np.broadcast_to(value, shape)
    except ValueError:
        raise ValueError(f"info[{key!r}]: shape {value.shape} does not match the goals' {shape}") from None


def split_overrides(
    owner: str, overrides: Mapping[str, Any] | None, extra: Mapping[str, Any]
) -> dict[str, Any]:
    """Scene overrides from ``overrides=`` plus the dotted keywords in ``extra`` (a shorthand).

    Any other keyword is a ``TypeError``, as Python gives for an unknown argument: callers that probe
    optional keywords (TorchRL's ``GymEnv`` tries ``frameskip``) rely on that.
    """
    unknown = sorted(key for key in extra if "." not in key)
    if unknown:
        raise TypeError(
            f"{owner}() got an unexpected keyword argument {unknown[0]!r}; scene overrides go in"
            " overrides={...} with dotted keys such as 'material.ks' (or as dotted keywords)"
        )
    if overrides is not None and not isinstance(overrides, Mapping):
        raise TypeError(
            f"{owner}(): overrides must be a mapping of dotted scene keys, got {type(overrides).__name__}"
        )
    both = set(overrides or {}) & set(extra)
    if both:
        raise TypeError(f"{owner}(): {sorted(both)[0]!r} given both in overrides= and as a keyword")
    return {**(overrides or {}), **extra}


RESET_OPTIONS = ("sites", "material_scale")
"""What ``reset(options=...)`` takes (the vector env also takes ``reset_mask``)."""


@dataclass(frozen=True)
class ResetOptions:
    """Per-reset choices, checked (see :func:`reset_options`)."""

    sites: IntArray | None = None
    """Site vertices for the new episodes (one per probe or tool), (K,) for every env or (E, K) one row
    per env reset."""
    material_scale: float | None = None
    """Factor on every stiffness of the material (ks, ks_shape, bulk modulus) for the new episodes."""


def reset_options(
    task: Any, options: Mapping[str, Any] | None, allowed_extra: Sequence[str] = ()
) -> ResetOptions:
    """Check a ``reset(options=...)`` mapping: unknown keys, site indices and the scale, with clear errors."""
    if options is None:
        return ResetOptions()
    if not isinstance(options, Mapping):
        raise TypeError(f"reset options must be a dict, got {type(options).__name__}")
    unknown = sorted(set(options) - set(RESET_OPTIONS) - set(allowed_extra))
    if unknown:
        raise ValueError(
            f"reset options: unknown key(s) {', '.join(map(repr, unknown))}; allowed:"
            f" {', '.join(map(repr, (*RESET_OPTIONS, *allowed_extra)))}"
        )
    sites = None
    if options.get("sites") is not None:
        raw = np.asarray(options["sites"])
        k = task.n_sites
        if raw.dtype.kind not in "iu" or raw.ndim not in (1, 2) or raw.shape[-1] != k:
            raise ValueError(
                f"reset options: sites must be {k} vertex indices (or rows of them), got {raw!r}"
            )
        bad = sorted(set(raw.reshape(-1).tolist()) - set(task.candidates.tolist()))
        if bad:
            raise ValueError(
                f"reset options: sites {bad} are not {'tool' if task.kind == 'tool_reach' else 'probe'}"
                f" candidates of this scene (its region allows {task.candidates.size} vertices;"
                " task.candidates lists them)"
            )
        rows = raw.reshape(-1, k)
        if any(len(set(row.tolist())) != k for row in rows):
            raise ValueError(f"reset options: sites {raw.tolist()} must be {k} distinct vertices per env")
        sites = raw.astype(np.int64)
    scale = options.get("material_scale")
    if scale is not None:
        if isinstance(scale, bool) or not isinstance(scale, int | float | np.integer | np.floating):
            raise ValueError(f"reset options: material_scale = {scale!r} must be a number")
        if not 1e-3 <= float(scale) <= 1e3:
            raise ValueError(f"reset options: material_scale = {scale!r}: out of range; allowed 0.001..1000")
        scale = float(scale)
    return ResetOptions(sites=sites, material_scale=scale)


def scaled_task(task: Any, scale: float) -> Any:
    """The task on the same scene with every stiffness times ``scale`` (refused past the stable step)."""
    base = task.scene.material
    material = replace(
        base, ks=base.ks * scale, ks_shape=base.ks_shape * scale, bulk_modulus_pa=base.bulk_modulus_pa * scale
    )
    try:
        return type(task).from_built(build_scene(replace(task.scene, material=material)))
    except SceneError as err:
        raise ValueError(f"reset options: material_scale = {scale:g}: {err}") from err
