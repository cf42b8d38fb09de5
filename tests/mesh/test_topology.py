"""build_topology: lumped masses, rest lengths, pinned masks and the refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cavity_env.mesh import build_topology, icosphere, stomach, tube


def test_masses_positive_and_sum_to_total() -> None:
    for mesh in (icosphere(3), tube(), stomach()):
        topology = build_topology(mesh, total_mass_kg=0.35)
        assert np.all(topology.mass > 0)
        assert math.isclose(float(topology.mass.sum()), 0.35, rel_tol=1e-12)
        assert topology.mass.shape == (mesh.n_vertices,) and topology.mass.dtype == np.float64


def test_masses_are_uniform_ish_on_an_icosphere() -> None:
    mass = build_topology(icosphere(3), 1.0).mass
    assert mass.max() / mass.min() < 1.5
    assert mass.mean() == pytest.approx(1.0 / 642)


def test_masses_are_one_third_of_adjacent_areas() -> None:
    mesh = stomach()
    expected = np.zeros(mesh.n_vertices)
    for face in mesh.faces:
        a, b, c = mesh.vertices[face]
        expected[face] += 0.5 * np.linalg.norm(np.cross(b - a, c - a)) / 3.0
    mass = build_topology(mesh, 2.0).mass
    np.testing.assert_allclose(mass, expected * 2.0 / expected.sum(), rtol=1e-12)


def test_rest_length_equals_edge_lengths() -> None:
    mesh = tube()
    topology = build_topology(mesh, 0.1)
    np.testing.assert_array_equal(topology.edges, mesh.edges)
    i, j = topology.edges.T
    np.testing.assert_allclose(
        topology.rest_length, np.linalg.norm(mesh.vertices[i] - mesh.vertices[j], axis=1)
    )
    assert topology.n_edges == 3 * mesh.n_faces // 2
    np.testing.assert_array_equal(topology.vertices, mesh.vertices)
    np.testing.assert_array_equal(topology.faces, mesh.faces)


def test_arrays_are_read_only() -> None:
    topology = build_topology(icosphere(1), 1.0, pinned=[0])
    for field in ("vertices", "faces", "edges", "rest_length", "mass", "pinned"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(topology, field)[0] = 0


def test_pinned_forms() -> None:
    mesh = icosphere(1)
    assert not build_topology(mesh, 1.0).pinned.any()
    assert not build_topology(mesh, 1.0, pinned=[]).pinned.any()
    by_index = build_topology(mesh, 1.0, pinned=np.array([3, 5, 5])).pinned
    assert by_index.dtype == np.bool_ and np.flatnonzero(by_index).tolist() == [3, 5]
    mask = np.zeros(mesh.n_vertices, dtype=bool)
    mask[[3, 5]] = True
    np.testing.assert_array_equal(build_topology(mesh, 1.0, pinned=mask).pinned, by_index)


@pytest.mark.parametrize(
    ("pinned", "message"),
    [
        ([42], r"pinned indices must be in 0\.\.41, got \[42\]"),
        ([-1], r"pinned indices must be in 0\.\.41, got \[-1\]"),
        (np.zeros(5, dtype=bool), r"pinned mask must have shape \(42,\), got \(5,\)"),
        ([0.5], "pinned must be None, a bool mask"),
        (np.ones(42, dtype=bool), "all 42 vertices of mesh 'icosphere' are pinned"),
        (np.arange(42), "all 42 vertices"),
    ],
)
def test_bad_pinned_refused(pinned: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build_topology(icosphere(1), 1.0, pinned=pinned)  # type: ignore[arg-type]


@pytest.mark.parametrize("total", [0.0, -1.0, math.nan, math.inf, True, "1"])
def test_bad_total_mass_refused(total: object) -> None:
    with pytest.raises(ValueError, match="total_mass_kg must be a finite number > 0"):
        build_topology(icosphere(1), total)  # type: ignore[arg-type]
