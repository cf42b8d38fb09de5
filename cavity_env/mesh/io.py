"""Loading closed surface meshes from OBJ, STL and PLY files (through trimesh), then validating them."""

from __future__ import annotations

import math
from os import PathLike
from pathlib import Path

import numpy as np
import trimesh

from .errors import MeshError
from .surface import SurfaceMesh
from .validate import validate_mesh

SUPPORTED_SUFFIXES = (".obj", ".ply", ".stl")
"""File name endings `load_mesh` reads (case-insensitive)."""


def load_mesh(
    path: str | PathLike[str],
    *,
    fix_orientation: bool = False,
    scale: float = 1.0,
    min_vertices: int = 4,
) -> SurfaceMesh:
    """Read one closed surface from `path`, multiply coordinates by `scale` (file units -> m), validate.

    trimesh welds coincident vertices (`process=True`), so STL triangle soup becomes a connected surface;
    vertices split only by texture coordinates or normals are welded too. A file holding several
    geometries is concatenated; if they do not form one closed surface, validation refuses it and the
    message says how many geometries the file held.
    """
    source = Path(path)
    if (
        isinstance(scale, bool)
        or not isinstance(scale, int | float)
        or not math.isfinite(scale)
        or scale <= 0
    ):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    if not source.is_file():
        raise FileNotFoundError(f"mesh file not found: {str(source)!r}")
    if source.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshError(
            f"mesh {str(source)!r}: unsupported file type {source.suffix or '(none)'!r}; "
            f"supported: {', '.join(SUPPORTED_SUFFIXES)}"
        )
    try:
        scene = trimesh.load_scene(str(source), process=True)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise MeshError(f"mesh {str(source)!r}: could not be read: {type(exc).__name__}: {exc}") from exc
    parts = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    if not parts:
        raise MeshError(f"mesh {str(source)!r}: holds no triangle faces")
    mesh = trimesh.util.concatenate(parts)  # a copy, even of a single part
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"mesh {str(source)!r}: its geometries could not be joined into one mesh")
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    try:
        return validate_mesh(
            np.asarray(mesh.vertices, dtype=np.float64) * scale,
            np.asarray(mesh.faces, dtype=np.int64),
            name=str(source),
            fix_orientation=fix_orientation,
            min_vertices=min_vertices,
        )
    except MeshError as exc:
        if len(parts) > 1:
            raise MeshError(f"{exc} (the file holds {len(parts)} geometries, concatenated)") from exc
        raise
