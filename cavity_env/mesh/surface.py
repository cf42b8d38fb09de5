"""The validated closed surface mesh type and the pure geometry helpers it is built on.

A `SurfaceMesh` is only ever produced by `validate_mesh` (or code that calls it), so holders of one may rely
on: a single closed, edge- and vertex-manifold, consistently outward-oriented triangle surface.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def face_areas(vertices: FloatArray, faces: IntArray) -> FloatArray:
    """Triangle areas, (F,), float64, m^2, of `faces` (F, 3) over `vertices` (N, 3) in m."""
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    return np.asarray(0.5 * np.linalg.norm(np.cross(v1 - v0, v2 - v0), axis=1), dtype=np.float64)


def signed_volume(vertices: FloatArray, faces: IntArray) -> float:
    """Enclosed volume, m^3, by the divergence theorem; positive when the faces are wound outward.

    Tetrahedra are taken against the vertex centroid, not the origin, to keep round-off small for meshes
    placed far from the origin.
    """
    origin = vertices.mean(axis=0)
    v0, v1, v2 = (vertices[faces[:, k]] - origin for k in range(3))
    return float(np.einsum("ij,ij->", v0, np.cross(v1, v2)) / 6.0)


def unique_edges(faces: IntArray) -> IntArray:
    """Unique undirected edges of `faces` (F, 3): (E, 2), int64, each row i < j, rows sorted."""
    half = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    return np.unique(np.sort(half, axis=1), axis=0).astype(np.int64, copy=False)


def _frozen(array: NDArray[np.generic]) -> NDArray[np.generic]:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class SurfaceMesh:
    """A closed, manifold, outward-wound triangle surface; build it with `validate_mesh`.

    Equality is identity (`eq=False`): element-wise array comparison has no single truth value.
    """

    vertices: FloatArray
    """Vertex positions, (N, 3), float64, m; read-only."""
    faces: IntArray
    """Vertex indices of each triangle, (F, 3), int64, counter-clockwise seen from outside; read-only."""
    name: str
    """Where the mesh came from: a file path or a primitive name; used in error messages."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _frozen(np.array(self.vertices, dtype=np.float64)))
        object.__setattr__(self, "faces", _frozen(np.array(self.faces, dtype=np.int64)))

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        """Number of triangles F."""
        return int(self.faces.shape[0])

    @cached_property
    def edges(self) -> IntArray:
        """Unique undirected edges, (E, 2), int64, i < j in each row, rows lexicographically sorted."""
        return _frozen(unique_edges(self.faces))  # type: ignore[return-value]

    @property
    def n_edges(self) -> int:
        """Number of unique undirected edges E."""
        return int(self.edges.shape[0])

    @property
    def euler_characteristic(self) -> int:
        """V - E + F; 2 for a sphere-like closed surface."""
        return self.n_vertices - self.n_edges + self.n_faces

    @property
    def bounding_radius(self) -> float:
        """Largest distance, m, of a vertex from the centroid of the vertices."""
        centred = self.vertices - self.vertices.mean(axis=0)
        return float(np.sqrt(np.max(np.einsum("ij,ij->i", centred, centred))))

    @property
    def volume(self) -> float:
        """Signed enclosed volume, m^3 (divergence theorem); positive for outward orientation."""
        return signed_volume(self.vertices, self.faces)

    @property
    def area(self) -> float:
        """Total surface area, m^2."""
        return float(face_areas(self.vertices, self.faces).sum())
