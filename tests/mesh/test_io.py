"""load_mesh: OBJ/STL/PLY round trips through trimesh export, welding, scaling and every refusal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from cavity_env.mesh import MeshError, icosphere, load_mesh, stomach


def _export(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".STL"])
def test_round_trip(tmp_path: Path, suffix: str) -> None:
    source = stomach()
    path = _export(tmp_path / f"organ{suffix}", source.vertices, source.faces)
    loaded = load_mesh(path)
    assert loaded.name == str(path)
    # STL stores triangle soup (3 vertices per face); welding must recover the source's vertex count
    assert (loaded.n_vertices, loaded.n_faces) == (source.n_vertices, source.n_faces)
    assert loaded.euler_characteristic == 2
    assert loaded.volume == pytest.approx(source.volume, rel=1e-5)  # STL is float32


def test_stl_is_soup_on_disk(tmp_path: Path) -> None:
    source = icosphere(2)
    path = _export(tmp_path / "s.stl", source.vertices, source.faces)
    raw = trimesh.load_mesh(path, process=False)
    assert len(raw.vertices) == 3 * source.n_faces
    assert load_mesh(path).n_vertices == 162


def test_scale_converts_units(tmp_path: Path) -> None:
    source = icosphere(2, radius_m=50.0)  # a file in millimetres
    path = _export(tmp_path / "mm.ply", source.vertices, source.faces)
    assert load_mesh(path, scale=1e-3).bounding_radius == pytest.approx(0.05)
    with pytest.raises(ValueError, match="scale must be a finite number > 0"):
        load_mesh(path, scale=0.0)


def test_inward_file_refused_then_fixed(tmp_path: Path) -> None:
    source = icosphere(2)
    path = _export(tmp_path / "inward.ply", source.vertices, source.faces[:, ::-1])
    with pytest.raises(MeshError, match=r"inward\.ply': inward normals.*fix_orientation=True"):
        load_mesh(path)
    assert load_mesh(path, fix_orientation=True).volume == pytest.approx(source.volume)


def test_open_file_refused_with_its_path(tmp_path: Path) -> None:
    source = icosphere(2)
    path = _export(tmp_path / "open.obj", source.vertices, source.faces[1:])
    with pytest.raises(MeshError, match=r"open\.obj': not watertight"):
        load_mesh(path)


def test_min_vertices_is_passed_on(tmp_path: Path) -> None:
    source = icosphere(1)
    path = _export(tmp_path / "s.obj", source.vertices, source.faces)
    with pytest.raises(MeshError, match="too few vertices: 42 < min_vertices = 100"):
        load_mesh(path, min_vertices=100)


def test_several_geometries_are_concatenated_then_refused(tmp_path: Path) -> None:
    a = trimesh.creation.icosphere(1)
    b = trimesh.creation.icosphere(1)
    b.apply_translation([3.0, 0.0, 0.0])
    path = tmp_path / "two.ply"
    trimesh.util.concatenate([a, b]).export(path)
    with pytest.raises(MeshError, match="2 connected components"):
        load_mesh(path)
    scene_path = tmp_path / "scene.obj"
    trimesh.Scene([a, b]).export(scene_path)
    with pytest.raises(MeshError, match="2 connected components"):
        load_mesh(scene_path)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.stl"
    with pytest.raises(FileNotFoundError, match=r"nope\.stl"):
        load_mesh(path)


def test_unsupported_extension(tmp_path: Path) -> None:
    path = tmp_path / "organ.off"
    path.write_text("OFF\n")
    with pytest.raises(MeshError, match=r"unsupported file type '\.off'; supported: \.obj, \.ply, \.stl"):
        load_mesh(path)


def test_unreadable_and_faceless_files(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.ply"
    garbage.write_text("garbage\n")
    with pytest.raises(MeshError, match=r"cannot read mesh file '.*garbage\.ply': not a PLY file"):
        load_mesh(garbage)
    points = tmp_path / "points.obj"
    points.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(MeshError, match=r"points\.obj': holds no triangle faces"):
        load_mesh(points)


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".OBJ"])
def test_random_bytes_are_not_a_mesh(tmp_path: Path, suffix: str) -> None:
    """Garbage with a mesh name says it cannot be read and why; it used to blame a missing module."""
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(np.random.default_rng(0).bytes(300))
    with pytest.raises(MeshError, match=r"^cannot read mesh file '.*garbage\.(obj|stl|ply|OBJ)': ") as info:
        load_mesh(path)
    assert "module" not in str(info.value) and "charset" not in str(info.value)


def test_empty_file_cannot_be_read(tmp_path: Path) -> None:
    path = tmp_path / "empty.stl"
    path.write_bytes(b"")
    with pytest.raises(MeshError, match=r"cannot read mesh file '.*empty\.stl': the file is empty"):
        load_mesh(path)


def test_binary_stl_whose_size_matches_its_header_is_read(tmp_path: Path) -> None:
    """The sniffing that refuses garbage lets a real binary STL through (its size is 84 + 50 n)."""
    source = icosphere(1)
    path = _export(tmp_path / "ball.stl", source.vertices, source.faces)
    assert path.stat().st_size == 84 + 50 * source.n_faces
    assert load_mesh(path).n_vertices == source.n_vertices


def test_latin1_comment_in_an_obj_loads(tmp_path: Path) -> None:
    """A valid OBJ that is not UTF-8 (a Latin-1 comment) loads: trimesh decodes it with charset-normalizer."""
    source = icosphere(1)
    text = trimesh.exchange.obj.export_obj(trimesh.Trimesh(source.vertices, source.faces, process=False))
    path = tmp_path / "caf\u00e9.obj"
    path.write_bytes(("# mod\u00e8le de l'estomac, r\u00e9vis\u00e9\n" + text).encode("latin-1"))
    with pytest.raises(UnicodeDecodeError):
        path.read_bytes().decode("utf-8")
    loaded = load_mesh(path)
    assert (loaded.n_vertices, loaded.n_faces) == (source.n_vertices, source.n_faces)


def test_charset_normalizer_is_what_trimesh_decodes_with() -> None:
    """The declared dependency is the one trimesh uses for text that is not UTF-8."""
    import charset_normalizer  # noqa: F401  (declared in pyproject.toml for this)

    assert trimesh.util.decode_text("# r\u00e9sum\u00e9\nv 0 0 0\n".encode("latin-1")).endswith("v 0 0 0\n")


@pytest.mark.parametrize(("suffix", "bad"), [(".obj", np.nan), (".ply", np.inf), (".stl", -np.inf)])
def test_non_finite_vertex_in_a_file_is_named_as_such(tmp_path: Path, suffix: str, bad: float) -> None:
    """NaN/inf coordinates are reported as non-finite, not as the holes trimesh's clean-up would make."""
    source = icosphere(1)
    vertices = source.vertices.copy()
    vertices[3, 0] = bad
    with np.errstate(invalid="ignore"):  # trimesh's STL export computes face normals of the bad vertex
        path = _export(tmp_path / f"bad{suffix}", vertices, source.faces)
    with pytest.raises(MeshError, match="vertices have non-finite coordinates") as info:
        load_mesh(path)
    assert "watertight" not in str(info.value)
