"""Scene -> mesh and model: pinned vertices, mesh files, precision and the stable-step refusal."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cavity_env.mesh import MeshError, icosphere
from cavity_env.physics import stable_dt
from cavity_env.scene import (
    SceneError,
    build_mesh,
    build_model,
    build_scene,
    list_scenarios,
    load_scene,
    pinned_vertices,
)


@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_scenario_builds(name: str) -> None:
    """Each scene gives a consistent mesh + model whose step passes the stable-step rule."""
    built = build_scene(load_scene(name))
    sim = built.scene.simulation
    assert built.model.rest_positions.shape == (built.mesh.n_vertices, 3)
    assert np.array_equal(np.flatnonzero(built.model.pinned), pinned_vertices(built.scene, built.mesh))
    assert built.model.mass.sum() == pytest.approx(built.scene.material.total_mass_kg)
    assert built.model.dtype == sim.dtype
    assert built.top_mode.omega > 0.0
    assert sim.dt_s <= built.stable_dt_s or sim.allow_unstable_dt


def _heights(name: str, overrides: dict[str, object]) -> tuple[np.ndarray, np.ndarray]:
    """(z of every vertex, pinned indices) of the scene with overrides."""
    scene = load_scene(name, overrides)
    mesh = build_mesh(scene)
    return mesh.vertices @ np.array([0.0, 0.0, 1.0]), pinned_vertices(scene, mesh)


def test_pin_none_pins_nothing() -> None:
    """pin = 'none' leaves the cavity free."""
    _, pinned = _heights("sphere", {"support.pin": "none"})
    assert pinned.size == 0
    assert not build_model(load_scene("sphere", {"support.pin": "none"})).pinned.any()


def test_pin_cap_pins_the_cap_facing_direction() -> None:
    """pin = 'cap' holds exactly the vertices in the bottom fraction of the height."""
    z, pinned = _heights("sphere", {"support.pin": "cap", "support.fraction": 0.15})
    extent = z.max() - z.min()
    expected = np.flatnonzero(z <= z.min() + 0.15 * extent + 1e-12)
    assert np.array_equal(pinned, expected)
    assert 0 < pinned.size < z.size // 4


def test_pin_both_ends_pins_two_opposite_caps() -> None:
    """pin = 'both_ends' holds the caps along +direction and -direction, and only them."""
    z, pinned = _heights("sphere", {"support.pin": "both_ends", "support.fraction": 0.15})
    _, bottom = _heights("sphere", {"support.pin": "cap", "support.fraction": 0.15})
    top = np.flatnonzero(z >= z.max() - 0.15 * (z.max() - z.min()) - 1e-12)
    assert np.array_equal(pinned, np.union1d(bottom, top))
    assert top.size == bottom.size  # the icosphere is symmetric


def test_pin_both_ends_of_a_tube() -> None:
    """A tube along x pinned at both ends: every pinned vertex is near an end, both ends held."""
    scene = load_scene(
        "sphere",
        {
            "mesh.primitive": "tube",
            "mesh.params": {"segments": 12, "rings": 8},
            "support.pin": "both_ends",
            "support.direction": [1.0, 0.0, 0.0],
            "support.fraction": 0.1,
        },
    )
    mesh = build_mesh(scene)
    x = mesh.vertices[pinned_vertices(scene, mesh), 0]
    half = 0.5 * 0.12
    assert np.all(np.abs(x) >= half - 0.1 * 2 * half - 1e-9)
    assert (x > 0).any() and (x < 0).any()


def test_pin_indices_pins_exactly_those() -> None:
    """pin = 'indices' holds the listed vertices, deduplicated and sorted."""
    scene = load_scene("sphere", {"support.pin": "indices", "support.indices": [7, 3, 7, 0]})
    assert np.array_equal(pinned_vertices(scene, build_mesh(scene)), [0, 3, 7])
    assert np.array_equal(np.flatnonzero(build_model(scene).pinned), [0, 3, 7])


def test_pinned_index_out_of_range_is_refused_at_build(refused: Callable[..., str]) -> None:
    """An index past the mesh's vertices is caught when the mesh is known, with the allowed span."""
    text = '[support]\npin = "indices"\nindices = [0, 162]\n'
    refused(text, "[support] indices: 162 is out of range", "162 vertices", "allowed 0..161", build=True)


def test_float32_scene_gives_a_float32_model() -> None:
    """dtype = 'float32' reaches every float array of the model."""
    built = build_scene(load_scene("sphere", {"simulation.dtype": "float32"}))
    assert built.model.dtype == "float32"
    for array in (built.model.rest_positions, built.model.rest_length, built.model.mass):
        assert array.dtype == np.float32
    assert build_model(load_scene("sphere")).rest_positions.dtype == np.float64


def test_mesh_file_missing_is_refused(refused: Callable[..., str], tmp_path: Path) -> None:
    """A mesh path is resolved against the scene file; a missing one is named both ways."""
    refused(
        '[mesh]\nfile = "organs/liver.obj"\n',
        "[mesh] file = 'organs/liver.obj'",
        "no such file",
        str(tmp_path / "organs" / "liver.obj"),
        build=True,
    )


def test_mesh_file_relative_to_the_scene_file(scene_file: Callable[..., Path], tmp_path: Path) -> None:
    """A closed OBJ next to the scene loads, scaled; the primitive and its params are ignored."""
    (tmp_path / "organs").mkdir()
    trimesh.creation.icosphere(subdivisions=1, radius=1.0).export(tmp_path / "organs" / "ball.obj")
    path = scene_file('[mesh]\nfile = "organs/ball.obj"\nscale = 0.04\n')
    built = build_scene(load_scene(path))
    assert built.mesh.n_vertices == 42
    assert np.linalg.norm(built.mesh.vertices, axis=1) == pytest.approx(0.04)


def test_open_mesh_file_fails_with_the_mesh_layers_error(
    scene_file: Callable[..., Path], tmp_path: Path
) -> None:
    """An OBJ of a sphere with a face removed is not a closed surface: MeshError, naming the mesh file."""
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    opened = trimesh.Trimesh(sphere.vertices, sphere.faces[1:], process=False)
    opened.export(tmp_path / "open.obj")
    scene = load_scene(scene_file('[mesh]\nfile = "open.obj"\n'))
    with pytest.raises(MeshError, match=r"open\.obj.*not watertight"):
        build_scene(scene)


def test_unsupported_mesh_file_type_fails_with_mesh_error(
    scene_file: Callable[..., Path], tmp_path: Path
) -> None:
    """A mesh file of a type trimesh is not asked to read is refused by the mesh layer."""
    (tmp_path / "organ.txt").write_text("not a mesh\n")
    with pytest.raises(MeshError, match=r"unsupported file type '\.txt'"):
        build_scene(load_scene(scene_file('[mesh]\nfile = "organ.txt"\n')))


@pytest.mark.parametrize(
    ("params", "parts"),
    [
        ("radius_m = -0.05", ("[mesh.params] radius_m must be > 0", "-0.05")),
        ("subdivisions = 9", ("[mesh.params] subdivisions must be in 0..6", "9")),
        ('subdivisions = "2"', ("[mesh.params] subdivisions must be an integer in 0..6", "'2'")),
        ("radius_m = nan", ("[mesh.params] radius_m", "finite", "nan")),
    ],
)
def test_bad_primitive_parameter_is_refused_at_build(
    refused: Callable[..., str], params: str, parts: tuple[str, ...]
) -> None:
    """The primitive checks its own parameters; the scene layer adds file and table."""
    refused(f"[mesh.params]\n{params}\n", *parts, build=True)


def test_primitive_parameters_reach_the_mesh() -> None:
    """[mesh.params] are the primitive's keyword arguments."""
    mesh = build_mesh(load_scene("sphere", {"mesh.params.subdivisions": 1, "mesh.params.radius_m": 0.03}))
    assert mesh.n_vertices == icosphere(1, 0.03).n_vertices == 42
    assert np.linalg.norm(mesh.vertices, axis=1) == pytest.approx(0.03)


def test_step_beyond_the_stable_estimate_is_refused_with_the_limit(refused: Callable[..., str]) -> None:
    """dt_s above the integrator's stable-step estimate fails at build, giving the limit and the way out."""
    text = (Path(__file__).parents[2] / "scenarios" / "sphere.toml").read_text()
    scene = load_scene("sphere")
    limit = stable_dt(build_model(scene), "rk4")
    assert 0.002 < limit < 0.05
    refused(
        text,
        "[simulation] dt_s = 0.05",
        f"beyond the stable-step estimate {limit:.3g} s",
        "integrator 'rk4'",
        "omega_max",
        "allow_unstable_dt = true",
        overrides={"simulation.dt_s": 0.05},
        build=True,
    )


def test_step_beyond_the_estimate_is_accepted_when_allowed() -> None:
    """allow_unstable_dt = true builds the same model and reports the limit it exceeds."""
    built = build_scene(load_scene("sphere", {"simulation.dt_s": 0.05, "simulation.allow_unstable_dt": True}))
    assert built.stable_dt_s < built.scene.simulation.dt_s == 0.05


def test_stable_limit_depends_on_the_integrator() -> None:
    """Explicit Euler's limit is below RK4's on the same model; the sphere's dt passes only the latter."""
    euler = load_scene(
        "sphere", {"simulation.integrator": "explicit_euler", "simulation.allow_unstable_dt": True}
    )
    built = build_scene(euler)
    assert built.stable_dt_s < 0.002 < build_scene(load_scene("sphere")).stable_dt_s
    with pytest.raises(SceneError, match="integrator 'explicit_euler'"):
        build_scene(load_scene("sphere", {"simulation.integrator": "explicit_euler"}))


def test_a_huge_support_direction_pins_the_same_cap() -> None:
    """[0, 0, -1e200] overflowed the norm, and the cap then held every vertex."""
    scene = load_scene("sphere")
    huge = load_scene("sphere", {"support.direction": [0.0, 0.0, -1e200]})
    mesh = build_mesh(scene)
    assert np.array_equal(pinned_vertices(huge, mesh), pinned_vertices(scene, mesh))


def test_a_preset_that_shortens_the_step_is_held_to_the_settle_bound(refused: Callable[..., str]) -> None:
    """The bound on settle_time_s / dt_s is checked again with the step the preset chose."""
    text = (
        "[simulation]\ndt_s = 0.01\nsubsteps = 1\nallow_unstable_dt = true\n[goal]\nsettle_time_s = 10000.0\n"
    )
    refused(
        text,
        "[goal] settle_time_s = 10000.0",
        "allowed: <= 1000000 steps",
        overrides={"simulation.preset": "accurate"},
        build=True,
    )


def test_garbage_mesh_file_is_refused_by_the_mesh_layer(
    scene_file: Callable[..., Path], tmp_path: Path
) -> None:
    (tmp_path / "organ.stl").write_bytes(np.random.default_rng(1).bytes(500))
    scene = load_scene(scene_file('[mesh]\nfile = "organ.stl"\n'))
    with pytest.raises(MeshError, match=r"cannot read mesh file '.*organ\.stl': neither a binary STL"):
        build_scene(scene)
