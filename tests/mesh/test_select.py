"""Selections (ball, cap) and area-weighted vertex normals, for rest and deformed positions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cavity_env.mesh import cap_vertices, icosphere, tube, vertex_normals, vertices_within


def test_vertices_within_ball() -> None:
    mesh = icosphere(3, radius_m=0.05)
    top = int(np.argmax(mesh.vertices[:, 2]))
    assert vertices_within(mesh, mesh.vertices[top], 0.0).tolist() == [top]
    near = vertices_within(mesh, mesh.vertices[top], 0.02)
    distances = np.linalg.norm(mesh.vertices - mesh.vertices[top], axis=1)
    np.testing.assert_array_equal(near, np.flatnonzero(distances <= 0.02))
    assert near.dtype == np.int64
    assert vertices_within(mesh, (0.0, 0.0, 0.0), 0.051).size == mesh.n_vertices
    assert vertices_within(mesh.vertices * 2, (0.0, 0.0, 0.0), 0.051).size == 0  # deformed positions


def test_cap_vertices_along_a_direction() -> None:
    mesh = icosphere(3, radius_m=0.05)
    bottom = cap_vertices(mesh, (0.0, 0.0, -2.0), 0.1)
    np.testing.assert_array_equal(bottom, np.flatnonzero(mesh.vertices[:, 2] <= -0.05 + 0.01 + 1e-12))
    assert cap_vertices(mesh, (0, 0, 1), 1.0).size == mesh.n_vertices
    assert cap_vertices(mesh, (0, 0, 1), 1e-9).tolist() == [int(np.argmax(mesh.vertices[:, 2]))]


def test_cap_vertices_pick_the_end_of_a_tube() -> None:
    mesh = tube(radius_m=0.015, length_m=0.12, segments=24, rings=24, cap=True)
    end = cap_vertices(mesh, (1.0, 0.0, 0.0), 0.125)  # the +x hemisphere: 0.015 m of 0.12 m
    np.testing.assert_array_equal(end, np.flatnonzero(mesh.vertices[:, 0] >= 0.045 - 1e-12))
    assert set(range(23 * 24, 24 * 24)) <= set(end.tolist())  # the last body ring


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda m: vertices_within(m, (0, 0), 0.1), "center_m must be 3 finite coordinates"),
        (lambda m: vertices_within(m, (0, 0, 0), -0.1), "radius_m must be a finite number >= 0"),
        (lambda m: cap_vertices(m, (0, 0, 0), 0.1), "direction must be 3 finite coordinates, not all zero"),
        (lambda m: cap_vertices(m, (0, 0, 1), 0.0), r"fraction must be in \(0, 1\]"),
        (lambda m: cap_vertices(m, (0, 0, 1), 1.5), r"fraction must be in \(0, 1\]"),
        (lambda m: cap_vertices(np.zeros((3, 2)), (0, 0, 1), 0.5), r"shape \(N, 3\)"),
    ],
)
def test_selection_arguments_checked(call, message: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=message):
        call(icosphere(1))


def test_vertex_normals_of_a_sphere_are_radial() -> None:
    mesh = icosphere(3)
    normals = vertex_normals(mesh.vertices, mesh.faces)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    radial = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", normals, radial).min() > 0.999


def test_vertex_normals_batched_equal_single_and_rotate_with_the_mesh() -> None:
    mesh = icosphere(2)
    rotation = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()
    rng = np.random.default_rng(0)
    deformed = mesh.vertices + 0.003 * rng.standard_normal(mesh.vertices.shape)
    batch = np.stack([mesh.vertices, deformed, deformed @ rotation.T])
    normals = vertex_normals(batch, mesh.faces)
    assert normals.shape == (3, mesh.n_vertices, 3)
    np.testing.assert_allclose(normals[1], vertex_normals(deformed, mesh.faces), atol=1e-14)
    np.testing.assert_allclose(normals[2], normals[1] @ rotation.T, atol=1e-12)
    np.testing.assert_allclose(vertex_normals(7.0 * deformed, mesh.faces), normals[1], atol=1e-12)


def test_vertex_normals_area_weighting() -> None:
    # vertex 0 joins a big face with normal +z and a small face with normal +x
    vertices = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 4]])
    n0 = vertex_normals(vertices, faces)[0]
    expected = np.array([0.005, 0.0, 2.0])  # area-weighted sum of the unit face normals
    np.testing.assert_allclose(n0, expected / np.linalg.norm(expected))


def test_vertex_normals_unused_vertex_is_zero_without_warning() -> None:
    mesh = icosphere(1)
    vertices = np.vstack([mesh.vertices, [[9.0, 9.0, 9.0]]])
    normals = vertex_normals(vertices, mesh.faces)
    np.testing.assert_array_equal(normals[-1], 0.0)
