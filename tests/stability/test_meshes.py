"""Near-degenerate and invalid meshes: slivers, near-duplicate vertices, very fine and very coarse meshes,
open and non-manifold surfaces, inverted normals.

Each ends honestly: a MeshError (or SceneError) at load naming the problem, a repair that the file asks
for (``fix_orientation``), or a model whose stable-step estimate keeps a run stable - and a step past
that estimate is flagged, never silently wrong.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from cavity_env.mesh import MeshError, build_topology, cap_vertices, validate_mesh
from cavity_env.physics import Model, stable_dt, top_mode
from cavity_env.scene import SceneError

from .conftest import built_sphere, probe_forces, simulate

SUBSTEPS = 10


def _icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.05)
    return np.asarray(sphere.vertices, dtype=np.float64), np.asarray(sphere.faces, dtype=np.int64)


def _split_edge(v: np.ndarray, f: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Split the first edge (a, b) of face 0 at ``a + t (b - a)``: its two faces become four, two of them
    slivers of aspect ~1/t; for tiny t the new vertex nearly duplicates ``a``."""
    a, b = int(f[0, 0]), int(f[0, 1])
    k = len(v)
    v = np.vstack([v, v[a] + t * (v[b] - v[a])])
    out = []
    for face in f:
        idx = [int(i) for i in face]
        for r in range(3):
            if (idx[r], idx[(r + 1) % 3]) in ((a, b), (b, a)):
                p, q, o = idx[r], idx[(r + 1) % 3], idx[(r + 2) % 3]
                out += [[p, k, o], [k, q, o]]
                break
        else:
            out.append(idx)
    return v, np.asarray(out, dtype=np.int64)


def _write(path: Path, v: np.ndarray, f: np.ndarray) -> str:
    trimesh.Trimesh(v, f, process=False).export(path)
    return str(path)


def _model(v: np.ndarray, f: np.ndarray, name: str) -> Model:
    """The paper's material on a validated mesh, base cap pinned, as the sphere scene has it."""
    mesh = validate_mesh(v, f, name=name)
    pinned = cap_vertices(mesh, (0.0, 0.0, -1.0), 0.15)
    return Model.from_topology(build_topology(mesh, 0.1, pinned=pinned))


def _stable_then_flagged(model: Model) -> None:
    """At 0.9 x its estimate each explicit scheme runs a probe episode stable; at 3 x it is flagged."""
    forces = probe_forces(model, np.random.default_rng(0), 0.5, 20)
    mode = top_mode(model)
    for name in ("semi_implicit_euler", "rk4"):
        estimate = stable_dt(model, name, mode)
        assert simulate(model, forces, 0.9 * estimate, SUBSTEPS, name).kind == "stable", name
        assert simulate(model, forces, 3.0 * estimate, SUBSTEPS, name).kind == "flagged", name


def test_sliver_triangles_keep_an_honest_estimate() -> None:
    """Slivers of aspect 1e2 pass validation (their area is far above the degenerate limit); the model's
    estimate keeps a probe episode stable, and 3 x the estimate is flagged."""
    v, f = _split_edge(*_icosphere(), 1e-2)
    _stable_then_flagged(_model(v, f, "sliver 1e-2"))


@pytest.mark.parametrize("t", [1e-4, 1e-9])
def test_near_degenerate_edges_trip_the_strain_guard(t: float) -> None:
    """Slivers of aspect 1e4, and a vertex 1e-9 of an edge from its neighbour (a near-duplicate), still
    pass validation. Their edges are so short that an ordinary push stretches them past the guard's
    relative strain limit (20) while the shape barely moves: the run is flagged, from a finite, bounded
    last state - an honest outcome (never silently wrong), though a conservative one. 3 x the
    estimate is flagged too."""
    v, f = _split_edge(*_icosphere(), t)
    model = _model(v, f, f"near-degenerate t={t}")
    forces = probe_forces(model, np.random.default_rng(0), 0.5, 20)
    mode = top_mode(model)
    for name in ("semi_implicit_euler", "rk4"):
        estimate = stable_dt(model, name, mode)
        out = simulate(model, forces, 0.9 * estimate, SUBSTEPS, name)
        assert out.kind == "flagged" and out.why == "guard", name
        last = out.final.x[0]
        assert np.isfinite(last).all()
        assert np.abs(last - model.rest_positions).max() < 0.5 * model.bounding_radius
        assert simulate(model, forces, 3.0 * estimate, SUBSTEPS, name).kind == "flagged", name


def test_near_duplicate_vertex_in_a_file_is_refused(tmp_path: Path) -> None:
    """Loaded from a file, trimesh welds the near-duplicate vertex; the faces left repeating a vertex
    are refused with a MeshError naming them."""
    v, f = _split_edge(*_icosphere(), 1e-9)
    path = _write(tmp_path / "dup.obj", v, f)
    with pytest.raises(MeshError, match="degenerate faces"):
        built_sphere({"mesh.file": path})


def test_exactly_degenerate_face_is_refused() -> None:
    """A zero-area face (the split vertex exactly on its neighbour): refused, naming the face."""
    v, f = _split_edge(*_icosphere(), 0.0)
    with pytest.raises(MeshError, match="degenerate faces"):
        validate_mesh(v, f)


def test_very_coarse_mesh_runs() -> None:
    """A 12-vertex icosahedron: builds, and a probe episode at the scene's own step is stable."""
    built = built_sphere({"mesh.params.subdivisions": 0})
    sim = built.scene.simulation
    forces = probe_forces(built.model, np.random.default_rng(1), 0.5, 20)
    assert simulate(built.model, forces, sim.dt_s, sim.substeps, sim.integrator).kind == "stable"


def test_tetrahedron_is_the_smallest_closed_surface(tmp_path: Path) -> None:
    """Four vertices from a file: loads, and the run is stable at its estimate."""
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=np.float64) * 0.03
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], dtype=np.int64)
    built = built_sphere(
        {
            "mesh.file": _write(tmp_path / "tet.obj", v, f),
            "support.pin": "indices",
            "support.indices": [3],
            "simulation.preset": "balanced",
        }
    )
    sim = built.scene.simulation
    forces = probe_forces(built.model, np.random.default_rng(2), 0.5, 10)
    assert simulate(built.model, forces, sim.dt_s, sim.substeps, sim.integrator).kind == "stable"


def test_fine_meshes_refuse_the_coarse_step_and_run_a_preset() -> None:
    """Finer meshes have a shorter stable step: at 642 vertices the default 2 ms RK4 step is already
    past the estimate and refused at load, saying so; at 2562 vertices the "balanced" preset resolves
    a step for the mesh (about 6x shorter), and a control period at it is stable."""
    with pytest.raises(SceneError, match="stable-step estimate"):
        built_sphere({"mesh.params.subdivisions": 3})
    built = built_sphere({"mesh.params.subdivisions": 4, "simulation.preset": "balanced"})
    sim = built.scene.simulation
    assert sim.dt_s <= built.stable_dt_s < 2e-3 / 4
    assert sim.dt_s * sim.substeps == pytest.approx(0.02)
    forces = probe_forces(built.model, np.random.default_rng(3), 0.5, 1)
    assert simulate(built.model, forces, sim.dt_s, sim.substeps, sim.integrator).kind == "stable"


def test_open_mesh_is_refused(tmp_path: Path) -> None:
    """A sphere with one face missing is not watertight: MeshError at load, through the scene."""
    v, f = _icosphere()
    with pytest.raises(MeshError, match="not watertight"):
        built_sphere({"mesh.file": _write(tmp_path / "open.obj", v, f[1:])})


def test_non_manifold_edge_is_refused() -> None:
    """A fin on a tetrahedron's edge: that edge has three faces, a MeshError naming it."""
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1], [2, 2, -2]], dtype=np.float64) * 0.03
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2], [0, 1, 4]], dtype=np.int64)
    with pytest.raises(MeshError, match="non-manifold"):
        validate_mesh(v, f)


def test_non_manifold_vertex_is_refused() -> None:
    """Two tetrahedra touching at one vertex: every edge has two faces, but the vertex is a pinch."""
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=np.float64) * 0.03
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], dtype=np.int64)
    v2 = np.vstack([v, 2 * v[0] - v[1:]])  # mirrored through vertex 0
    f2 = np.vstack([f, np.where(f == 0, 0, f + 3)[:, ::-1]])
    with pytest.raises(MeshError):
        validate_mesh(v2, f2)


def test_inverted_normals_are_refused_or_fixed(tmp_path: Path) -> None:
    """Every face wound inward: MeshError unless the scene sets fix_orientation, which restores the
    outward model - the same trajectory as the same file wound outward."""
    v, f = _icosphere()
    inward = _write(tmp_path / "inward.obj", v, f[:, ::-1])
    with pytest.raises(MeshError, match="inward normals"):
        built_sphere({"mesh.file": inward})
    fixed = built_sphere({"mesh.file": inward, "mesh.fix_orientation": True})
    reference = built_sphere({"mesh.file": _write(tmp_path / "outward.obj", v, f)})
    assert fixed.model.rest_volume == pytest.approx(reference.model.rest_volume, rel=1e-12)
    forces = probe_forces(reference.model, np.random.default_rng(4), 0.5, 5)
    sim = reference.scene.simulation
    a = simulate(fixed.model, forces, sim.dt_s, sim.substeps, sim.integrator)
    b = simulate(reference.model, forces, sim.dt_s, sim.substeps, sim.integrator)
    assert a.kind == b.kind == "stable"
    np.testing.assert_allclose(a.final.x, b.final.x, rtol=0, atol=1e-12)


def test_inconsistent_winding_is_refused_or_fixed() -> None:
    """A few faces flipped: MeshError naming the edges unless fix_orientation repairs them."""
    v, f = _icosphere()
    bad = f.copy()
    bad[:5] = bad[:5, ::-1]
    with pytest.raises(MeshError, match="inconsistent winding"):
        validate_mesh(v, bad)
    fixed = validate_mesh(v, bad, fix_orientation=True)
    np.testing.assert_array_equal(np.sort(fixed.faces, axis=1), np.sort(f, axis=1))
    assert fixed.volume > 0
