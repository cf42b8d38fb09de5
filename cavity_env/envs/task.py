"""The reach task: constants of a scene, the observation layout, named reward terms, success.

:class:`Task` holds what one scene fixes for every episode and every env of a batch (model,
markers, probe candidates, scales). The functions below are the task's logic, written once over
batches ``(B, ...)``; the single env runs them at B = 1, the vector env at B = num_envs.

Scaling (all observations order 1, float32):

* displacements are divided by ``length_scale_m`` (``[goal] displacement_scale_m``, or 0.1 x the
  bounding radius when that is 0);
* velocities are multiplied by the control period and divided by the same length: the distance a
  marker would travel in one env step, in length-scale units;
* probe sites are rest positions relative to the rest centroid over the bounding radius;
* probe forces are divided by ``max_force_n``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from cavity_env.envs import goals, probes
from cavity_env.physics import probes as physics_probes
from cavity_env.physics.model import FloatArray, IntArray, Model
from cavity_env.scene import BuiltScene, Scene, build_model
from cavity_env.scene.spec import RewardSpec

OBS_LIMIT = 1.0e6
"""Bound of every observation component. A scaled observation past it (or non-finite) means the
simulation has left any physical regime: the step counts as unstable, never as a clipped value."""

REWARD_TERMS = ("goal_distance", "effort", "success", "unstable")
"""Names of the reward terms, in the order they are summed; ``info["reward_<name>"]`` holds each."""

BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Task:
    """Everything a scene fixes for the reach task; shared by all envs of a batch."""

    built: BuiltScene
    """The scene with its mesh and physics model."""
    markers: IntArray
    """Marker vertices whose displacement is the goal, (M,), int64."""
    candidates: IntArray
    """Vertices a probe may touch, (C,), int64 (the K fixed sites for fixed placement)."""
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
    float64: what the observation reports for a probe site (from :attr:`geometry`)."""
    geometry: Model
    """The physics model's float64 twin, built from the mesh's own positions and masses. The task's
    geometry comes from it (markers, probe candidates and sites, normals, patch weights, observed site
    positions, the length scale), so ``[simulation] dtype`` changes the precision of the physics and
    not which episodes a seed draws."""

    @classmethod
    def from_built(cls, built: BuiltScene) -> Task:
        """Derive the task constants of a built scene (refusing sizes the schema cannot check)."""
        scene, model = built.scene, built.model
        geometry = model
        if model.dtype != "float64":
            wide = replace(scene, simulation=replace(scene.simulation, dtype="float64"))
            geometry = build_model(wide, built.mesh)
        probes.check_patch_radius(geometry, scene.probes, scene.source)
        centroid = geometry.rest_positions.mean(axis=0)
        scale = scene.goal.displacement_scale_m or 0.1 * geometry.bounding_radius
        return cls(
            built=built,
            markers=goals.marker_vertices(geometry, scene.goal, scene.source),
            candidates=probes.site_candidates(geometry, scene.probes, scene.source),
            normals=physics_probes.rest_normals(geometry),
            length_scale_m=float(scale),
            settle_steps=goals.settle_steps(scene.goal, scene.simulation),
            settle_model=goals.settle_model(model, geometry, scene.goal),
            site_positions=(geometry.rest_positions - centroid) / geometry.bounding_radius,
            geometry=geometry,
        )

    @property
    def scene(self) -> Scene:
        """The validated scene."""
        return self.built.scene

    @property
    def model(self) -> Model:
        """The frozen physics model."""
        return self.built.model

    @property
    def n_probes(self) -> int:
        """Number of probes K."""
        return self.scene.probes.count

    @property
    def n_markers(self) -> int:
        """Number of markers M."""
        return int(self.markers.size)

    @property
    def components(self) -> int:
        """Action components per probe P (1 or 3)."""
        return probes.components_per_probe(self.scene.probes)

    @property
    def action_dim(self) -> int:
        """Length of the action vector, K * P."""
        return self.n_probes * self.components

    @property
    def goal_dim(self) -> int:
        """Length of achieved/desired goal vectors, 3 M."""
        return 3 * self.n_markers

    @property
    def obs_dim(self) -> int:
        """Length of the ``observation`` vector, 6 M + 9 K (see :func:`observation_layout`)."""
        return 6 * self.n_markers + 9 * self.n_probes

    @property
    def velocity_scale(self) -> float:
        """Factor turning a velocity (m/s) into length-scale units per control period."""
        return self.scene.simulation.control_dt_s / self.length_scale_m


def observation_space(task: Task) -> spaces.Dict:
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


def action_space(task: Task) -> spaces.Box:
    """One env's action space: float32 in [-1, 1], K * P components (scaled to newtons inside)."""
    return spaces.Box(-1.0, 1.0, shape=(task.action_dim,), dtype=np.float32)


def observation_layout(task: Task) -> dict[str, slice]:
    """Where each part lies in the flat ``observation`` vector."""
    m3, k3 = 3 * task.n_markers, 3 * task.n_probes
    bounds = np.cumsum([0, m3, m3, k3, k3, k3])
    names = ("marker_displacement", "marker_velocity", "probe_site", "probe_normal", "probe_force")
    return {name: slice(int(bounds[i]), int(bounds[i + 1])) for i, name in enumerate(names)}


def achieved_goal(task: Task, x: FloatArray) -> FloatArray:
    """Scaled marker displacements from rest, (B, 3 M), float64, from positions (B, N, 3) in m."""
    d = x[:, task.markers] - task.model.rest_positions[task.markers]
    return d.reshape(x.shape[0], -1) / task.length_scale_m


def observation(task: Task, x: FloatArray, v: FloatArray, sites: IntArray, forces: FloatArray) -> FloatArray:
    """The flat ``observation`` vectors, (B, 6 M + 9 K), float64 (cast to float32 by the caller).

    ``x``, ``v``: positions and velocities (B, N, 3); ``sites`` (B, K); ``forces`` (B, K, 3), N.
    """
    b = x.shape[0]
    site_pos = task.site_positions[sites]
    parts = [
        achieved_goal(task, x),
        v[:, task.markers].reshape(b, -1) * task.velocity_scale,
        site_pos.reshape(b, -1),
        task.normals[sites].reshape(b, -1),
        forces.reshape(b, -1) / task.scene.probes.max_force_n,
    ]
    return np.concatenate(parts, axis=1)


def in_bounds(values: FloatArray) -> BoolArray:
    """Per-row test that every component is finite and within ``OBS_LIMIT``, (B,)."""
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(values) <= OBS_LIMIT, axis=1)


def goal_error_m(task: Task, achieved: Any, desired: Any) -> FloatArray:
    """RMS marker error in metres, (...,), from scaled goal vectors (..., 3 M)."""
    diff = np.asarray(achieved, dtype=np.float64) - np.asarray(desired, dtype=np.float64)
    per_marker = np.sum(diff.reshape(*diff.shape[:-1], -1, 3) ** 2, axis=-1)
    return np.sqrt(np.mean(per_marker, axis=-1)) * task.length_scale_m


def effort(task: Task, forces: FloatArray) -> FloatArray:
    """Mean over probes of ``(|F_k| / max_force_n)^2``, (B,), from forces (B, K, 3) in N."""
    f = forces / task.scene.probes.max_force_n
    return np.mean(np.sum(f * f, axis=-1), axis=-1)


def is_success(task: Task, error_m: FloatArray, unstable: BoolArray) -> BoolArray:
    """Success: the RMS marker error is below ``success_threshold_m`` and the step did not diverge."""
    return (np.asarray(error_m) < task.scene.goal.success_threshold_m) & ~np.asarray(unstable, dtype=bool)


def reward_terms(
    task: Task, error_m: FloatArray, effort_value: FloatArray, unstable: BoolArray
) -> dict[str, FloatArray]:
    """The named reward terms, weighted, each (...,) float64; the reward is their sum.

    * ``goal_distance = -goal_distance_weight * error / success_threshold_m``: dense, 1 at the edge
      of success;
    * ``effort = -effort_weight * mean_k (|F_k| / max_force_n)^2``;
    * ``success = success_bonus`` while the goal is reached;
    * ``unstable = -unstable_penalty`` on the step that diverged (bounded).
    """
    w: RewardSpec = task.scene.reward
    err = np.asarray(error_m, dtype=np.float64)
    bad = np.asarray(unstable, dtype=bool)
    return {
        "goal_distance": -w.goal_distance_weight * err / task.scene.goal.success_threshold_m,
        "effort": -w.effort_weight * np.asarray(effort_value, dtype=np.float64),
        "success": w.success_bonus * is_success(task, err, bad).astype(np.float64),
        "unstable": -w.unstable_penalty * bad.astype(np.float64),
    }


def total_reward(terms: Mapping[str, FloatArray]) -> FloatArray:
    """Sum of the terms in :data:`REWARD_TERMS` order (a fixed order keeps it bit-reproducible)."""
    out = np.asarray(terms[REWARD_TERMS[0]], dtype=np.float64)
    for name in REWARD_TERMS[1:]:
        out = out + terms[name]
    return out


def _info_field(info: Any, key: str, shape: tuple[int, ...], dtype: Any, missing: Any) -> NDArray[Any]:
    """``info[key]`` from one info dict, a dict of arrays, or a sequence/array of info dicts.

    A dict without ``key`` gives ``missing``: SB3's HER passes empty dicts unless
    ``copy_info_dict=True`` (see :func:`compute_reward`).
    """
    if isinstance(info, Mapping):
        value = np.asarray(info.get(key, missing), dtype=dtype)
    elif isinstance(info, np.ndarray | Sequence):
        flat = np.asarray(info, dtype=object).reshape(-1)
        value = np.asarray([i.get(key, missing) for i in flat], dtype=dtype).reshape(np.shape(info))
    else:
        raise TypeError(f"info must be a dict or a sequence of dicts, got {type(info).__name__}")
    return np.broadcast_to(value, shape)


def compute_reward(task: Task, achieved: Any, desired: Any, info: Any) -> FloatArray:
    """Reward for goal vectors (..., 3 M), vectorised: HER relabels goals and calls this.

    The goal-independent terms come from ``info``: ``action_effort`` and ``unstable``. An info without
    them (SB3's ``HerReplayBuffer`` passes empty dicts unless ``copy_info_dict=True``) counts as no
    effort and no divergence, so the relabelled reward is then its goal terms only; pass
    ``copy_info_dict=True`` for the exact step reward.
    """
    err = goal_error_m(task, achieved, desired)
    effort_value = _info_field(info, "action_effort", err.shape, np.float64, 0.0)
    unstable = _info_field(info, "unstable", err.shape, bool, False)
    return total_reward(reward_terms(task, err, effort_value, unstable))
