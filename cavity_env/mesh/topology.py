"""Topology arrays for the physics layer: edges, rest lengths, lumped masses and pinned nodes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .surface import FloatArray, IntArray, SurfaceMesh, face_areas


@dataclass(frozen=True, eq=False)
class Topology:
    """Rest-state arrays of a mass-spring surface, derived from a `SurfaceMesh`; all read-only."""

    vertices: FloatArray
    """Rest positions, (N, 3), float64, m."""
    faces: IntArray
    """Triangles, (F, 3), int64, outward counter-clockwise."""
    edges: IntArray
    """Surface springs, (E, 2), int64, i < j, rows sorted."""
    rest_length: FloatArray
    """Rest length of each spring, (E,), float64, m."""
    mass: FloatArray
    """Lumped node masses, (N,), float64, kg; sums to the requested total."""
    pinned: NDArray[np.bool_]
    """Nodes held fixed, (N,), bool."""

    def __post_init__(self) -> None:
        for field in ("vertices", "faces", "edges", "rest_length", "mass", "pinned"):
            getattr(self, field).setflags(write=False)

    @property
    def n_vertices(self) -> int:
        """Number of nodes N."""
        return int(self.vertices.shape[0])

    @property
    def n_edges(self) -> int:
        """Number of springs E."""
        return int(self.edges.shape[0])


def _pinned_mask(pinned: ArrayLike | None, n: int) -> NDArray[np.bool_]:
    if pinned is None:
        return np.zeros(n, dtype=bool)
    given = np.asarray(pinned)
    if given.dtype == np.bool_:
        if given.shape != (n,):
            raise ValueError(f"pinned mask must have shape ({n},), got {given.shape}")
        return given.copy()
    if given.size == 0:
        return np.zeros(n, dtype=bool)
    if given.dtype.kind not in "iu" or given.ndim != 1:
        raise ValueError(
            f"pinned must be None, a bool mask ({n},) or 1-D integer indices, got {given.dtype} {given.shape}"
        )
    bad = given[(given < 0) | (given >= n)]
    if bad.size:
        raise ValueError(f"pinned indices must be in 0..{n - 1}, got {bad[:5].tolist()}")
    mask = np.zeros(n, dtype=bool)
    mask[given] = True
    return mask


def build_topology(mesh: SurfaceMesh, total_mass_kg: float, pinned: ArrayLike | None = None) -> Topology:
    """Edges, rest lengths, barycentric-area lumped masses summing to `total_mass_kg`, and the pin mask.

    Mass lumping: each vertex receives one third of the area of every triangle it belongs to (barycentric
    area lumping); those areas are scaled so the masses sum to `total_mass_kg`. A uniform membrane thus
    gets mass proportional to the surface it represents. `pinned` is None (nothing pinned), a bool mask
    (N,) or an array of vertex indices; pinning every vertex is refused.
    """
    if isinstance(total_mass_kg, bool) or not isinstance(
        total_mass_kg, int | float | np.floating | np.integer
    ):
        raise ValueError(f"total_mass_kg must be a finite number > 0, got {total_mass_kg!r}")
    if not math.isfinite(float(total_mass_kg)) or total_mass_kg <= 0:
        raise ValueError(f"total_mass_kg must be a finite number > 0, got {total_mass_kg!r}")
    n = mesh.n_vertices
    mask = _pinned_mask(pinned, n)
    if mask.all():
        raise ValueError(f"all {n} vertices of mesh {mesh.name!r} are pinned; at least one must be free")

    edges = mesh.edges.copy()
    rest_length = np.linalg.norm(mesh.vertices[edges[:, 1]] - mesh.vertices[edges[:, 0]], axis=1)
    third = face_areas(mesh.vertices, mesh.faces) / 3.0
    lumped = np.bincount(mesh.faces.ravel(), weights=np.repeat(third, 3), minlength=n)
    mass = lumped * (float(total_mass_kg) / lumped.sum())
    return Topology(
        vertices=mesh.vertices.copy(),
        faces=mesh.faces.copy(),
        edges=edges,
        rest_length=rest_length,
        mass=mass,
        pinned=mask,
    )
