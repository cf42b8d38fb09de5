"""``[material]``: raw and per-unit constants, shape-matched anchors, regions, and their errors."""

from __future__ import annotations

from types import SimpleNamespace
from typing import cast

import numpy as np
import pytest

from cavity_env.envs.reach import CavityReachEnv
from cavity_env.mesh import SurfaceMesh
from cavity_env.mesh.surface import unique_edges
from cavity_env.physics import Control, Simulator, forces
from cavity_env.scene import SceneError, build_scene, load_scene
from cavity_env.scene.build import edge_membrane_weights, vertex_areas


def test_raw_constants_are_the_paper_model_exactly() -> None:
    """The default: scalars only, no factors, world anchors (what every pinned rollout runs)."""
    model = build_scene(load_scene("stomach")).model
    assert model.edge_scale is None and model.vertex_scale is None and model.anchor == "world"
    assert model.edge_ks == 40.0 and model.vertex_ks_shape == 4.0


def test_per_unit_constants_follow_edge_and_vertex_sizes() -> None:
    unit = {"material.constants": "per_unit", "simulation.allow_unstable_dt": True}  # constants only
    built = build_scene(load_scene("stomach", unit))
    model, mesh, mat = built.model, built.mesh, built.scene.material
    area = vertex_areas(mesh)
    assert area.max() / area.min() > 10  # this mesh's vertices differ a lot in size
    np.testing.assert_allclose(model.vertex_ks_shape, mat.ks_shape_per_area * area, rtol=1e-12)
    np.testing.assert_allclose(model.vertex_gamma, mat.gamma_per_area * area, rtol=1e-12)
    weight = edge_membrane_weights(mesh, mesh.edges, model.rest_length)
    np.testing.assert_allclose(model.edge_ks, mat.membrane_modulus_pa * mat.thickness_m * weight, rtol=1e-12)
    per_length = build_scene(load_scene("stomach", {**unit, "material.edge_law": "per_length"}))
    np.testing.assert_allclose(per_length.model.edge_ks, mat.ks_length_n / model.rest_length, rtol=1e-12)


def test_membrane_weight_of_an_equilateral_mesh_is_sqrt3_over_2() -> None:
    """The weight of a flat equilateral triangle pair is sqrt(3)/2, whatever the edge length."""
    for size in (1.0, 0.01):
        h = np.sqrt(3) / 2 * size
        v = np.array([[0, 0, 0], [size, 0, 0], [size / 2, h, 0], [size / 2, -h, 0]], dtype=float)
        faces = np.array([[0, 1, 2], [1, 0, 3]])
        mesh = cast(SurfaceMesh, SimpleNamespace(vertices=v, faces=faces, n_vertices=4))
        edges = unique_edges(faces)
        lengths = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
        w = edge_membrane_weights(mesh, edges, lengths)
        shared = np.flatnonzero((edges[:, 0] == 0) & (edges[:, 1] == 1))[0]
        assert w[shared] == pytest.approx(np.sqrt(3) / 2, rel=1e-12)  # two triangles
        assert np.delete(w, shared) == pytest.approx(np.sqrt(3) / 4, rel=1e-12)  # boundary: one


def test_regions_select_by_ball_cone_and_indices() -> None:
    base = {
        "material.regions.a.ks_shape_scale": 3.0,
        "material.regions.a.ks_scale": 5.0,
        "simulation.dt_s": 5e-4,
    }
    for select in (
        {"material.regions.a.select": "ball", "material.regions.a.center_m": [0.0, 0.0, 0.05]},
        {"material.regions.a.select": "cone", "material.regions.a.direction": [0.0, 0.0, 2.0]},
        {"material.regions.a.select": "indices", "material.regions.a.indices": [0, 3]},
    ):
        built = build_scene(load_scene("sphere", {**base, **select}))
        model = built.model
        inside = model.vertex_scale[:, 0] == 3.0
        assert 0 < inside.sum() < model.n_vertices
        assert np.all(model.vertex_scale[~inside, 0] == 1.0) and np.all(model.vertex_scale[:, 1:] == 1.0)
        both = inside[model.edges].all(axis=1)
        assert np.all(model.edge_scale[both, 0] == 5.0) and np.all(model.edge_scale[both, 1] == 1.0)
        if select["material.regions.a.select"] == "indices":
            assert set(np.flatnonzero(inside)) == {0, 3}


@pytest.mark.parametrize(
    ("overrides", "parts"),
    [
        ({"material.regions.a.ks_scal": 2.0}, ("[material.regions.a]", "ks_scal", "did you mean ks_scale?")),
        ({"material.regions.a.ks_scale": -1.0}, ("[material.regions.a] ks_scale = -1.0", ">= 0")),
        ({"material.regions.a.select": "box"}, ("[material.regions.a] select = 'box'", "'ball'")),
        (
            {"material.regions.a.center_m": [1.0, 1.0, 1.0]},
            ("[material.regions.a]", "selects no vertex"),
        ),
        (
            {"material.regions.a.select": "indices", "material.regions.a.indices": [9999]},
            ("9999", "out of range"),
        ),
        (
            {"material.regions.a.select": "cone", "material.regions.a.direction": [0.0, 0.0, 0.0]},
            ("direction",),
        ),
        ({"material.regions.a": 3}, ("[material.regions.a] must be a table",)),
        ({"material.anchor": "body"}, ("[material] anchor = 'body'", "'shape_matched'")),
        ({"material.constants": "si"}, ("[material] constants = 'si'", "'per_unit'")),
    ],
)
def test_bad_material_keys_are_refused_naming_them(
    overrides: dict[str, object], parts: tuple[str, ...]
) -> None:
    with pytest.raises(SceneError) as info:
        build_scene(load_scene("sphere", overrides))
    for part in parts:
        assert part in str(info.value)


def test_shape_matched_scene_loads_and_moves_freely() -> None:
    built = build_scene(load_scene("sphere", {"material.anchor": "shape_matched", "support.pin": "none"}))
    model = built.model
    x = model.rest_positions[None] + np.array([0.01, 0.0, 0.0])  # the scene moved 1 cm as a whole
    f = forces.total_force(model, x, np.zeros_like(x))
    assert np.max(np.abs(f)) <= 1e-12 * model.ks_shape * model.bounding_radius
    world = model.replace(anchor="world")
    assert np.abs(forces.total_force(world, x, np.zeros_like(x)).sum(axis=1)).max() > 0.5


def test_inclusion_scene_is_stiffer_where_its_patch_is() -> None:
    """The same push on the inclusion's centre dents stomach_inclusion less than the stomach."""
    dents = {}
    for name in ("stomach", "stomach_inclusion"):
        built = build_scene(load_scene(name))
        model = built.model
        site = int(np.argmin(np.linalg.norm(model.rest_positions - [0.0109, -0.0112, -0.0148], axis=1)))
        push = np.zeros((1, model.n_vertices, 3))
        push[0, site, 1] = 0.2
        sim = Simulator(
            model, dt_s=built.scene.simulation.dt_s, substeps=round(1.0 / built.scene.simulation.dt_s)
        )
        state = sim.advance(model.state(), Control(push))
        dents[name] = float(state.x[0, site, 1] - model.rest_positions[site, 1])
    assert dents["stomach_inclusion"] < 0.3 * dents["stomach"]


def test_inclusion_scene_runs_in_the_reach_env() -> None:
    env = CavityReachEnv("stomach_inclusion")
    obs, _ = env.reset(seed=0)
    plain = CavityReachEnv("stomach")
    plain_obs, _ = plain.reset(seed=0)
    assert obs.keys() == plain_obs.keys() and env.observation_space == plain.observation_space
    for _ in range(3):
        _, reward, _, _, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not info["unstable"]


def test_organ_on_table_rests_on_it_and_runs_in_the_reach_env() -> None:
    """stomach_on_table: nothing pinned, gravity, shape-matched anchors, a table with friction. Left
    alone it settles onto the table (the table carries its weight) and stays there; the env runs."""
    built = build_scene(load_scene("stomach_on_table"))
    model, sim = built.model, built.scene.simulation
    assert model.anchor == "shape_matched" and not model.pinned.any() and model.planes is not None
    run = Simulator(model, dt_s=sim.dt_s, substeps=round(1.0 / sim.dt_s))
    state = run.advance(model.state())
    assert np.abs(state.v).max() < 1e-3  # at rest on the table
    table_y = float(model.planes.point_m[0, 1])
    assert 0.0 < float(state.x[0, :, 1].max()) - table_y < built.scene.contact.max_penetration_m
    x = state.x + np.array([0.02, 0.0, 0.01])  # slid along the table: the anchors do not mind
    moved = forces.shape_spring_force(model, x, np.zeros_like(x))
    np.testing.assert_allclose(moved, forces.shape_spring_force(model, state.x, state.v), atol=1e-12)
    env = CavityReachEnv("stomach_on_table")
    env.reset(seed=0)
    for _ in range(3):
        _, reward, _, _, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not info["unstable"]


def _linear_dents(constants: str, load: str) -> list[float]:
    """The linear dent of press_sphere's top-cap press on 162, 642 and 2562 vertices, m."""
    from benchmarks.material.cli import press_load
    from cavity_env.experiments.press_release import press_setup
    from cavity_env.physics.jacobians import linear_static_response

    dents = []
    for level in (2, 3, 4):
        overrides = {"mesh.params.subdivisions": level, "material.constants": constants}
        built = build_scene(load_scene("press_sphere", {**overrides, "simulation.allow_unstable_dt": True}))
        setup = press_setup(built, backend="numpy")
        u = linear_static_response(built.model, press_load(built, setup, load))
        dents.append(float(np.mean(u[setup.patch] @ setup.direction)))
    return dents


def test_per_unit_material_is_mesh_independent_under_a_fixed_small_pressure() -> None:
    """Linear regime: a fixed pressure on the top cap dents 162, 642 and 2562 vertices alike (measured
    0.8 %); the paper's raw constants make the finest mesh nearly ten times stiffer."""
    per_unit = _linear_dents("per_unit", "pressure")
    assert max(per_unit) / min(per_unit) - 1 < 0.02
    raw = _linear_dents("raw", "pressure")
    assert raw[0] / raw[2] > 5
