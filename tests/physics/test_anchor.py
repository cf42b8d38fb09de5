"""Shape-matched anchors (Mueller et al. 2005): rigid-motion invariance, conservation, kernel = reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cavity_env.physics import Model, Terms, diagnostics, forces, kernels, simulator
from cavity_env.physics.kernels import _anchor
from tests.conftest import sphere_model

ELASTIC = Terms(surface_springs=True, shape_springs=True, node_damping=False, gravity=False, volume=False)


def _model(anchor: str = "shape_matched", scaled: bool = True, **params: object) -> Model:
    base = sphere_model(2, anchor=anchor, **params)  # type: ignore[arg-type]
    if not scaled:
        return base
    rng = np.random.default_rng(3)
    vertex_scale = rng.uniform(0.5, 2.0, (base.n_vertices, 3))
    edge_scale = rng.uniform(0.5, 2.0, (base.n_edges, 2))
    return base.replace(vertex_scale=vertex_scale, edge_scale=edge_scale)


def _rigid(model: Model, rng: np.random.Generator, batch: int = 4) -> np.ndarray:
    """The rest shape under ``batch`` random rotations (any angle) and translations up to 10 radii."""
    r = Rotation.random(batch, random_state=rng).as_matrix()
    t = 10.0 * model.bounding_radius * rng.uniform(-1, 1, (batch, 1, 3))
    return np.einsum("bkl,nl->bnk", r, model.rest_positions) + t


def _deformed(model: Model, rng: np.random.Generator, batch: int = 3) -> tuple[np.ndarray, np.ndarray]:
    x = _rigid(model, rng, batch) + 0.05 * model.bounding_radius * rng.standard_normal(
        (batch, model.n_vertices, 3)
    )
    return x, 0.1 * rng.standard_normal(x.shape)


@pytest.mark.parametrize("scaled", [False, True])
def test_no_anchor_force_under_any_rigid_motion(scaled: bool, rng) -> None:
    model = _model(scaled=scaled, kd_shape=0.3, terms=Terms(surface_springs=False, node_damping=False))
    x = _rigid(model, rng, batch=6)
    v = 0.5 * rng.standard_normal(x.shape)  # the eq. 3 damping is off inside the SHAPE_DAMPING_EPS ball
    scale = float(np.max(model.vertex_ks_shape)) * model.bounding_radius
    for f in (forces.total_force(model, x, v), kernels.forces(model, x, v)):
        assert np.max(np.abs(f)) <= 1e-12 * scale
    assert np.max(np.abs(forces.anchor_positions(model, x) - x)) <= 1e-12 * model.bounding_radius
    assert np.max(np.abs(diagnostics.shape_spring_energy(model, x))) <= 1e-20 * scale * model.bounding_radius
    # the paper's world anchors pull the moved shape back: the difference this test is about
    world = model.replace(anchor="world")
    assert np.max(np.abs(forces.total_force(world, x, v))) > 1e-3 * scale


def test_kernel_equals_reference(rng) -> None:
    for scaled in (False, True):
        model = _model(scaled=scaled, kd_shape=0.2, pinned=[0, 5], terms=Terms(volume=True, gravity=True))
        model = model.replace(bulk_modulus_pa=2e3)
        x, v = _deformed(model, rng)
        f_ext = 0.01 * rng.standard_normal(x.shape)
        expected = forces.total_force(model, x, v, f_ext)
        actual = kernels.forces(model, x, v, f_ext)
        assert np.max(np.abs(actual - expected)) <= 1e-12 * np.max(np.abs(expected))


def test_kernel_rotation_equals_svd_reference(rng) -> None:
    """Horn's quaternion (kernel) and Kabsch's SVD (reference): one rotation, reflections included."""
    m, vecs, out = np.empty((4, 4)), np.empty((4, 4)), np.empty((3, 3))
    worst = 0.0
    for k in range(500):
        a = rng.standard_normal((3, 3))
        if k % 2:
            a = Rotation.random(random_state=rng).as_matrix() @ np.diag(rng.uniform(0.1, 3.0, 3))
        _anchor.best_rotation(a, m, vecs, out)
        expected = forces.best_rotation(a[None])[0]
        assert np.linalg.det(out) == pytest.approx(1.0, abs=1e-12)
        worst = max(worst, float(np.max(np.abs(out - expected))))
    assert worst <= 1e-12


def test_internal_forces_sum_to_zero_with_zero_torque(rng) -> None:
    model = _model(terms=ELASTIC)
    x, v = _deformed(model, rng)
    for f in (forces.total_force(model, x, v), kernels.forces(model, x, v)):
        scale = np.max(np.abs(f))
        assert np.max(np.abs(f.sum(axis=1))) <= 1e-12 * scale * model.n_vertices
        c = x.mean(axis=1, keepdims=True)
        torque = np.cross(x - c, f).sum(axis=1)
        assert np.max(np.abs(torque)) <= 1e-12 * scale * model.bounding_radius * model.n_vertices


@pytest.mark.parametrize("scaled", [False, True])
def test_elastic_force_is_minus_the_energy_gradient(scaled: bool, rng) -> None:
    """The docstring's claim: with the fit weighted like the springs, -k (x - g) = -dE/dx exactly."""
    model = _model(scaled=scaled, terms=Terms(surface_springs=False, node_damping=False))
    x, _ = _deformed(model, rng, batch=1)
    f = forces.shape_spring_force(model, x, np.zeros_like(x))[0]
    h = 1e-6 * model.bounding_radius
    for i, k in [(0, 0), (5, 1), (17, 2), (40, 0), (100, 1)]:
        plus, minus = x.copy(), x.copy()
        plus[0, i, k] += h
        minus[0, i, k] -= h
        grad = (
            diagnostics.shape_spring_energy(model, plus) - diagnostics.shape_spring_energy(model, minus)
        ) / (2 * h)
        assert -grad[0] == pytest.approx(f[i, k], rel=1e-6, abs=1e-9 * np.max(np.abs(f)))


def test_energy_is_conserved_without_damping(rng) -> None:
    """Undamped RK4 from a deformed, spinning state: total energy drifts by < 1e-6 of its value."""
    model = _model(terms=ELASTIC, kd=0.0)
    x, _ = _deformed(model, rng, batch=1)
    spin = np.cross([0.0, 0.0, 20.0], x[0] - x[0].mean(axis=0))
    state = simulator.State(x=x.copy(), v=(spin + 0.05)[None].copy())
    e0 = float(diagnostics.total_energy(model, state.x, state.v)[0])
    for _ in range(10):
        state = simulator.step(model, state, None, 1e-4, substeps=100, integrator="rk4", backend="numba")
        e = float(diagnostics.total_energy(model, state.x, state.v)[0])
        assert abs(e - e0) <= 1e-6 * e0


def test_pushed_free_organ_moves_without_restoring_force() -> None:
    """No pins, no drag: a net push accelerates the organ as a whole; released, it coasts on (world
    anchors pull it back)."""
    model = _model(scaled=False, terms=ELASTIC)
    push = np.zeros((1, model.n_vertices, 3))
    push[0, :, 0] = 0.2 / model.n_vertices  # 0.2 N in x, spread evenly
    travelled = {}
    for anchor in ("shape_matched", "world"):
        m = model.replace(anchor=anchor)
        state = m.state(1)
        state = simulator.step(m, state, push, 1e-4, substeps=2000, integrator="rk4", backend="numba")
        state = simulator.step(m, state, None, 1e-4, substeps=3000, integrator="rk4", backend="numba")
        travelled[anchor] = float((state.x[0] - m.rest_positions).mean(axis=0)[0])
        if anchor == "shape_matched":
            mass = float(m.mass.sum())
            # momentum = F t exactly (internal forces only), position = F t^2 / 2M + F t / M * 0.3
            assert float(np.einsum("n,nk->k", m.mass, state.v[0])[0]) == pytest.approx(0.2 * 0.2, rel=1e-9)
            assert travelled[anchor] == pytest.approx(0.2 * 0.2**2 / (2 * mass) + 0.04 / mass * 0.3, rel=1e-6)
            assert float(diagnostics.shape_spring_energy(m, state.x)[0]) < 1e-6 * 0.2 * travelled[anchor]
    assert abs(travelled["world"]) < 0.1 * travelled["shape_matched"]


def test_press_and_release_recovers() -> None:
    """The paper's experiment with shape-matched anchors: base pinned, 1 N on the top cap for 2 s."""
    base = sphere_model(2, anchor="shape_matched")
    z = base.rest_positions[:, 2]
    model = base.replace(pinned=z < -0.7 * base.bounding_radius)
    top = z > 0.7 * model.bounding_radius
    push = np.zeros((1, model.n_vertices, 3))
    push[0, top, 2] = -1.0 / top.sum()
    state = simulator.step(
        model, model.state(1), push, 5e-4, substeps=4000, integrator="rk4", backend="numba"
    )
    pressed = float(diagnostics.shape_error(model, state.x)[0])
    assert pressed > 0.05
    state = simulator.step(model, state, None, 5e-4, substeps=4000, integrator="rk4", backend="numba")
    assert float(diagnostics.shape_error(model, state.x)[0]) < 1e-3 * pressed


def test_batch_equals_single_runs_bit_for_bit(rng) -> None:
    model = _model(kd_shape=0.1)
    x, v = _deformed(model, rng, batch=20)
    batch = simulator.State(x=x.copy(), v=v.copy())
    batch = simulator.step(model, batch, None, 2e-4, substeps=5, integrator="rk4", backend="numba")
    for b in (0, 7, 19):
        one = simulator.State(x=x[b : b + 1].copy(), v=v[b : b + 1].copy())
        one = simulator.step(model, one, None, 2e-4, substeps=5, integrator="rk4", backend="numba")
        assert np.array_equal(one.x[0], batch.x[b]) and np.array_equal(one.v[0], batch.v[b])


def test_kernel_equals_reference_on_an_inverted_shape(rng) -> None:
    """A mirrored shape (det A < 0): the kernel's Horn fallback and the reference's Kabsch agree."""
    model = _model(terms=Terms(surface_springs=False, node_damping=False))
    x = (model.rest_positions * np.array([1.0, 1.0, -1.0]))[None] + 0.01 * rng.standard_normal((2, 1, 3))
    x = x + 0.02 * model.bounding_radius * rng.standard_normal(x.shape)
    v = np.zeros_like(x)
    expected = forces.total_force(model, x, v)
    assert np.max(np.abs(kernels.forces(model, x, v) - expected)) <= 1e-12 * np.max(np.abs(expected))


def test_kernel_equals_reference_in_float32(rng) -> None:
    model = _model(kd_shape=0.2, dtype="float32")
    x, v = _deformed(model, rng)
    x, v = x.astype(np.float32), v.astype(np.float32)
    expected = forces.total_force(model, x, v).astype(np.float64)
    actual = kernels.forces(model, x, v).astype(np.float64)
    assert np.max(np.abs(actual - expected)) <= 1e-4 * np.max(np.abs(expected))
