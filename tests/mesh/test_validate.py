"""validate_mesh: every MeshError path with a real bad mesh, and the fix_orientation repairs."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.mesh import MeshError, SurfaceMesh, validate_mesh

Arrays = tuple[np.ndarray, np.ndarray]

# A corner tetrahedron wound outward: the smallest closed surface.
TET_VERTICES = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_good_sphere_passes_and_is_frozen(sphere: Arrays) -> None:
    mesh = validate_mesh(*sphere, name="ball")
    assert isinstance(mesh, SurfaceMesh)
    assert (mesh.n_vertices, mesh.n_faces, mesh.name) == (42, 80, "ball")
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert not mesh.vertices.flags.writeable and not mesh.faces.flags.writeable
    assert mesh.volume > 0


def test_tetrahedron_is_the_smallest_closed_surface() -> None:
    mesh = validate_mesh(TET_VERTICES, TET_FACES)
    assert mesh.volume == pytest.approx(1 / 6)
    assert mesh.euler_characteristic == 2


def test_message_names_the_source(sphere: Arrays) -> None:
    vertices, faces = sphere
    with pytest.raises(MeshError, match=r"^mesh 'organs/foo\.stl': not watertight"):
        validate_mesh(vertices, faces[1:], name="organs/foo.stl")


def test_mesh_error_is_a_value_error() -> None:
    assert issubclass(MeshError, ValueError)


def test_not_watertight(sphere: Arrays) -> None:
    vertices, faces = sphere
    a, b, c = faces[0]
    with pytest.raises(MeshError, match=r"not watertight: 3 boundary edges .*first: \(") as info:
        validate_mesh(vertices, faces[1:])
    for edge in (sorted((a, b)), sorted((b, c)), sorted((a, c))):
        assert f"({edge[0]}, {edge[1]})" in str(info.value)


def test_non_manifold_edge_two_tetrahedra_glued_on_an_edge() -> None:
    # second tetrahedron shares edge (0, 1) with the first and lies on the other side of it
    vertices = np.vstack([TET_VERTICES, [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]])
    faces = np.vstack([TET_FACES, np.array([[0, 4, 1], [0, 1, 5], [0, 5, 4], [1, 4, 5]])])
    with pytest.raises(MeshError, match=r"1 non-manifold edges .*\(0, 1\) in faces \(0, 1, 4, 5\)"):
        validate_mesh(vertices, faces)


def test_non_manifold_edge_fin(sphere: Arrays) -> None:
    vertices, faces = sphere
    a, b, _ = faces[0]
    fin_tip = 2.0 * vertices[a]
    with pytest.raises(MeshError, match="non-manifold edges are shared by more than 2 faces"):
        validate_mesh(np.vstack([vertices, fin_tip]), np.vstack([faces, [a, b, len(vertices)]]))


def test_non_manifold_vertex_two_tetrahedra_tip_to_tip() -> None:
    vertices = np.vstack([TET_VERTICES, -TET_VERTICES[1:]])
    faces = np.vstack([TET_FACES, np.where(TET_FACES == 0, 0, TET_FACES + 3)])
    with pytest.raises(MeshError, match=r"1 non-manifold vertices .*first: 0\)"):
        validate_mesh(vertices, faces, fix_orientation=True)


def test_degenerate_face_repeated_index(sphere: Arrays) -> None:
    vertices, faces = sphere
    faces[7] = [faces[7, 0], faces[7, 0], faces[7, 1]]
    with pytest.raises(MeshError, match=r"1 degenerate faces repeat a vertex index \(first: face 7 = "):
        validate_mesh(vertices, faces)


def _split_edge_with_sliver(vertices: np.ndarray, faces: np.ndarray) -> Arrays:
    """Put a vertex m at the midpoint of edge (a, b) of face 0 = (a, b, c): faces (a, m, c), (m, b, c) and
    the zero-area sliver (a, b, m) keep the surface closed and consistently wound."""
    a, b, c = faces[0]
    m = len(vertices)
    new_vertices = np.vstack([vertices, 0.5 * (vertices[a] + vertices[b])])
    new_faces = np.vstack([faces[1:], [[a, m, c], [m, b, c], [a, b, m]]])
    return new_vertices, new_faces


def test_degenerate_face_zero_area_sliver(sphere: Arrays) -> None:
    vertices, faces = _split_edge_with_sliver(*sphere)
    sliver = len(faces) - 1
    with pytest.raises(MeshError, match=rf"1 degenerate faces have near-zero area .*face {sliver} \(area"):
        validate_mesh(vertices, faces)


def test_duplicate_face(sphere: Arrays) -> None:
    vertices, faces = sphere
    faces = np.vstack([faces, faces[3, ::-1]])
    with pytest.raises(MeshError, match=r"1 duplicate faces .*faces 3 = 80"):
        validate_mesh(vertices, faces)


def test_inconsistent_winding_refused_then_repaired(sphere: Arrays) -> None:
    vertices, faces = sphere
    bad = faces.copy()
    bad[5] = bad[5, ::-1]
    with pytest.raises(MeshError, match=r"inconsistent winding: 3 edges .*fix_orientation=True"):
        validate_mesh(vertices, bad)
    fixed = validate_mesh(vertices, bad, fix_orientation=True)
    np.testing.assert_array_equal(np.sort(fixed.faces, axis=1), np.sort(faces, axis=1))
    assert fixed.volume == pytest.approx(validate_mesh(vertices, faces).volume, rel=1e-12)


def test_inconsistent_winding_repaired_when_face_zero_is_the_odd_one(sphere: Arrays) -> None:
    vertices, faces = sphere
    bad = faces.copy()
    bad[1:] = bad[1:, ::-1]  # BFS keeps face 0, flips the rest, then the whole surface turns outward
    fixed = validate_mesh(vertices, bad, fix_orientation=True)
    assert fixed.volume > 0


def test_inward_normals_refused_then_flipped(sphere: Arrays) -> None:
    vertices, faces = sphere
    with pytest.raises(MeshError, match=r"inward normals: signed volume -.* < 0; pass fix_orientation=True"):
        validate_mesh(vertices, faces[:, ::-1])
    fixed = validate_mesh(vertices, faces[:, ::-1], fix_orientation=True)
    assert fixed.volume == pytest.approx(validate_mesh(vertices, faces).volume, rel=1e-12)


def _klein_bottle(n: int = 24, m: int = 12) -> Arrays:
    """A closed, edge-manifold, non-orientable grid (figure-8 immersion of the Klein bottle)."""
    u = 2 * np.pi * np.arange(n) / n
    v = 2 * np.pi * np.arange(m) / m
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = 3.0 + np.cos(uu / 2) * np.sin(vv) - np.sin(uu / 2) * np.sin(2 * vv)
    z = np.sin(uu / 2) * np.sin(vv) + np.cos(uu / 2) * np.sin(2 * vv)
    vertices = np.stack([r * np.cos(uu), r * np.sin(uu), z], axis=-1).reshape(-1, 3)

    def index(i: int, j: int) -> int:
        if i == n:  # the seam glues (n, j) to (0, -j): the twist that makes it non-orientable
            i, j = 0, -j
        return i * m + j % m

    faces = []
    for i in range(n):
        for j in range(m):
            a, b, c, d = index(i, j), index(i + 1, j), index(i + 1, j + 1), index(i, j + 1)
            faces += [[a, b, c], [a, c, d]]
    return vertices, np.array(faces)


def test_non_orientable_surface_cannot_be_repaired() -> None:
    vertices, faces = _klein_bottle()
    with pytest.raises(MeshError, match="inconsistent winding"):
        validate_mesh(vertices, faces)
    with pytest.raises(MeshError, match="not orientable"):
        validate_mesh(vertices, faces, fix_orientation=True)


def test_zero_volume_refused() -> None:
    # octahedron whose +z apex is folded onto the -z apex: closed, consistent, encloses nothing
    vertices = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, -1], [0, 0, -1]], float)
    top, bottom = 4, 5
    faces = [[i, (i + 1) % 4, top] for i in range(4)] + [[(i + 1) % 4, i, bottom] for i in range(4)]
    with pytest.raises(MeshError, match="encloses zero volume"):
        validate_mesh(vertices, np.array(faces), fix_orientation=True)


def test_too_few_vertices() -> None:
    with pytest.raises(MeshError, match=r"too few vertices: 3 < min_vertices = 4"):
        validate_mesh(TET_VERTICES[:3], [[0, 1, 2], [0, 2, 1]])


def test_min_vertices_is_configurable(sphere: Arrays) -> None:
    with pytest.raises(MeshError, match=r"too few vertices: 42 < min_vertices = 100"):
        validate_mesh(*sphere, min_vertices=100)
    with pytest.raises(ValueError, match="min_vertices must be an integer >= 1"):
        validate_mesh(*sphere, min_vertices=0)


@pytest.mark.parametrize("bad_index", [42, -1])
def test_face_index_out_of_range(sphere: Arrays, bad_index: int) -> None:
    vertices, faces = sphere
    faces[9, 2] = bad_index
    with pytest.raises(
        MeshError, match=rf"1 faces index outside 0\.\.41 \(first: face 9 = \(.*{bad_index}\)"
    ):
        validate_mesh(vertices, faces)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinate(sphere: Arrays, value: float) -> None:
    vertices, faces = sphere
    vertices[11, 1] = value
    with pytest.raises(MeshError, match=r"1 vertices have non-finite coordinates \(first: vertex 11\)"):
        validate_mesh(vertices, faces)


def test_unreferenced_vertex(sphere: Arrays) -> None:
    vertices, faces = sphere
    with pytest.raises(MeshError, match=r"1 unreferenced vertices .*first: 42\)"):
        validate_mesh(np.vstack([vertices, [5.0, 5.0, 5.0]]), faces)


def test_two_components(sphere: Arrays) -> None:
    vertices, faces = sphere
    two_v = np.vstack([vertices, vertices + np.array([3.0, 0.0, 0.0])])
    two_f = np.vstack([faces, faces + len(vertices)])
    with pytest.raises(MeshError, match=r"2 connected components.*42, 42"):
        validate_mesh(two_v, two_f)


@pytest.mark.parametrize(
    ("vertices", "faces", "message"),
    [
        (np.zeros((4, 2)), TET_FACES, r"vertices must have shape \(N, 3\), got \(4, 2\)"),
        (TET_VERTICES.astype(complex), TET_FACES, "vertices must be a real numeric array"),
        (TET_VERTICES, TET_FACES.astype(float), "faces must be an integer array, got dtype float64"),
        (TET_VERTICES, TET_FACES[:, :2], r"faces must have shape \(F, 3\)"),
        (TET_VERTICES, np.zeros((0, 3), dtype=int), "has no faces"),
    ],
)
def test_array_shapes_and_dtypes(vertices: np.ndarray, faces: np.ndarray, message: str) -> None:
    with pytest.raises(MeshError, match=message):
        validate_mesh(vertices, faces)


def test_inputs_are_not_modified_or_frozen(sphere: Arrays) -> None:
    vertices, faces = sphere
    before = faces.copy()
    validate_mesh(vertices, faces[:, ::-1], fix_orientation=True)
    assert vertices.flags.writeable and faces.flags.writeable
    np.testing.assert_array_equal(faces, before)
