"""Probe forces: how a commanded contact force at a surface site becomes per-vertex external forces.

The one copy of the probe force model, used by the env, the benchmarks and the tests. A probe acts
at one surface vertex (its *site*) in a contact frame fixed at the rest surface (outward normal
``n`` and tangents ``t1``, ``t2``); its force is spread over a patch of free vertices with a smooth
compact kernel whose weights sum to 1, so the total is exactly the commanded force and no single
vertex takes a spike. Where sites come from (the task's sampling) lives in the env layer.

Action per probe, in [-1, 1]: ``(a_n[, a_t1, a_t2])``; see :func:`action_to_forces`.

* ``push``: normal force ``f_n = max_force * max(a_n, 0)`` pointing inwards (``-n``); contacts
  push, they do not pull, and ``a_n <= 0`` means "not touching". The tangential part is
  ``mu * f_n * (a_t1, a_t2)`` with ``(a_t1, a_t2)`` projected into the unit disk, so it always lies
  inside the friction cone ``|f_t| <= mu f_n``.
* ``grasp``: the tissue is held, so ``f_n = max_force * a_n`` may pull (``a_n < 0``) and the
  tangential part is ``mu * max_force * (a_t1, a_t2)`` (disk-projected), independent of ``f_n``.

With ``push`` and ``mu = 0`` the tangential inputs could do nothing, so each probe takes a single
action component (:func:`components_per_probe`).

Everything here is a pure function over batches: sites ``(B, K)``, frames ``(B, K, 3, 3)``,
weights ``(B, K, N)``, actions ``(B, K * P)``, forces ``(B, K, 3)``.
"""

from __future__ import annotations

from typing import Literal

import numba as nb
import numpy as np

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.mesh import vertex_normals
from cavity_env.physics.model import Model

ProbeMode = Literal["push", "grasp"]


def components_per_probe(mode: ProbeMode, friction_coefficient: float) -> int:
    """Action components per probe P: 1 for a frictionless push, else 3 (normal, t1, t2)."""
    return 1 if mode == "push" and friction_coefficient == 0.0 else 3


def rest_normals(model: Model) -> FloatArray:
    """Outward unit vertex normals of the rest shape, (N, 3), float64."""
    return vertex_normals(model.rest_positions.astype(np.float64), model.faces)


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


def action_to_forces(
    frames: FloatArray,
    action: FloatArray,
    *,
    mode: ProbeMode,
    max_force_n: float,
    friction_coefficient: float,
) -> FloatArray:
    """Probe forces in the world frame, (B, K, 3), N, from clipped actions (B, K * P) in [-1, 1].

    See the module docstring for the push and grasp maps.
    """
    b, k = frames.shape[0], frames.shape[1]
    a = np.asarray(action, dtype=np.float64).reshape(b, k, components_per_probe(mode, friction_coefficient))
    if mode == "push":
        f_n = max_force_n * np.clip(a[..., 0], 0.0, None)
        tangential_limit = friction_coefficient * f_n
    else:
        f_n = max_force_n * a[..., 0]
        tangential_limit = np.full_like(f_n, friction_coefficient * max_force_n)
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
