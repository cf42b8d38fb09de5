"""Validation of raw (vertices, faces) arrays into a `SurfaceMesh`, with precise error messages.

Every check is written in NumPy/SciPy so that the message can name the offending faces, edges and
vertices. Checks run from the cheapest and most basic (array shapes) to the most global (orientation), so
each later check may assume the earlier ones passed. Self-intersection is not checked.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.sparse
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import connected_components

from .errors import MeshError
from .surface import FloatArray, IntArray, SurfaceMesh, face_areas, signed_volume

_SHOW = 5  # offending items listed in a message
_AREA_RTOL = 1e-12  # a face is degenerate when area < _AREA_RTOL * mean_edge_length**2
_VOLUME_RTOL = 1e-12  # enclosed volume counts as zero when |V| < _VOLUME_RTOL * bounding_radius**3


def _listing(items: Iterable[object], total: int) -> str:
    """'first: a, b, c, ...' for an error message."""
    shown = ", ".join(str(item) for item in items)
    return f"first: {shown}{', ...' if total > _SHOW else ''}"


def _as_vertices(vertices: ArrayLike, where: str) -> FloatArray:
    v = np.asarray(vertices)
    if v.dtype.kind not in "fiu":
        raise MeshError(f"{where}: vertices must be a real numeric array, got dtype {v.dtype}")
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{where}: vertices must have shape (N, 3), got {v.shape}")
    return v.astype(np.float64)


def check_finite(vertices: FloatArray, where: str) -> None:
    """Refuse vertices with a NaN or infinite coordinate, naming them (``where`` starts the message)."""
    nonfinite = np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))
    if nonfinite.size:
        raise MeshError(
            f"{where}: {nonfinite.size} vertices have non-finite coordinates "
            f"({_listing((f'vertex {i}' for i in nonfinite[:_SHOW]), nonfinite.size)})"
        )


def _as_faces(faces: ArrayLike, where: str, n_vertices: int) -> IntArray:
    f = np.asarray(faces)
    if f.size == 0:
        raise MeshError(f"{where}: has no faces")
    if f.dtype.kind not in "iu":
        raise MeshError(f"{where}: faces must be an integer array, got dtype {f.dtype}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"{where}: faces must have shape (F, 3) (triangles), got {f.shape}")
    bad = np.flatnonzero(np.any((f < 0) | (f >= n_vertices), axis=1))
    if bad.size:
        shown = (f"face {i} = {tuple(int(x) for x in f[i])}" for i in bad[:_SHOW])
        raise MeshError(
            f"{where}: {bad.size} faces index outside 0..{n_vertices - 1} ({_listing(shown, bad.size)})"
        )
    return f.astype(np.int64)


@dataclass(frozen=True)
class _Edges:
    """Half-edge bookkeeping shared by the edge checks."""

    half: IntArray  # (3F, 2) directed half-edges; half-edge h belongs to face h // 3
    unique: IntArray  # (E, 2) undirected edges, i < j
    inverse: IntArray  # (3F,) undirected edge of each half-edge
    counts: IntArray  # (E,) faces using each undirected edge


def _edges(faces: IntArray) -> _Edges:
    half = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    unique, inverse, counts = np.unique(
        np.sort(half, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    return _Edges(half, unique, inverse.reshape(-1), counts)


def _edge_faces(edges: _Edges, e: int) -> tuple[int, ...]:
    return tuple(int(h) // 3 for h in np.flatnonzero(edges.inverse == e))


def _check_faces(v: FloatArray, f: IntArray, where: str) -> None:
    """Repeated indices, unreferenced vertices, zero-area and duplicate faces."""
    repeated = np.flatnonzero((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0]))
    if repeated.size:
        shown = (f"face {i} = {tuple(int(x) for x in f[i])}" for i in repeated[:_SHOW])
        raise MeshError(
            f"{where}: {repeated.size} degenerate faces repeat a vertex index "
            f"({_listing(shown, repeated.size)})"
        )
    unused = np.flatnonzero(np.bincount(f.ravel(), minlength=v.shape[0]) == 0)
    if unused.size:
        raise MeshError(
            f"{where}: {unused.size} unreferenced vertices belong to no face "
            f"({_listing((int(i) for i in unused[:_SHOW]), unused.size)})"
        )
    edge_vectors = v[f[:, [1, 2, 0]]] - v[f]
    mean_edge = float(np.linalg.norm(edge_vectors, axis=2).mean())
    areas = face_areas(v, f)
    threshold = _AREA_RTOL * mean_edge**2
    slivers = np.flatnonzero(areas < threshold)
    if slivers.size:
        shown = (f"face {i} (area {areas[i]:.3g} m^2)" for i in slivers[:_SHOW])
        raise MeshError(
            f"{where}: {slivers.size} degenerate faces have near-zero area < {threshold:.3g} m^2 "
            f"({_listing(shown, slivers.size)})"
        )
    _, inverse, counts = np.unique(np.sort(f, axis=1), axis=0, return_inverse=True, return_counts=True)
    dup_groups = np.flatnonzero(counts > 1)
    if dup_groups.size:
        inverse = inverse.reshape(-1)
        shown = (
            "faces " + " = ".join(str(int(i)) for i in np.flatnonzero(inverse == g))
            for g in dup_groups[:_SHOW]
        )
        raise MeshError(
            f"{where}: {int((counts[dup_groups] - 1).sum())} duplicate faces use the same vertices as "
            f"another face ({_listing(shown, dup_groups.size)})"
        )


def _check_edges(edges: _Edges, where: str) -> None:
    """Non-manifold edges (> 2 faces) and boundary edges (1 face)."""
    over = np.flatnonzero(edges.counts > 2)
    if over.size:
        shown = (
            f"{tuple(int(x) for x in edges.unique[e])} in faces {_edge_faces(edges, int(e))}"
            for e in over[:_SHOW]
        )
        raise MeshError(
            f"{where}: {over.size} non-manifold edges are shared by more than 2 faces "
            f"({_listing(shown, over.size)})"
        )
    boundary = np.flatnonzero(edges.counts == 1)
    if boundary.size:
        edge_list = (str(tuple(int(x) for x in edges.unique[e])) for e in boundary[:_SHOW])
        raise MeshError(
            f"{where}: not watertight: {boundary.size} boundary edges are used by only one face "
            f"({_listing(edge_list, boundary.size)})"
        )


def _check_connected(v: FloatArray, edges: _Edges, where: str) -> None:
    n = v.shape[0]
    graph = scipy.sparse.coo_matrix(
        (np.ones(len(edges.unique)), (edges.unique[:, 0], edges.unique[:, 1])), shape=(n, n)
    )
    n_components, labels = connected_components(graph, directed=False)
    if n_components > 1:
        sizes = np.sort(np.bincount(labels))[::-1]
        raise MeshError(
            f"{where}: {n_components} connected components, expected one closed surface "
            f"(vertex counts, largest first: {', '.join(str(int(s)) for s in sizes[:_SHOW])}"
            f"{', ...' if n_components > _SHOW else ''})"
        )


def _pairs(edges: _Edges) -> NDArray[np.int64]:
    """(E, 2) the two half-edges of each undirected edge; valid once every edge has exactly 2 faces."""
    return np.argsort(edges.inverse, kind="stable").reshape(-1, 2).astype(np.int64)


def _end_corner(half_edge: IntArray) -> IntArray:
    """Corner (3 * face + k) at which half-edge `half_edge` ends; it starts at corner `half_edge`."""
    return np.asarray(3 * (half_edge // 3) + (half_edge % 3 + 1) % 3, dtype=np.int64)


def _check_vertex_manifold(f: IntArray, n_vertices: int, pairs: IntArray, where: str) -> None:
    """Refuse vertices where two or more separate fans of faces touch (e.g. two cones tip to tip)."""
    h1, h2 = pairs[:, 0], pairs[:, 1]
    same_start = f.ravel()[h1] == f.ravel()[h2]
    # Corner c = 3 * face + k sits at vertex f.flat[c]; join the corners of each shared vertex across
    # each interior edge. A manifold vertex then has all its corners in one component (its fan).
    a1, b1 = h1, _end_corner(h1)
    a2 = np.where(same_start, h2, _end_corner(h2))
    b2 = np.where(same_start, _end_corner(h2), h2)
    rows = np.concatenate([a1, b1])
    cols = np.concatenate([a2, b2])
    n_corners = 3 * f.shape[0]
    graph = scipy.sparse.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n_corners, n_corners))
    n_fans, labels = connected_components(graph, directed=False)
    if n_fans > n_vertices:
        fans = np.unique(np.stack([f.ravel(), labels]), axis=1)[0]
        bad = np.flatnonzero(np.bincount(fans, minlength=n_vertices) > 1)
        raise MeshError(
            f"{where}: {bad.size} non-manifold vertices join separate fans of faces "
            f"({_listing((int(i) for i in bad[:_SHOW]), bad.size)})"
        )


def _reorient(f: IntArray, pairs: IntArray, flipped: NDArray[np.bool_], where: str) -> IntArray:
    """Flip faces so every edge is traversed in opposite directions by its two faces (BFS over faces)."""
    n_faces = f.shape[0]
    fa, fb = pairs[:, 0] // 3, pairs[:, 1] // 3
    src = np.concatenate([fa, fb])
    dst = np.concatenate([fb, fa])
    rel = np.concatenate([flipped, flipped])
    order = np.argsort(src, kind="stable")
    dst, rel = dst[order], rel[order]
    start = np.searchsorted(src[order], np.arange(n_faces + 1))
    parity = np.full(n_faces, -1, dtype=np.int64)
    parity[0] = 0
    queue = deque([0])
    while queue:
        face = queue.popleft()
        for k in range(start[face], start[face + 1]):
            other = int(dst[k])
            if parity[other] < 0:
                parity[other] = parity[face] ^ int(rel[k])
                queue.append(other)
    if np.any((parity[fa] ^ parity[fb]) != flipped):
        raise MeshError(f"{where}: surface is not orientable; no face winding is consistent")
    out = f.copy()
    out[parity == 1] = out[parity == 1][:, ::-1]
    return out


def validate_mesh(
    vertices: ArrayLike,
    faces: ArrayLike,
    *,
    name: str = "mesh",
    fix_orientation: bool = False,
    min_vertices: int = 4,
) -> SurfaceMesh:
    """Check raw arrays describe one closed, manifold, outward-wound surface; raise `MeshError` if not.

    `vertices` (N, 3) real, m; `faces` (F, 3) integer indices into `vertices`. With `fix_orientation`,
    inconsistently wound faces are flipped to agree with face 0 and an inward surface is turned outward;
    nothing else is ever repaired.
    """
    if isinstance(min_vertices, bool) or not isinstance(min_vertices, int | np.integer) or min_vertices < 1:
        raise ValueError(f"min_vertices must be an integer >= 1, got {min_vertices!r}")
    where = f"mesh {name!r}"
    v = _as_vertices(vertices, where)
    if v.shape[0] < min_vertices:
        raise MeshError(f"{where}: too few vertices: {v.shape[0]} < min_vertices = {min_vertices}")
    check_finite(v, where)
    f = _as_faces(faces, where, v.shape[0])
    _check_faces(v, f, where)
    edges = _edges(f)
    _check_edges(edges, where)
    _check_connected(v, edges, where)
    pairs = _pairs(edges)
    _check_vertex_manifold(f, v.shape[0], pairs, where)

    flipped = f.ravel()[pairs[:, 0]] == f.ravel()[pairs[:, 1]]  # both faces walk the edge a -> b
    if np.any(flipped):
        if not fix_orientation:
            bad = np.flatnonzero(flipped)
            shown = (
                f"{tuple(int(x) for x in edges.unique[e])} in faces "
                f"({int(pairs[e, 0]) // 3}, {int(pairs[e, 1]) // 3})"
                for e in bad[:_SHOW]
            )
            raise MeshError(
                f"{where}: inconsistent winding: {bad.size} edges are traversed in the same direction by "
                f"both their faces ({_listing(shown, bad.size)}); pass fix_orientation=True to repair"
            )
        f = _reorient(f, pairs, flipped, where)

    volume = signed_volume(v, f)
    radius = float(np.linalg.norm(v - v.mean(axis=0), axis=1).max())
    if abs(volume) < _VOLUME_RTOL * radius**3:
        raise MeshError(f"{where}: encloses zero volume ({volume:.3g} m^3); is it flat or self-intersecting?")
    if volume < 0:
        if not fix_orientation:
            raise MeshError(
                f"{where}: inward normals: signed volume {volume:.6g} m^3 < 0; "
                "pass fix_orientation=True to flip every face"
            )
        f = f[:, ::-1].copy()
    return SurfaceMesh(vertices=v, faces=f, name=name)
