"""Loading closed surface meshes from OBJ, STL and PLY files (through trimesh), then validating them.

A file that is not what its name says (random bytes named ``.stl``) is refused before trimesh reads it,
with ``cannot read mesh file ...`` and the reason, rather than with whatever trimesh trips over first.
Text meshes that are not UTF-8 (a Latin-1 comment) are decoded by trimesh with charset-normalizer, a
declared dependency for that reason.
"""

from __future__ import annotations

import math
import struct
from os import PathLike
from pathlib import Path

import numpy as np
import trimesh

from .errors import MeshError
from .surface import SurfaceMesh
from .validate import check_finite, validate_mesh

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
    _sniff(source)
    try:
        # process=False: trimesh's processing drops non-finite vertices (and the faces using them),
        # which would turn a NaN coordinate into a misleading "not watertight"; we weld below instead.
        scene = trimesh.load_scene(str(source), process=False)
    except ImportError as exc:
        raise MeshError(
            f"cannot read mesh file {str(source)!r}: reading it needs the Python package"
            f" {exc.name or exc}, which is not installed"
        ) from exc
    except Exception as exc:  # trimesh raises many types for malformed files
        raise MeshError(f"cannot read mesh file {str(source)!r}: {type(exc).__name__}: {exc}") from exc
    parts = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    if not parts:
        raise MeshError(f"mesh {str(source)!r}: holds no triangle faces")
    for part in parts:
        check_finite(np.asarray(part.vertices), f"mesh {str(source)!r}")
    mesh = trimesh.util.concatenate(parts)  # a copy, even of a single part
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"mesh {str(source)!r}: its geometries could not be joined into one mesh")
    mesh.merge_vertices(merge_tex=True, merge_norm=True)  # welds STL soup and split seams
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


_SNIFF_BYTES = 1 << 16
"""Bytes read from the start of a file to tell text from binary."""
_TEXT_CONTROLS = frozenset(b"\t\n\r\f\v")


def _binary_byte(data: bytes) -> int | None:
    """Offset of the first byte no text file holds (a control character other than white space)."""
    return next((i for i, b in enumerate(data) if (b < 32 and b not in _TEXT_CONTROLS) or b == 127), None)


def _sniff(source: Path) -> None:
    """Refuse a file whose bytes cannot be a mesh of its suffix's format, saying why."""
    suffix = source.suffix.lower()
    size = source.stat().st_size
    with source.open("rb") as fh:
        head = fh.read(_SNIFF_BYTES)

    def refuse(reason: str) -> MeshError:
        return MeshError(f"cannot read mesh file {str(source)!r}: {reason}")

    if size == 0:
        raise refuse("the file is empty")
    if suffix == ".ply":
        if not head.lstrip().startswith(b"ply"):
            raise refuse("not a PLY file (a PLY file starts with the line 'ply')")
        return
    if suffix == ".stl" and size >= 84:
        (triangles,) = struct.unpack("<I", head[80:84])
        if size == 84 + 50 * triangles:
            return  # a binary STL: header, count, 50 bytes per triangle
    at = _binary_byte(head)
    if at is None:
        return
    if suffix == ".stl":
        raise refuse(
            f"neither a binary STL (its {size} bytes do not match the 84 + 50 x triangles its header"
            f" declares) nor an ASCII STL (binary byte 0x{head[at]:02x} at offset {at})"
        )
    raise refuse(f"not a text {suffix[1:].upper()} file (binary byte 0x{head[at]:02x} at offset {at})")
