"""Primitives: vertex counts, closed sphere topology, volumes against analytic values, parameter errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cavity_env.mesh import (
    PRIMITIVES,
    SurfaceMesh,
    cap_vertices,
    capsule,
    ellipsoid,
    icosphere,
    primitive,
    stomach,
    tube,
    validate_mesh,
    vertex_normals,
)


def _assert_closed_sphere_like(mesh: SurfaceMesh) -> None:
    revalidated = validate_mesh(mesh.vertices, mesh.faces, name=mesh.name)
    np.testing.assert_array_equal(revalidated.faces, mesh.faces)
    assert mesh.euler_characteristic == 2
    assert mesh.volume > 0


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_every_primitive_with_defaults_is_a_closed_outward_sphere(name: str) -> None:
    mesh = primitive(name)
    _assert_closed_sphere_like(mesh)
    assert mesh.name == name


@pytest.mark.parametrize(("subdivisions", "count"), [(0, 12), (1, 42), (2, 162), (3, 642), (4, 2562)])
def test_icosphere_vertex_counts(subdivisions: int, count: int) -> None:
    mesh = icosphere(subdivisions)
    assert mesh.n_vertices == count
    assert mesh.euler_characteristic == 2


def test_icosphere_radius_and_volume() -> None:
    mesh = icosphere(3, radius_m=0.07)
    np.testing.assert_allclose(np.linalg.norm(mesh.vertices, axis=1), 0.07, rtol=1e-12)
    assert mesh.bounding_radius == pytest.approx(0.07)
    assert mesh.volume == pytest.approx(4 / 3 * math.pi * 0.07**3, rel=0.02)


def test_ellipsoid_volume_and_extent() -> None:
    radii = (0.06, 0.04, 0.03)
    mesh = ellipsoid(radii, subdivisions=3)
    assert mesh.volume == pytest.approx(4 / 3 * math.pi * np.prod(radii), rel=0.02)
    np.testing.assert_allclose(mesh.vertices.max(axis=0), radii, rtol=1e-12)


def test_capsule_along_x_with_tip_to_tip_length() -> None:
    mesh = capsule(radius_m=0.02, length_m=0.1, count=(32, 32))
    np.testing.assert_allclose(mesh.vertices.max(axis=0), [0.05, 0.02, 0.02], atol=1e-12)
    analytic = math.pi * 0.02**2 * 0.06 + 4 / 3 * math.pi * 0.02**3
    assert mesh.volume == pytest.approx(analytic, rel=0.02)
    _assert_closed_sphere_like(mesh)


@pytest.mark.parametrize("cap", [True, False])
def test_tube_volume_and_ring_layout(cap: bool) -> None:
    r, length, segments, rings = 0.015, 0.12, 48, 10
    mesh = tube(radius_m=r, length_m=length, segments=segments, rings=rings, cap=cap)
    cylinder = length - 2 * r if cap else length
    analytic = math.pi * r**2 * cylinder + (4 / 3 * math.pi * r**3 if cap else 0.0)
    assert mesh.volume == pytest.approx(analytic, rel=0.01)
    assert mesh.vertices[:, 0].min() == pytest.approx(-length / 2)
    # body ring k is vertices k * segments ... (k + 1) * segments - 1, all in one x plane
    body = mesh.vertices[: rings * segments].reshape(rings, segments, 3)
    expected_x = np.broadcast_to(np.linspace(-cylinder / 2, cylinder / 2, rings)[:, None], (rings, segments))
    np.testing.assert_allclose(body[:, :, 0], expected_x, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(body[:, :, 1:], axis=2), r)


def test_flat_tube_end_selects_first_ring_and_pole() -> None:
    mesh = tube(segments=24, rings=24, cap=False)
    end = cap_vertices(mesh, (-1.0, 0.0, 0.0), 1e-6)
    np.testing.assert_array_equal(end, np.r_[np.arange(24), mesh.n_vertices - 2])


def test_stomach_is_an_organ_sized_j() -> None:
    mesh = stomach()
    assert 162 <= mesh.n_vertices <= 700
    _assert_closed_sphere_like(mesh)
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    assert 0.08 < float(np.max(high - low)) < 0.2
    # J: the fundus is the top; the antrum bends back up towards +x
    top = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    pylorus = mesh.vertices[-1]  # the antrum pole
    assert pylorus[0] > top[0] + 0.03
    assert pylorus[2] > low[2] + 0.01
    # wide fundus, narrow antrum: fundus volume dominates
    assert mesh.volume > 1e-4


def test_stomach_volume_matches_swept_discs() -> None:
    segments = 64
    mesh = stomach(segments=segments, rings=80)
    # swept-disc volume of the centreline profile (exact while rings do not overlap) plus two hemispheres
    body = 0.15 - 0.03 - 0.012
    s = np.linspace(0.0, 1.0, 20001)
    t = np.clip((s - 0.1) / 0.5, 0.0, 1.0)
    radius = 0.012 + 0.018 * (1 - t * t * (3 - 2 * t))
    analytic = np.trapezoid(math.pi * radius**2, s * body) + 2 / 3 * math.pi * (0.03**3 + 0.012**3)
    polygon_factor = segments / (2 * math.pi) * math.sin(2 * math.pi / segments)
    assert mesh.volume == pytest.approx(analytic * polygon_factor, rel=0.01)


@pytest.mark.parametrize("name", ["ellipsoid", "capsule", "tube", "stomach"])
def test_normals_point_away_from_the_centreline_side(name: str) -> None:
    mesh = primitive(name)
    normals = vertex_normals(mesh.vertices, mesh.faces)
    face_normals = np.cross(
        mesh.vertices[mesh.faces[:, 1]] - mesh.vertices[mesh.faces[:, 0]],
        mesh.vertices[mesh.faces[:, 2]] - mesh.vertices[mesh.faces[:, 0]],
    )
    assert np.all(np.linalg.norm(face_normals, axis=1) > 0)
    if name != "stomach":  # convex: every normal points away from the centroid
        assert np.all(np.einsum("ij,ij->i", normals, mesh.vertices - mesh.vertices.mean(axis=0)) > 0)


@settings(max_examples=25, deadline=None)
@given(
    radius=st.floats(0.005, 0.05),
    extra=st.floats(0.001, 0.2),
    segments=st.integers(3, 40),
    rings=st.integers(2, 30),
    cap=st.booleans(),
)
def test_tube_any_valid_parameters_validate(
    radius: float, extra: float, segments: int, rings: int, cap: bool
) -> None:
    _assert_closed_sphere_like(tube(radius, 2 * radius + extra, segments, rings, cap))


@settings(max_examples=25, deadline=None)
@given(
    length=st.floats(0.1, 0.3),
    fundus=st.floats(0.015, 0.03),
    antrum=st.floats(0.005, 0.015),
    bend=st.floats(30.0, 180.0),
    segments=st.integers(3, 24),
    rings=st.integers(3, 40),
)
def test_stomach_any_accepted_parameters_validate(
    length: float, fundus: float, antrum: float, bend: float, segments: int, rings: int
) -> None:
    try:
        mesh = stomach(length, fundus, antrum, bend, segments, rings)
    except ValueError as error:  # only the documented refusal: too wide for the bend
        assert "too wide for its bend" in str(error)
        return
    _assert_closed_sphere_like(mesh)


def test_unknown_primitive_lists_allowed_names() -> None:
    with pytest.raises(
        ValueError, match="unknown primitive 'sphere'; allowed: capsule, ellipsoid, icosphere"
    ):
        primitive("sphere")


def test_unknown_parameter_lists_allowed_ones() -> None:
    with pytest.raises(ValueError, match=r"primitive 'tube' has no parameter 'radius'; allowed: radius_m"):
        primitive("tube", radius=0.01)


def test_primitive_passes_parameters() -> None:
    assert primitive("icosphere", subdivisions=3, radius_m=0.01).n_vertices == 642


@pytest.mark.parametrize(
    ("name", "params", "message"),
    [
        ("icosphere", {"subdivisions": 7}, r"subdivisions must be in 0\.\.6, got 7"),
        ("icosphere", {"subdivisions": 2.0}, r"subdivisions must be an integer in 0\.\.6"),
        ("icosphere", {"subdivisions": -1}, r"subdivisions must be in 0\.\.6, got -1"),
        ("ellipsoid", {"subdivisions": -3}, r"subdivisions must be in 0\.\.6, got -3"),
        ("icosphere", {"radius_m": 0.0}, r"radius_m must be > 0"),
        ("icosphere", {"radius_m": -1.0}, r"radius_m must be > 0"),
        ("icosphere", {"radius_m": math.nan}, r"radius_m must be a finite number > 0"),
        ("icosphere", {"radius_m": True}, r"radius_m must be a finite number > 0"),
        ("ellipsoid", {"radii_m": (0.1, 0.1)}, r"radii_m must be a sequence of 3 values"),
        ("ellipsoid", {"radii_m": (0.1, -0.1, 0.1)}, r"radii_m\[1\] must be > 0"),
        ("capsule", {"radius_m": 0.05, "length_m": 0.1}, r"length_m must be > 2 \* radius_m = 0\.1 m"),
        ("capsule", {"count": (16, 2)}, r"count\[1\] must be in >= 3"),
        ("tube", {"segments": 2}, r"segments must be in >= 3, got 2"),
        ("tube", {"rings": 1}, r"rings must be in >= 2, got 1"),
        ("tube", {"cap": 1}, r"cap must be true or false"),
        ("tube", {"radius_m": 0.1, "length_m": 0.2}, r"length_m must be > 2 \* radius_m"),
        ("stomach", {"bend_deg": 0.0}, r"bend_deg must be in \(0, 180\]"),
        ("stomach", {"length_m": 0.04}, r"length_m must be > fundus_radius_m \+ antrum_radius_m"),
        ("stomach", {"fundus_radius_m": 0.06}, r"too wide for its bend"),
    ],
)
def test_invalid_parameters_name_the_parameter_and_range(name: str, params: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        primitive(name, **params)
