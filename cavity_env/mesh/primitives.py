"""Parametric closed surfaces (sphere, ellipsoid, capsule, tube, stomach) and dispatch by name.

Every primitive returns a validated `SurfaceMesh` in metres. Elongated primitives lie along +x; `stomach`
bends in the x-z plane. Bad parameters raise `ValueError` naming the parameter and its allowed range.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np
import trimesh

from .surface import SurfaceMesh
from .sweep import hemisphere_rings, sweep
from .validate import validate_mesh

_MAX_SUBDIVISIONS = 6
_X_FROM_Z = [2, 0, 1]  # (x, y, z) <- (z, x, y): a proper rotation taking trimesh's z axis to x


def _length(param: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value)):
        raise ValueError(f"{param} must be a finite number > 0 (metres), got {value!r}")
    if float(value) <= 0:
        raise ValueError(f"{param} must be > 0 (metres), got {value!r}")
    return float(value)


def _count(param: str, value: object, lo: int, hi: int | None = None) -> int:
    span = f"{lo}..{hi}" if hi is not None else f">= {lo}"
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{param} must be an integer in {span}, got {value!r}")
    count = int(value)
    if count < lo or (hi is not None and count > hi):
        raise ValueError(f"{param} must be in {span}, got {value!r}")
    return count


def _pair(param: str, value: object, n: int) -> Sequence[object]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != n:
        raise ValueError(f"{param} must be a sequence of {n} values, got {value!r}")
    return value


def icosphere(subdivisions: int = 2, radius_m: float = 0.05) -> SurfaceMesh:
    """Geodesic sphere; subdivisions 0..6 give 12, 42, 162, 642, 2562, 10242, 40962 vertices."""
    subdivisions = _count("subdivisions", subdivisions, 0, _MAX_SUBDIVISIONS)
    radius_m = _length("radius_m", radius_m)
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_m)
    return validate_mesh(sphere.vertices, sphere.faces, name="icosphere")


def ellipsoid(radii_m: Sequence[float] = (0.06, 0.04, 0.04), subdivisions: int = 2) -> SurfaceMesh:
    """Ellipsoid with semi-axes `radii_m` (x, y, z) in m: a unit icosphere scaled per axis."""
    radii = [_length(f"radii_m[{i}]", r) for i, r in enumerate(_pair("radii_m", radii_m, 3))]
    subdivisions = _count("subdivisions", subdivisions, 0, _MAX_SUBDIVISIONS)
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return validate_mesh(sphere.vertices * np.asarray(radii), sphere.faces, name="ellipsoid")


def capsule(radius_m: float = 0.02, length_m: float = 0.08, count: Sequence[int] = (16, 16)) -> SurfaceMesh:
    """Cylinder with hemispherical ends along x; `length_m` is tip to tip (> 2 * radius_m).

    `count` = (points on the profile from pole to pole, sections around the axis), each rounded up to
    even by trimesh; (16, 16) gives 258 vertices.
    """
    radius_m = _length("radius_m", radius_m)
    length_m = _length("length_m", length_m)
    if length_m <= 2 * radius_m:
        raise ValueError(f"length_m must be > 2 * radius_m = {2 * radius_m:g} m, got {length_m:g}")
    along, around = _pair("count", count, 2)
    counts = (_count("count[0]", along, 2), _count("count[1]", around, 3))
    made = trimesh.creation.capsule(height=length_m - 2 * radius_m, radius=radius_m, count=counts)
    made.merge_vertices()  # the revolved profile repeats its seam and pole vertices
    return validate_mesh(made.vertices[:, _X_FROM_Z], made.faces, name="capsule")


def _cap_rings(segments: int) -> int:
    return max(1, segments // 4)


def tube(
    radius_m: float = 0.015,
    length_m: float = 0.12,
    segments: int = 24,
    rings: int = 24,
    cap: bool = True,
) -> SurfaceMesh:
    """Closed straight tube (colon segment) along x, centred at the origin, `length_m` tip to tip.

    `rings` rings of `segments` vertices span the cylindrical part: ring k is vertices
    k * segments ... (k + 1) * segments - 1, so the end rings are easy to pin. `cap=True` closes the ends
    with hemispheres (cylinder length `length_m - 2 * radius_m`), `cap=False` with flat fans around a centre
    vertex. The poles are the last two vertices (-x end first).
    """
    radius_m = _length("radius_m", radius_m)
    length_m = _length("length_m", length_m)
    segments = _count("segments", segments, 3)
    rings = _count("rings", rings, 2)
    if not isinstance(cap, bool):
        raise ValueError(f"cap must be true or false, got {cap!r}")
    if cap and length_m <= 2 * radius_m:
        raise ValueError(f"length_m must be > 2 * radius_m = {2 * radius_m:g} m with cap, got {length_m:g}")
    half = 0.5 * length_m - (radius_m if cap else 0.0)
    x_axis = np.array([1.0, 0.0, 0.0])
    centres = np.outer(np.linspace(-half, half, rings), x_axis)
    radii = np.full(rings, radius_m)
    if cap:
        n_cap = _cap_rings(segments)
        c0, r0, pole0 = hemisphere_rings(centres[0], -x_axis, radius_m, n_cap)
        c1, r1, pole1 = hemisphere_rings(centres[-1], x_axis, radius_m, n_cap)
        centres = np.vstack([c0[::-1], centres, c1])
        radii = np.concatenate([r0[::-1], radii, r1])
        # the body rings come after the -x cap rings; keep them first so ring k is body ring k
        order = np.concatenate(
            [np.arange(n_cap, n_cap + rings), np.arange(n_cap), np.arange(n_cap + rings, 2 * n_cap + rings)]
        )
    else:
        pole0, pole1 = centres[0].copy(), centres[-1].copy()
        order = np.arange(rings)
    tangents = np.broadcast_to(x_axis, centres.shape).copy()
    vertices, faces = sweep(centres, tangents, radii, (pole0, pole1), segments, np.array([0.0, 0.0, 1.0]))
    vertices, faces = _reorder_rings(vertices, faces, order, segments)
    return validate_mesh(vertices, faces, name="tube")


def _reorder_rings(
    vertices: np.ndarray, faces: np.ndarray, ring_order: np.ndarray, segments: int
) -> tuple[np.ndarray, np.ndarray]:
    """Renumber vertices so that new ring i is old ring `ring_order[i]`; poles stay last."""
    n_ring_vertices = ring_order.size * segments
    old_of_new = np.concatenate(
        [
            (ring_order[:, None] * segments + np.arange(segments)).ravel(),
            np.arange(n_ring_vertices, len(vertices)),
        ]
    )
    new_of_old = np.empty_like(old_of_new)
    new_of_old[old_of_new] = np.arange(old_of_new.size)
    return vertices[old_of_new], new_of_old[faces]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def stomach(
    length_m: float = 0.15,
    fundus_radius_m: float = 0.03,
    antrum_radius_m: float = 0.012,
    bend_deg: float = 120.0,
    segments: int = 16,
    rings: int = 28,
) -> SurfaceMesh:
    """J-shaped closed organ: a tube of varying radius swept along a bent centreline in the x-z plane.

    The centreline runs `length_m` from the fundus tip (top, +z) down through the body (its first 35 %
    straight, along -z), then bends by `bend_deg` towards +x into the antrum; the radius narrows smoothly
    from `fundus_radius_m` to `antrum_radius_m`. Both ends are hemispherical caps closed by a pole vertex.
    Defaults give 578 vertices.
    """
    length_m = _length("length_m", length_m)
    r_fundus = _length("fundus_radius_m", fundus_radius_m)
    r_antrum = _length("antrum_radius_m", antrum_radius_m)
    if isinstance(bend_deg, bool) or not isinstance(bend_deg, Real) or not 0 < float(bend_deg) <= 180:
        raise ValueError(f"bend_deg must be in (0, 180] degrees, got {bend_deg!r}")
    segments = _count("segments", segments, 3)
    rings = _count("rings", rings, 3)
    body = length_m - r_fundus - r_antrum
    if body <= 0:
        raise ValueError(
            "length_m must be > fundus_radius_m + antrum_radius_m = "
            f"{r_fundus + r_antrum:g} m, got {length_m:g}"
        )
    bend = math.radians(float(bend_deg))
    straight = 0.35 * body
    bend_radius = (body - straight) / bend

    s = np.linspace(0.0, body, rings)
    u = s / body
    radii = r_antrum + (r_fundus - r_antrum) * (1.0 - _smoothstep((u - 0.1) / 0.5))
    phi = np.clip((s - straight) / bend_radius, 0.0, None)
    on_bend = s > straight
    # straight part: from (0, 0, straight) down to the origin; bend: arc about (bend_radius, 0, 0)
    x = np.where(on_bend, bend_radius * (1.0 - np.cos(phi)), 0.0)
    z = np.where(on_bend, -bend_radius * np.sin(phi), straight - s)
    centres = np.stack([x, np.zeros_like(x), z], axis=1)
    tangents = np.stack([np.sin(phi), np.zeros_like(phi), -np.cos(phi)], axis=1)
    widest_on_bend = float(radii[on_bend].max()) if on_bend.any() else 0.0
    if widest_on_bend >= 0.9 * bend_radius:
        raise ValueError(
            f"stomach too wide for its bend: ring radius {widest_on_bend:.4g} m on the bend must be < 0.9 * "
            f"bend radius {bend_radius:.4g} m; lower fundus_radius_m or bend_deg, or raise length_m"
        )
    n_cap = _cap_rings(segments)
    c0, r0, pole0 = hemisphere_rings(centres[0], -tangents[0], float(radii[0]), n_cap)
    c1, r1, pole1 = hemisphere_rings(centres[-1], tangents[-1], float(radii[-1]), n_cap)
    all_centres = np.vstack([c0[::-1], centres, c1])
    all_radii = np.concatenate([r0[::-1], radii, r1])
    all_tangents = np.vstack(
        [np.repeat(tangents[:1], n_cap, 0), tangents, np.repeat(tangents[-1:], n_cap, 0)]
    )
    vertices, faces = sweep(
        all_centres, all_tangents, all_radii, (pole0, pole1), segments, np.array([0.0, 1.0, 0.0])
    )
    return validate_mesh(vertices, faces, name="stomach")


PRIMITIVES: dict[str, Callable[..., SurfaceMesh]] = {
    "icosphere": icosphere,
    "ellipsoid": ellipsoid,
    "capsule": capsule,
    "tube": tube,
    "stomach": stomach,
}
"""Primitive constructors by name, as a scene file spells them."""


def primitive(name: str, **params: Any) -> SurfaceMesh:
    """Build primitive `name` from keyword `params`; an unknown name or parameter raises ValueError."""
    if name not in PRIMITIVES:
        raise ValueError(f"unknown primitive {name!r}; allowed: {', '.join(sorted(PRIMITIVES))}")
    build = PRIMITIVES[name]
    allowed = list(inspect.signature(build).parameters)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(
            f"primitive {name!r} has no parameter {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(allowed)}"
        )
    return build(**params)
