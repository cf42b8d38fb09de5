"""Contact probes: where they touch the cavity, and how an action becomes per-vertex forces.

A probe is a contact at one surface vertex (its *site*). Its force is spread over a patch of free
vertices around the site with a smooth compact kernel, weights summing to 1, so the probe's total
force is exactly the commanded one and no single vertex takes a spike. Each probe acts in a contact
frame fixed at the rest surface for the episode (outward normal ``n`` and tangents ``t1``, ``t2``):
a probe is a rigid tool pressed along a fixed axis, which keeps the action -> force map linear in
the state and costs nothing per step.

Action per probe, in [-1, 1]: ``(a_n[, a_t1, a_t2])``.

* ``push``: normal force ``f_n = max_force * max(a_n, 0)`` pointing inwards (``-n``); contacts
  push, they do not pull, and ``a_n <= 0`` means "not touching". The tangential part is
  ``mu * f_n * (a_t1, a_t2)`` with ``(a_t1, a_t2)`` projected into the unit disk, so it always lies
  inside the friction cone ``|f_t| <= mu f_n``.
* ``grasp``: the tissue is held, so ``f_n = max_force * a_n`` may pull (``a_n < 0``) and the
  tangential part is ``mu * max_force * (a_t1, a_t2)`` (disk-projected), independent of ``f_n``.

With ``mode = "push"`` and ``friction_coefficient = 0`` the tangential inputs could do nothing, so
each probe takes a single action component.

Everything here is a pure function over batches: sites ``(B, K)``, frames ``(B, K, 3, 3)``,
weights ``(B, K, N)``, actions ``(B, K * P)``, forces ``(B, K, 3)``.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numpy.typing import NDArray

from cavity_env.mesh import vertex_normals
from cavity_env.physics.model import FloatArray, IntArray, Model
from cavity_env.scene.schema import SceneError
from cavity_env.scene.spec import ProbeSpec

COMPONENT_NAMES = ("normal", "tangential t1", "tangential t2")
"""Names of a probe's action components, used in error messages and docs."""


def components_per_probe(spec: ProbeSpec) -> int:
    """Action components per probe P: 1 for a frictionless push, else 3 (normal, t1, t2)."""
    return 1 if spec.mode == "push" and spec.friction_coefficient == 0.0 else 3


def component_name(spec: ProbeSpec, index: int) -> str:
    """``"probe k <component>"`` for flat action element ``index``."""
    p = components_per_probe(spec)
    return f"probe {index // p} {COMPONENT_NAMES[index % p]}"


def rest_normals(model: Model) -> FloatArray:
    """Outward unit vertex normals of the rest shape, (N, 3), float64."""
    return vertex_normals(model.rest_positions.astype(np.float64), model.faces)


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
    cos_limit = math.cos(math.radians(spec.region_angle_deg))
    cosine = rest_normals(model) @ _unit(np.asarray(spec.region_direction))
    candidates = np.flatnonzero(free & (cosine >= cos_limit - 1e-12)).astype(np.int64)
    if candidates.size < spec.count:
        raise SceneError(
            f"{source}: [probes] region_angle_deg = {spec.region_angle_deg:g}: the region around"
            f" region_direction = {list(spec.region_direction)} holds {candidates.size} free vertices, fewer"
            f" than count = {spec.count} probes; widen the region or use fewer probes"
        )
    return candidates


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
    chosen: list[int] = []
    for _ in range(spec.count):
        taken = np.isin(candidates, chosen)
        pool = candidates[~taken]
        if chosen:
            d = np.linalg.norm(rest[pool][:, None, :] - rest[chosen][None, :, :], axis=2).min(axis=1)
            apart = pool[d > spec.patch_radius_m]
            pool = apart if apart.size else pool
        chosen.append(int(pool[rng.integers(pool.size)]))
    return np.asarray(chosen, dtype=np.int64)


def contact_frames(normals: FloatArray, sites: IntArray) -> FloatArray:
    """Rows (n, t1, t2) of each site's right-handed contact frame, (..., K, 3, 3), float64.

    ``t1`` is the world axis least aligned with ``n``, made orthogonal to it: deterministic, and
    never degenerate.
    """
    n = normals[sites]  # (..., K, 3)
    axis = np.eye(3)[np.argmin(np.abs(n), axis=-1)]
    t1 = axis - np.sum(axis * n, axis=-1, keepdims=True) * n
    t1 = t1 / np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([n, t1, t2], axis=-2)


def wendland_c2(r: FloatArray) -> FloatArray:
    """Wendland's C2 kernel ``(1 - r)^4 (4 r + 1)`` on ``r = distance / radius``, zero for r >= 1."""
    s = np.clip(1.0 - r, 0.0, None)
    return s**4 * (4.0 * r + 1.0)


def patch_weights(model: Model, sites: IntArray, radius_m: float) -> FloatArray:
    """Per-vertex share of each probe's force, (..., K, N), float64; each row sums to 1.

    The kernel is taken over rest distances and multiplied by the lumped mass (proportional to the
    vertex's area), so a probe acts like a smooth pressure whatever the mesh density. Pinned
    vertices get no share: a force on the support would be lost, and the total would fall short.
    """
    rest = model.rest_positions.astype(np.float64)
    d = np.linalg.norm(rest[sites][..., None, :] - rest, axis=-1)  # (..., K, N)
    area = np.where(model.pinned, 0.0, model.mass.astype(np.float64))
    w = wendland_c2(d / radius_m) * area
    return w / np.sum(w, axis=-1, keepdims=True)


def action_to_forces(spec: ProbeSpec, frames: FloatArray, action: FloatArray) -> FloatArray:
    """Probe forces in the world frame, (B, K, 3), N, from clipped actions (B, K * P) in [-1, 1].

    See the module docstring for the push and grasp maps.
    """
    b, k = frames.shape[0], frames.shape[1]
    a = np.asarray(action, dtype=np.float64).reshape(b, k, components_per_probe(spec))
    f_max = spec.max_force_n
    if spec.mode == "push":
        f_n = f_max * np.clip(a[..., 0], 0.0, None)
        tangential_limit = spec.friction_coefficient * f_n
    else:
        f_n = f_max * a[..., 0]
        tangential_limit = np.full_like(f_n, spec.friction_coefficient * f_max)
    force = -f_n[..., None] * frames[:, :, 0, :]
    if a.shape[-1] == 3:
        t = a[..., 1:]
        norm = np.sqrt(t[..., 0] ** 2 + t[..., 1] ** 2)
        t = t / np.maximum(norm, 1.0)[..., None]  # into the unit disk: inside the friction cone
        ft = tangential_limit[..., None] * t
        force = force + ft[..., 0:1] * frames[:, :, 1, :] + ft[..., 1:2] * frames[:, :, 2, :]
    return force


def vertex_forces(weights: FloatArray, forces: FloatArray) -> FloatArray:
    """Per-vertex external forces ``sum_k w_kn F_k``, (B, N, 3), N, from weights (B, K, N).

    Summed probe by probe, k = 0, 1, ..., in one compiled loop (no temporaries); no BLAS or einsum,
    whose summation order can change with the batch size: an env's forces must not depend on how many
    envs share the batch.
    """
    w = np.ascontiguousarray(weights, dtype=np.float64)
    f = np.ascontiguousarray(forces, dtype=np.float64)
    if w.ndim != 3 or f.shape != (w.shape[0], w.shape[1], 3):
        raise ValueError(
            f"vertex_forces: weights {w.shape} and forces {f.shape} must be (B, K, N) and (B, K, 3)"
        )
    out = np.empty((w.shape[0], w.shape[2], 3))
    _vertex_forces(w, f, out)
    return out


@nb.njit(cache=True)  # type: ignore[misc]
def _vertex_forces(weights, forces, out):  # type: ignore[no-untyped-def]
    for b in range(weights.shape[0]):
        for i in range(weights.shape[2]):
            for c in range(3):
                total = weights[b, 0, i] * forces[b, 0, c]
                for k in range(1, weights.shape[1]):
                    total = total + weights[b, k, i] * forces[b, k, c]
                out[b, i, c] = total
