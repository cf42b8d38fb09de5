"""Vertex selection (balls, caps along a direction) and area-weighted vertex normals for any positions."""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
from numpy.typing import ArrayLike

from .surface import FloatArray, IntArray, SurfaceMesh
from .vectors import unit_vector


def _positions(mesh: SurfaceMesh | ArrayLike) -> FloatArray:
    points = mesh.vertices if isinstance(mesh, SurfaceMesh) else np.asarray(mesh, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"vertex positions must have shape (N, 3), got {points.shape}")
    return points


def vertices_within(mesh: SurfaceMesh | ArrayLike, center_m: ArrayLike, radius_m: float) -> IntArray:
    """Sorted int64 indices of vertices within Euclidean distance `radius_m` (m, inclusive) of `center_m`.

    `mesh` is a `SurfaceMesh` or positions (N, 3) in m, e.g. a deformed state.
    """
    points = _positions(mesh)
    centre = np.asarray(center_m, dtype=np.float64)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise ValueError(f"center_m must be 3 finite coordinates, got {center_m!r}")
    if not math.isfinite(radius_m) or radius_m < 0:
        raise ValueError(f"radius_m must be a finite number >= 0, got {radius_m!r}")
    offsets = points - centre
    inside = np.einsum("ij,ij->i", offsets, offsets) <= radius_m * radius_m
    return np.flatnonzero(inside).astype(np.int64)


def cap_vertices(mesh: SurfaceMesh | ArrayLike, direction: ArrayLike, fraction: float) -> IntArray:
    """Sorted int64 indices of vertices in the top `fraction` (0, 1] of the mesh's extent along `direction`.

    E.g. `cap_vertices(mesh, (0, 0, -1), 0.1)` is the bottom tenth, for pinning. Always holds the extreme
    vertex; vertices on the threshold plane (within round-off) are included.
    """
    points = _positions(mesh)
    try:
        axis = np.asarray(unit_vector(direction))  # overflow-safe: (0, 0, -1e200) is (0, 0, -1)
    except ValueError:
        raise ValueError(f"direction must be 3 finite coordinates, not all zero, got {direction!r}") from None
    if not math.isfinite(fraction) or not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    height = points @ axis
    top, bottom = float(height.max()), float(height.min())
    extent = top - bottom
    threshold = top - fraction * extent - 1e-9 * max(extent, abs(top))
    return np.flatnonzero(height >= threshold).astype(np.int64)


def vertex_normals(vertices: ArrayLike, faces: ArrayLike) -> FloatArray:
    """Area-weighted unit vertex normals, (..., N, 3), float64, for positions (..., N, 3) over `faces` (F, 3).

    A leading batch axis, e.g. (B, N, 3), is allowed. A vertex whose weighted normal vanishes gets (0, 0, 0).
    """
    x = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if x.ndim < 2 or x.shape[-1] != 3:
        raise ValueError(f"vertices must have shape (..., N, 3), got {x.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {f.shape}")
    n = x.shape[-2]
    v0, v1, v2 = x[..., f[:, 0], :], x[..., f[:, 1], :], x[..., f[:, 2], :]
    face_normals = np.cross(v1 - v0, v2 - v0)  # length is twice the area: the weight
    incidence = scipy.sparse.csr_matrix(
        (np.ones(f.size), (f.ravel(), np.repeat(np.arange(f.shape[0]), 3))), shape=(n, f.shape[0])
    )
    batch = x.shape[:-2]
    stacked = np.moveaxis(face_normals, -2, 0).reshape(f.shape[0], -1)  # (F, B * 3)
    summed = np.moveaxis((incidence @ stacked).reshape((n, *batch, 3)), 0, -2)
    norms = np.linalg.norm(summed, axis=-1, keepdims=True)
    return np.divide(summed, norms, out=np.zeros_like(summed), where=norms > 0)
