"""Probe sites: where the task's probes touch the cavity, and the action layout per probe.

The force model (contact frames, patch weights, action -> force, the per-vertex spread) is physics
and lives in :mod:`cavity_env.physics.probes`; this module holds the task's side of it: candidate
sites from the scene's placement rule, per-episode site sampling, the patch-radius check and the
names of action components.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.physics import probes as physics_probes
from cavity_env.physics.model import Model
from cavity_env.scene.schema import SceneError
from cavity_env.scene.spec import ProbeSpec

COMPONENT_NAMES = ("normal", "tangential t1", "tangential t2")
"""Names of a probe's action components, used in error messages and docs."""


def components_per_probe(spec: ProbeSpec) -> int:
    """Action components per probe P: 1 for a frictionless push, else 3 (normal, t1, t2)."""
    return physics_probes.components_per_probe(spec.mode, spec.friction_coefficient)


def action_to_forces(spec: ProbeSpec, frames: FloatArray, action: FloatArray) -> FloatArray:
    """Probe forces (B, K, 3), N, of the scene's probes from clipped actions (B, K * P)."""
    return physics_probes.action_to_forces(
        frames,
        action,
        mode=spec.mode,
        max_force_n=spec.max_force_n,
        friction_coefficient=spec.friction_coefficient,
    )


def component_name(spec: ProbeSpec, index: int) -> str:
    """``"probe k <component>"`` for flat action element ``index``."""
    p = components_per_probe(spec)
    return f"probe {index // p} {COMPONENT_NAMES[index % p]}"


def _unit(v: NDArray[Any]) -> FloatArray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def site_candidates(model: Model, spec: ProbeSpec, source: str) -> IntArray:
    """Vertices a probe may touch, sorted int64 indices.

    ``placement = "fixed"``: one site per entry of ``directions``, the free vertex whose direction
    from the rest centroid is closest in angle to it (lowest index on ties), (K,).
    ``placement = "sampled"``: every free vertex whose rest outward normal lies within
    ``region_angle_deg`` of ``region_direction`` (a normal test works for tubes and organs, where
    "direction from the centroid" does not), (C,) with C >= K.
    """
    rest = model.rest_positions.astype(np.float64)
    free = ~np.asarray(model.pinned)
    if spec.placement == "fixed":
        centred = rest - rest.mean(axis=0)
        unit = centred / np.linalg.norm(centred, axis=1, keepdims=True)
        sites = []
        for d in spec.directions:
            cosine = np.where(free, unit @ _unit(np.asarray(d)), -np.inf)
            sites.append(int(np.argmax(cosine)))
        return np.asarray(sites, dtype=np.int64)
    candidates = region_vertices(model, spec.region_direction, spec.region_angle_deg)
    if candidates.size < spec.count:
        raise SceneError(
            f"{source}: [probes] region_angle_deg = {spec.region_angle_deg:g}: the region around"
            f" region_direction = {list(spec.region_direction)} holds {candidates.size} free vertices, fewer"
            f" than count = {spec.count} probes; widen the region or use fewer probes"
        )
    return candidates


def region_vertices(model: Model, direction: Any, angle_deg: float) -> IntArray:
    """Free vertices whose rest outward normal lies within ``angle_deg`` of ``direction``, sorted int64.

    A normal test works for tubes and organs, where "direction from the centroid" does not.
    """
    free = ~np.asarray(model.pinned)
    cos_limit = math.cos(math.radians(angle_deg))
    cosine = physics_probes.rest_normals(model) @ _unit(np.asarray(direction))
    return np.flatnonzero(free & (cosine >= cos_limit - 1e-12)).astype(np.int64)


PATCH_EDGES = 2.0
"""Smallest patch radius in mean edge lengths. At 2 the site's first ring of neighbours (about one
edge away) gets ~20 % of the site's kernel weight each; below ~1 the force collapses onto one vertex."""


def check_patch_radius(model: Model, spec: ProbeSpec, source: str) -> None:
    """Refuse a patch too small to spread a force over a ring of vertices (a spike)."""
    rest = model.rest_positions.astype(np.float64)
    edge = np.linalg.norm(rest[model.edges[:, 0]] - rest[model.edges[:, 1]], axis=1)
    smallest = PATCH_EDGES * float(edge.mean())
    if spec.patch_radius_m < smallest:
        raise SceneError(
            f"{source}: [probes] patch_radius_m = {spec.patch_radius_m:g}: out of range for this mesh;"
            f" allowed >= {smallest:.4g} m ({PATCH_EDGES:g} x its mean edge length), or a probe's force"
            " lands on a single vertex"
        )


def sample_sites(
    rng: np.random.Generator, candidates: IntArray, rest: FloatArray, spec: ProbeSpec
) -> IntArray:
    """K distinct sites for one episode, (K,), int64, drawn with ``rng``.

    Fixed placement returns the candidates as they are (no draw). Sampled sites are drawn one at a
    time, each away from the earlier ones by more than ``patch_radius_m`` where the region allows
    (two probes on one patch would act as one); if it does not, any distinct candidate is taken.
    """
    if spec.placement == "fixed":
        return candidates.copy()
    return draw_apart(rng, candidates, rest, spec.count, spec.patch_radius_m)


def draw_apart(
    rng: np.random.Generator, candidates: IntArray, rest: FloatArray, count: int, distance_m: float
) -> IntArray:
    """``count`` distinct candidates drawn one at a time with ``rng``, (count,), int64: each farther
    than ``distance_m`` from the earlier ones where the candidates allow, else any distinct one."""
    chosen: list[int] = []
    for _ in range(count):
        taken = np.isin(candidates, chosen)
        pool = candidates[~taken]
        if chosen:
            d = np.linalg.norm(rest[pool][:, None, :] - rest[chosen][None, :, :], axis=2).min(axis=1)
            apart = pool[d > distance_m]
            pool = apart if apart.size else pool
        chosen.append(int(pool[rng.integers(pool.size)]))
    return np.asarray(chosen, dtype=np.int64)
