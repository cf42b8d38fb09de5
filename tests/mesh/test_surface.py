"""SurfaceMesh properties: frozen arrays, unique sorted edges, bounding radius, signed volume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cavity_env.mesh import SurfaceMesh, icosphere, stomach


def test_edges_are_unique_sorted_and_cached() -> None:
    mesh = stomach()
    edges = mesh.edges
    assert edges.dtype == np.int64 and edges.shape == (3 * mesh.n_faces // 2, 2)
    assert np.all(edges[:, 0] < edges[:, 1])
    assert np.all(np.diff(edges[:, 0]) >= 0)
    assert np.array_equal(np.unique(edges, axis=0), edges)
    assert mesh.edges is edges and not edges.flags.writeable


def test_frozen() -> None:
    mesh = icosphere(1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        mesh.name = "other"  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        mesh.vertices[0, 0] = 1.0


def test_bounding_radius_is_from_the_vertex_centroid() -> None:
    mesh = icosphere(2, radius_m=0.05)
    moved = SurfaceMesh(mesh.vertices + np.array([1.0, 2.0, 3.0]), mesh.faces, "moved")
    assert moved.bounding_radius == pytest.approx(0.05)


def test_volume_is_signed_and_translation_invariant() -> None:
    mesh = icosphere(3, radius_m=0.05)
    far = SurfaceMesh(mesh.vertices + 1e3, mesh.faces, "far")
    assert far.volume == pytest.approx(mesh.volume, rel=1e-9)
    inward = SurfaceMesh(mesh.vertices, mesh.faces[:, ::-1], "inward")
    assert inward.volume == pytest.approx(-mesh.volume)
    assert mesh.area == pytest.approx(4 * np.pi * 0.05**2, rel=0.01)
