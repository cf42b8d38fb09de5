"""Behaviour over time: rest, shape recovery, the paper's failure mode, energy and momentum.

All runs use the NumPy reference (``backend="numpy"``) on the 42-vertex icosphere.
"""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.physics import Model, State, Terms, stable_dt, step
from cavity_env.physics import diagnostics as dg
from tests.conftest import sphere_model

EXPLICIT = ("explicit_euler", "semi_implicit_euler", "rk4")


def run(
    model: Model, state: State, dt: float, steps: int, every: int, integrator: str = "rk4"
) -> list[State]:
    """States after every ``every`` steps of ``dt`` s, ``steps`` steps in all (the start excluded)."""
    out = []
    for _ in range(steps // every):
        state = step(model, state, dt=dt, substeps=every, integrator=integrator, backend="numpy")
        out.append(state)
    return out


def dimple(model: Model) -> np.ndarray:
    """The rest shape with one degree-5 vertex reflected through the plane of its 1-ring, (1, N, 3).

    The ring vertices lie on the mirror plane, so every edge keeps its rest length: a second
    zero-energy configuration of the surface springs.
    """
    p = model.rest_positions
    apex = int(np.flatnonzero(np.bincount(model.edges.ravel()) == 5)[0])
    ring = np.setdiff1d(model.edges[(model.edges == apex).any(axis=1)], [apex])
    axis = p[apex] / np.linalg.norm(p[apex])
    heights = p[ring] @ axis
    assert np.ptp(heights) < 1e-15  # the ring is planar (five-fold symmetry)
    x = p.copy()
    x[apex] -= 2.0 * (p[apex] @ axis - heights.mean()) * axis
    return x[None]


def test_rest_is_exactly_still_for_every_explicit_integrator() -> None:
    """At rest with no external force every term is 0 and 1000 steps move nothing, bit for bit."""
    terms = Terms(surface_springs=True, shape_springs=True, node_damping=True, gravity=False, volume=True)
    model = sphere_model(1, kd=0.1, kd_shape=0.2, bulk_modulus_pa=1e4, terms=terms)
    rest = model.state(2)
    for integrator in EXPLICIT:
        out = step(model, rest, dt=1e-3, substeps=1000, integrator=integrator, backend="numpy")
        np.testing.assert_array_equal(out.x, rest.x, err_msg=integrator)
        np.testing.assert_array_equal(out.v, 0.0, err_msg=integrator)


def test_pushed_cap_recovers_with_shape_springs() -> None:
    """With shape-preserving springs a cap pushed 1 cm inward returns to rest (error < 1e-3 within 2 s)."""
    model = sphere_model(1)
    x = model.rest_positions.copy()
    cap = x[:, 2] > 0.6 * model.bounding_radius
    x[cap, 2] -= 0.01
    start = State(x=x[None], v=np.zeros((1, *x.shape)))
    assert cap.sum() >= 5 and dg.shape_error(model, start.x)[0] > 0.04
    dt, every = 2e-3, 10
    errors = np.array([dg.shape_error(model, s.x)[0] for s in run(model, start, dt, 1500, every)])
    above = np.flatnonzero(errors >= 1e-3)
    recovery_s = (above[-1] + 1) * every * dt if above.size else 0.0
    assert recovery_s < 2.0
    assert errors[-1] < 1e-5


def test_without_shape_springs_a_same_edge_length_dent_never_recovers() -> None:
    """Paper's failure mode: a dent with every edge at rest length stays without shape springs, not with."""
    base = sphere_model(1)
    x0 = dimple(base)
    dx = x0[0, base.edges[:, 0]] - x0[0, base.edges[:, 1]]
    assert np.abs(np.linalg.norm(dx, axis=1) - base.rest_length).max() < 1e-15
    kick = 1e-3 * np.random.default_rng(0).standard_normal(x0.shape)
    kick -= kick.mean(axis=1, keepdims=True)  # no net momentum: the cavity must not drift away
    initial = float(dg.shape_error(base, x0)[0])
    final = {}
    for shape_springs in (False, True):
        model = base.replace(terms=Terms(shape_springs=shape_springs))
        states = run(model, State(x=x0.copy(), v=kick.copy()), dt=2e-3, steps=1500, every=50)
        errors = [float(dg.shape_error(model, s.x)[0]) for s in states]
        final[shape_springs] = errors[-1]
        if not shape_springs:
            assert min(errors) > 0.9 * initial  # never on its way back
            assert (
                dg.spring_energy(model, states[-1].x)[0] < 1e-9
            )  # at a zero-energy rest: a true equilibrium
    assert initial > 0.04
    assert final[True] < 1e-4
    assert final[False] >= 10.0 * final[True]


def test_total_energy_decreases_monotonically_with_damping() -> None:
    """Damped and unforced, the total energy of a perturbed cavity never rises under RK4 at a small step."""
    terms = Terms(surface_springs=True, shape_springs=True, node_damping=True, gravity=True, volume=True)
    model = sphere_model(1, kd_shape=0.05, bulk_modulus_pa=2e3, terms=terms)
    rng = np.random.default_rng(3)
    x = model.rest_positions + 0.05 * model.bounding_radius * rng.standard_normal((2, model.n_vertices, 3))
    state = State(x=x, v=0.05 * rng.standard_normal(x.shape))
    energies = [dg.total_energy(model, state.x, state.v)]
    for s in run(model, state, dt=2e-4, steps=1200, every=4):
        energies.append(dg.total_energy(model, s.x, s.v))
    e = np.array(energies)
    assert np.all(np.diff(e, axis=0) <= 1e-12 * e[0])
    assert np.all(e[-1] < 0.8 * e[0])


@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "rk4"])
def test_internal_only_model_conserves_linear_momentum(integrator: str) -> None:
    """Springs and the volume term alone (no anchors, pins, gravity or drag) keep sum m v to round-off."""
    terms = Terms(surface_springs=True, shape_springs=False, node_damping=False, gravity=False, volume=True)
    model = sphere_model(1, kd=0.2, bulk_modulus_pa=5e3, target_volume_ratio=1.2, terms=terms)
    rng = np.random.default_rng(4)
    x = model.rest_positions + 0.05 * model.bounding_radius * rng.standard_normal((2, model.n_vertices, 3))
    v = 0.2 * rng.standard_normal(x.shape)
    state = State(x=x, v=v)
    p0 = dg.momentum(model, v)
    scale = np.einsum("n,bn->b", model.mass, np.linalg.norm(v, axis=2))[:, None]
    dt = 0.5 * stable_dt(model, integrator)
    states = run(model, state, dt=dt, steps=600, every=50, integrator=integrator)
    assert np.abs(states[-1].x - x).max() > 0.1 * model.bounding_radius  # it did move and deform
    for s in states:
        assert np.all(np.abs(dg.momentum(model, s.v) - p0) < 1e-13 * scale)


def test_semi_implicit_euler_conserves_angular_momentum_of_central_forces() -> None:
    """Central edge forces and a torque-free volume force: symplectic Euler keeps sum m x × v to round-off."""
    terms = Terms(surface_springs=True, shape_springs=False, node_damping=False, gravity=False, volume=True)
    model = sphere_model(1, kd=0.2, bulk_modulus_pa=5e3, target_volume_ratio=1.2, terms=terms)
    rng = np.random.default_rng(5)
    x = model.rest_positions + 0.05 * model.bounding_radius * rng.standard_normal((2, model.n_vertices, 3))
    v = 0.2 * rng.standard_normal(x.shape)

    def angular(s: State) -> np.ndarray:
        return np.einsum("n,bnk->bk", model.mass, np.cross(s.x, s.v))

    l0 = angular(State(x=x, v=v))
    scale = np.einsum("n,bn,bn->b", model.mass, np.linalg.norm(x, axis=2), np.linalg.norm(v, axis=2))[:, None]
    dt = 0.5 * stable_dt(model, "semi_implicit_euler")
    for s in run(model, State(x=x, v=v), dt=dt, steps=600, every=50, integrator="semi_implicit_euler"):
        assert np.all(np.abs(angular(s) - l0) < 1e-12 * scale)


def undamped_energies(integrator: str, fraction: float, steps: int) -> np.ndarray:
    """Total energy over E0 every 10 steps of an undamped perturbed cavity at ``fraction`` of stable_dt."""
    model = sphere_model(1, kd=0.0, gamma=0.0, kd_shape=0.0)
    rng = np.random.default_rng(6)
    x = model.rest_positions + 0.05 * model.bounding_radius * rng.standard_normal((1, model.n_vertices, 3))
    state = State(x=x, v=np.zeros_like(x))
    e0 = dg.total_energy(model, x, state.v)[0]
    dt = fraction * stable_dt(model, integrator)
    return np.array(
        [dg.total_energy(model, s.x, s.v)[0] / e0 for s in run(model, state, dt, steps, 10, integrator)]
    )


def test_undamped_semi_implicit_euler_energy_is_bounded_without_drift() -> None:
    """Undamped at half the stable step, symplectic Euler's energy oscillates boundedly and does not drift."""
    e = undamped_energies("semi_implicit_euler", 0.5, 4000)
    assert e.max() < 1.5 and e.min() > 0.5
    assert abs(e[-100:].mean() / e[:100].mean() - 1.0) < 0.01


def test_undamped_rk4_energy_never_rises_at_a_stable_step() -> None:
    """Undamped at half the stable step, RK4 (|R(i h omega)| < 1) only ever loses energy: bounded by E0."""
    e = undamped_energies("rk4", 0.5, 1000)
    assert np.all(e <= 1.0) and np.all(np.diff(e) <= 1e-12)
