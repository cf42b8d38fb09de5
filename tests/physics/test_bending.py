"""The bending term (discrete-shells hinges) as physics: a conservative force that rigid motions and
the rest shape never feel, action = reaction, its rest stiffness, energy kept by RK4, and a material
that with it keeps its dent under a held press whatever the mesh."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.physics import Control, Simulator, Terms
from cavity_env.physics.diagnostics import bending_energy, total_energy
from cavity_env.physics.forces import bending_force, total_force
from cavity_env.physics.hinges import dihedral_angles
from cavity_env.physics.jacobians import bending_stiffness, force_jacobians
from cavity_env.physics.stable_step import stable_dt
from cavity_env.scene import build_scene, load_scene
from tests.conftest import sphere_model

ONLY_BENDING = Terms(surface_springs=False, shape_springs=False, node_damping=False, bending=True)


def _jittered(model: object, rng: np.random.Generator, size: float = 0.1) -> np.ndarray:
    x = model.rest_positions  # type: ignore[attr-defined]
    return (x + size * model.bounding_radius * rng.standard_normal(x.shape))[None]  # type: ignore[attr-defined]


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_hinges_are_the_interior_edges_with_their_two_faces() -> None:
    model = sphere_model(1)
    h = model.hinges
    assert h.shape == (model.n_edges, 4)  # closed: every edge is a hinge
    faces = {tuple(np.roll(f, -int(np.argmin(f)))) for f in model.faces.tolist()}

    def has(a: int, b: int, c: int) -> bool:
        f = [a, b, c]
        return tuple(np.roll(f, -int(np.argmin(f)))) in faces

    assert all(has(i, j, k) and has(j, i, o) for i, j, k, o in h.tolist())
    assert {tuple(sorted(e)) for e in h[:, :2].tolist()} == {tuple(e) for e in np.sort(model.edges).tolist()}


def test_bending_force_is_minus_the_gradient_of_its_energy(rng: np.random.Generator) -> None:
    model = sphere_model(1, terms=ONLY_BENDING, bending_rigidity=1e-3)
    x = _jittered(model, rng)
    f = bending_force(model, x, np.zeros_like(x))
    h = 1e-7
    fd = np.zeros_like(x)
    for i in range(model.n_vertices):
        for c in range(3):
            step = np.zeros_like(x)
            step[0, i, c] = h
            fd[0, i, c] = -(bending_energy(model, x + step) - bending_energy(model, x - step))[0] / (2 * h)
    assert np.abs(f - fd).max() < 1e-6 * np.abs(fd).max()
    assert np.abs(fd).max() > 0.0


def test_bending_is_internal_and_blind_to_rigid_motion(rng: np.random.Generator) -> None:
    """Zero net force and torque at any state; zero force at rest and after any rigid motion of it."""
    model = sphere_model(1, terms=ONLY_BENDING, bending_rigidity=1e-3)
    x = _jittered(model, rng)
    f = bending_force(model, x, np.zeros_like(x))[0]
    scale = np.abs(f).max() * model.bounding_radius
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).max()
    assert np.abs(np.cross(x[0], f).sum(axis=0)).max() < 1e-12 * scale
    rest = model.rest_positions[None]
    assert np.all(bending_force(model, rest, np.zeros_like(rest)) == 0.0)
    moved = rest @ _rotation(rng).T + np.array([0.3, -0.1, 0.2])
    assert np.abs(bending_force(model, moved, np.zeros_like(moved))).max() < 1e-12 * np.abs(f).max()
    angle, _ = dihedral_angles(moved, model.hinges)
    np.testing.assert_allclose(angle[0], model.hinge_rest[0], atol=1e-12)


def test_rest_stiffness_is_the_forces_jacobian_at_rest() -> None:
    model = sphere_model(1, terms=ONLY_BENDING, bending_rigidity=1e-3)
    rest = model.rest_positions[None].astype(np.float64)
    n3, h = 3 * model.n_vertices, 1e-7
    fd = np.zeros((n3, n3))
    for col in range(n3):
        step = np.zeros(n3)
        step[col] = h
        step = step.reshape(rest.shape)
        zero = np.zeros_like(rest)
        diff = bending_force(model, rest + step, zero) - bending_force(model, rest - step, zero)
        fd[:, col] = diff.reshape(-1) / (2 * h)
    k = bending_stiffness(model).toarray()
    assert np.abs(k - k.T).max() < 1e-12 * np.abs(k).max()
    assert np.abs(-k - fd).max() < 1e-6 * np.abs(k).max()
    assert np.linalg.eigvalsh(k).min() > -1e-12 * np.abs(k).max()  # positive semi-definite


def test_undamped_rk4_keeps_the_energy_with_bending(rng: np.random.Generator) -> None:
    terms = Terms(surface_springs=True, shape_springs=True, node_damping=False, bending=True)
    model = sphere_model(1, terms=terms, kd=0.0, bending_rigidity=2e-4)
    state = model.state()
    state.x[:] = _jittered(model, rng, 0.02)
    start = total_energy(model, state.x, state.v)[0]
    assert bending_energy(model, state.x)[0] > 0.05 * start  # a share worth checking
    dt = 0.02 * stable_dt(model, "rk4")  # RK4's own damping of the top mode stays below 1e-9 per step
    sim = Simulator(model, dt_s=dt, substeps=400, integrator="rk4")
    end = sim.advance(state, Control())
    drift = abs(total_energy(model, end.x, end.v)[0] - start) / start
    assert drift < 1e-6


def test_the_fast_kernel_refuses_the_bending_term() -> None:
    model = sphere_model(1, terms=Terms(bending=True), bending_rigidity=1e-4)
    assert Simulator(model, dt_s=1e-4).backend == "numpy"  # auto
    with pytest.raises(ValueError, match="fast kernel has no bending term"):
        Simulator(model, dt_s=1e-4, backend="numba")
    from cavity_env.physics.kernels import Prepared

    with pytest.raises(ValueError, match="no bending term"):
        Prepared(model)
    with pytest.raises(ValueError, match="no exact Jacobian"):
        force_jacobians(model, model.rest_positions, np.zeros_like(model.rest_positions))


def test_the_stable_step_sees_the_bending_stiffness() -> None:
    plain = sphere_model(1, terms=Terms(bending=False))
    soft = plain.replace(terms=Terms(bending=True), bending_rigidity=1e-6)
    stiff = plain.replace(terms=Terms(bending=True), bending_rigidity=1.0)
    assert stable_dt(soft, "rk4") == pytest.approx(stable_dt(plain, "rk4"), rel=1e-3)
    assert stable_dt(stiff, "rk4") < 0.2 * stable_dt(plain, "rk4")


def test_a_scene_takes_the_plate_rigidity_of_its_wall() -> None:
    built = build_scene(load_scene("press_sphere", {"terms.bending": True, "material.thickness_m": 2e-3}))
    mat = built.scene.material
    assert built.model.bending_rigidity == pytest.approx(mat.membrane_modulus_pa * 8e-9 / (12 * (8 / 9)))
    given = build_scene(
        load_scene("press_sphere", {"terms.bending": True, "material.bending_rigidity_n_m": 1e-5})
    )
    assert given.model.bending_rigidity == 1e-5
    f = total_force(given.model, given.model.rest_positions[None], np.zeros((1, given.model.n_vertices, 3)))
    assert np.all(f == 0.0)  # the rest shape stays an exact equilibrium


def _held_dent(level: int, bending: bool) -> float:
    """Mean patch dent, m, of press_sphere (per-unit constants) under a fixed pressure of 0.5 N over the
    smooth top cap, held 3 s (to rest)."""
    from benchmarks.material.cli import press_load
    from cavity_env.experiments.press_release import press_setup

    overrides = {
        "mesh.params.subdivisions": level,
        "material.constants": "per_unit",
        "terms.bending": bending,
        "press.force_n": 0.5,
    }
    built = build_scene(load_scene("press_sphere", overrides))
    setup = press_setup(built)
    f = press_load(built, setup, "pressure")
    sim = Simulator(built.model, dt_s=setup.dt_s, substeps=round(3.0 / setup.dt_s))  # bending: NumPy
    state = sim.advance(built.model.state(), Control(f[None]))
    assert np.abs(state.v).max() < 1e-8  # m/s: at rest
    moved = state.x[0, setup.patch] - built.model.rest_positions[setup.patch]
    return float(np.mean(moved @ setup.direction))


@pytest.mark.slow
def test_with_bending_a_held_press_dents_a_coarse_and_a_fine_mesh_alike() -> None:
    """0.5 N over the top cap, held: without bending the 642-vertex sphere dents 37 % deeper than the
    162-vertex one (finer meshes fold more finely); with the wall's bending rigidity they agree to 2 %."""
    plain = [_held_dent(level, False) for level in (2, 3)]
    bent = [_held_dent(level, True) for level in (2, 3)]
    assert plain[1] / plain[0] - 1 > 0.25
    assert abs(bent[1] / bent[0] - 1) < 0.05


def test_the_torch_bending_force_is_the_references_and_differentiable(rng: np.random.Generator) -> None:
    """float64: equal to the NumPy reference to round-off; rest exact in both precisions; the force is
    linear in D, and autograd's derivative by D is F / D."""
    torch = pytest.importorskip("torch")
    from cavity_env.physics.torch_backend import TorchModel
    from cavity_env.physics.torch_backend.forces import bending_force as torch_bending

    model = sphere_model(2, terms=ONLY_BENDING, bending_rigidity=1e-3)
    x = np.concatenate([_jittered(model, rng) for _ in range(3)])
    want = bending_force(model, x, np.zeros_like(x))
    tm = TorchModel.from_model(model)
    got = torch_bending(tm, torch.tensor(x), torch.zeros(x.shape, dtype=torch.float64)).numpy()
    assert np.abs(got - want).max() < 1e-12 * np.abs(want).max()
    for dtype in ("float64", "float32"):
        t = TorchModel.from_model(model, dtype=dtype)
        rest = t.rest_positions[None].clone()
        assert torch.all(torch_bending(t, rest, torch.zeros_like(rest)) == 0)
    rigidity = torch.tensor(1e-3, dtype=torch.float64, requires_grad=True)
    weights = torch.tensor(rng.standard_normal(x.shape))
    force = torch_bending(tm.replace(bending_rigidity=rigidity), torch.tensor(x), torch.zeros(x.shape))
    (force * weights).sum().backward()
    assert rigidity.grad is not None
    by_rigidity = float((weights * torch.tensor(want)).sum()) / 1e-3
    assert float(rigidity.grad) == pytest.approx(by_rigidity, rel=1e-10)
    sim = Simulator(model, dt_s=1e-4, substeps=5, backend="torch")
    end = sim.advance(_state_at(model, x[:1]), Control())
    reference = Simulator(model, dt_s=1e-4, substeps=5, backend="numpy").advance(
        _state_at(model, x[:1]), Control()
    )
    assert np.abs(end.x - reference.x).max() < 1e-12 * model.bounding_radius


def _state_at(model: object, x: np.ndarray) -> object:
    state = model.state()  # type: ignore[attr-defined]
    state.x[:] = x
    return state
