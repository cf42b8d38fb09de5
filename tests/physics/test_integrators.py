"""Integrators: registry contract, convergence orders, energy behaviour, stiffness and stable steps."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from cavity_env.physics import (
    INTEGRATORS,
    Model,
    State,
    Terms,
    make_integrator,
    model_dynamics,
    stable_dt,
    top_mode,
    total_energy,
    unstable_mask,
)
from cavity_env.physics.adaptive import AdaptiveRK, StepLimitError
from cavity_env.physics.implicit import ImplicitEuler, SolverError
from cavity_env.physics.simulator import step
from tests.conftest import sphere_model

UNDAMPED = {"kd": 0.0, "kd_shape": 0.0, "gamma": 0.0}


def perturbed(model: Model, disp: float, vel: float, seed: int = 7, batch: int = 1) -> State:
    """Rest state plus random displacements (``disp`` bounding radii) and velocities (m/s)."""
    rng = np.random.default_rng(seed)
    shape = (batch, model.n_vertices, 3)
    x = model.rest_positions + disp * model.bounding_radius * rng.standard_normal(shape)
    v = vel * rng.standard_normal(shape)
    x[:, model.pinned] = model.rest_positions[model.pinned]
    v[:, model.pinned] = 0.0
    return State(x=x, v=v)


def run(model: Model, state: State, name: str, dt: float, n: int, **options: Any) -> State:
    """``n`` steps of ``dt`` with the NumPy reference."""
    return step(model, state, dt=dt, substeps=n, integrator=name, backend="numpy", options=options)


def energies(model: Model, state: State, name: str, dt: float, n: int, chunks: int) -> np.ndarray:
    """Total energy of environment 0 after each of ``chunks`` equal parts of ``n`` steps, (chunks,), J."""
    out = []
    for _ in range(chunks):
        state = run(model, state, name, dt, n // chunks)
        out.append(total_energy(model, state.x, state.v)[0])
    return np.array(out)


# --- registry -----------------------------------------------------------------------------------


def test_registry_describes_the_new_integrators() -> None:
    assert (INTEGRATORS["implicit_euler"].order, INTEGRATORS["implicit_euler"].explicit) == (1, False)
    assert (INTEGRATORS["adaptive_rk"].order, INTEGRATORS["adaptive_rk"].explicit) == (5, True)
    assert not INTEGRATORS["implicit_euler"].kernel and not INTEGRATORS["adaptive_rk"].kernel
    assert {"rtol", "atol", "max_steps"} <= set(INTEGRATORS["adaptive_rk"].options)


@pytest.mark.parametrize(
    ("name", "options", "message"),
    [
        ("leapfrog", {}, r"integrator 'leapfrog' is not one of \['adaptive_rk', "),
        ("rk4", {"rtol": 1e-6}, r"unknown option\(s\) \['rtol'\]; allowed: none"),
        ("implicit_euler", {"rtol": 1e-6}, r"unknown option\(s\) \['rtol'\]; allowed: \['symmetric'"),
        ("implicit_euler", {"solver": "lu"}, r"solver 'lu' is not one of"),
        ("implicit_euler", {"solver": "cg", "symmetric": False}, r"'cg' needs symmetric=True"),
        ("implicit_euler", {"tol": 0.0}, r"tol 0.0 must be in \(0, 1\)"),
        ("implicit_euler", {"on_failure": "ignore"}, r"on_failure 'ignore'"),
        ("adaptive_rk", {"rtol": -1.0}, r"rtol = -1.0 is out of range"),
        ("adaptive_rk", {"max_factor": 0.5}, r"max_factor = 0.5 is out of range"),
        ("adaptive_rk", {"max_steps": 0}, r"max_steps = 0 is out of range"),
    ],
)
def test_make_integrator_rejects_bad_names_and_options(
    name: str, options: dict[str, Any], message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        make_integrator(name, **options)


# --- convergence --------------------------------------------------------------------------------

T_CONV = 0.01  # s: a few periods of the top mode (about 19 ms) of the default sphere


@pytest.fixture(scope="module")
def conv_problem() -> tuple[Model, State, State]:
    """A damped 42-vertex sphere off rest (nonlinear springs), and RK4 at T/1280 as the reference."""
    model = sphere_model(1, pinned=[0])
    start = perturbed(model, 0.08, 0.05)
    return model, start, run(model, start, "rk4", T_CONV / 1280, 1280)


@pytest.mark.parametrize(
    ("name", "options", "order", "steps"),
    [
        ("explicit_euler", {}, 1, (80, 160, 320, 640)),
        ("semi_implicit_euler", {}, 1, (40, 80, 160, 320)),
        ("implicit_euler", {}, 1, (40, 80, 160)),
        ("implicit_euler", {"symmetric": False}, 1, (40, 80, 160)),
        ("rk4", {}, 4, (10, 20, 40, 80)),
    ],
    ids=["explicit_euler", "semi_implicit_euler", "implicit_euler", "implicit_euler-exact", "rk4"],
)
def test_convergence_order(
    conv_problem: tuple[Model, State, State],
    name: str,
    options: dict[str, Any],
    order: int,
    steps: tuple[int, ...],
) -> None:
    model, start, ref = conv_problem
    dts = T_CONV / np.array(steps)
    errors = [np.linalg.norm(run(model, start, name, T_CONV / k, k, **options).x - ref.x) for k in steps]
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert abs(slope - order) < 0.3, f"{name}: slope {slope:.2f}, errors {errors}"


def test_adaptive_error_tracks_the_tolerance(conv_problem: tuple[Model, State, State]) -> None:
    model, start, ref = conv_problem
    dyn = model_dynamics(model)
    errors, abs_errors, evaluations = [], [], []
    for rtol in (1e-4, 1e-6, 1e-8):
        integ = make_integrator("adaptive_rk", rtol=rtol, atol=1e-2 * rtol)
        assert isinstance(integ, AdaptiveRK)
        x, v = start.x, start.v
        for _ in range(4):  # exactly dt per call: four calls cover T
            x, v = integ(dyn, x, v, T_CONV / 4)
            s = integ.last_stats
            assert s.evaluations == 1 + 6 * (s.accepted + s.rejected)
        scale = 1e-2 * rtol + rtol * np.maximum(np.abs(x), np.abs(ref.x))
        errors.append(float(np.sqrt(np.mean(((x - ref.x) / scale) ** 2))))
        abs_errors.append(float(np.abs(x - ref.x).max()))
        evaluations.append(integ.total_stats.evaluations)
    # Within a small multiple of the tolerance at every level (about 0.03-0.2 measured), at rising cost.
    assert max(errors) < 3.0, errors
    assert abs_errors[0] > 10 * abs_errors[1] > 100 * abs_errors[2], abs_errors
    assert evaluations[0] < evaluations[1] < evaluations[2], evaluations


def test_adaptive_raises_when_the_step_budget_is_exhausted() -> None:
    model = sphere_model(1, ks=1e5)
    state = perturbed(model, 0.01, 0.0)
    integ = make_integrator("adaptive_rk", max_steps=5)
    assert isinstance(integ, AdaptiveRK)
    with pytest.raises(StepLimitError, match="5 internal steps did not cover dt"):
        integ(model_dynamics(model), state.x, state.v, 1e-2)
    assert integ.last_stats.accepted + integ.last_stats.rejected == 5


# --- energy -------------------------------------------------------------------------------------


def test_energy_bounded_without_damping_but_explicit_euler_gains() -> None:
    model = sphere_model(1, **UNDAMPED)
    start = perturbed(model, 0.02, 0.0)
    e0 = total_energy(model, start.x, start.v)[0]
    period = 2.0 * np.pi / top_mode(model).omega
    h_sym = 0.2 * stable_dt(model, "semi_implicit_euler")
    h_rk4 = 0.1 * stable_dt(model, "rk4")
    sym = energies(model, start, "semi_implicit_euler", h_sym, int(100 * period / h_sym), 20) / e0
    rk4 = energies(model, start, "rk4", h_rk4, int(100 * period / h_rk4), 20) / e0
    # Symplectic Euler: bounded oscillation, no trend; RK4: a slow, small numerical dissipation.
    assert np.abs(sym - 1.0).max() < 0.1 and abs(sym[10:].mean() - sym[:10].mean()) < 0.02, sym
    assert np.abs(rk4 - 1.0).max() < 0.02, rk4
    euler = energies(model, start, "explicit_euler", h_sym, int(20 * period / h_sym), 4) / e0
    assert euler[-1] > 10.0 and np.all(np.diff(euler) > 0.0), euler


# --- stiffness: implicit Euler ------------------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [{}, {"kd_shape": 0.5, "bulk_modulus_pa": 1e4, "terms": Terms(volume=True)}],
    ids=["springs", "springs+volume"],
)
def test_implicit_euler_stable_far_beyond_the_explicit_limit(params: dict[str, Any]) -> None:
    model = sphere_model(1, ks=1e5, pinned=[0, 1], **params)
    h = 50.0 * stable_dt(model, "rk4")
    start = perturbed(model, 0.03, 0.1, batch=2)
    e0 = total_energy(model, start.x, start.v)
    integ = make_integrator("implicit_euler")
    assert isinstance(integ, ImplicitEuler)
    dyn = model_dynamics(model)
    x, v, history = start.x, start.v, []
    for _ in range(30):
        x, v = integ(dyn, x, v, h)
        assert not unstable_mask(model, x, v).any()
        history.append(total_energy(model, x, v) / e0)
    e = np.array(history)
    assert e.max() <= 1.0 and np.all(e[-1] < 1e-3), e[:, 0]
    np.testing.assert_array_equal(x[:, model.pinned], start.x[:, model.pinned])  # the support holds
    with np.errstate(all="ignore"):
        explicit = run(model, start, "rk4", h, 5)
        assert unstable_mask(model, explicit.x, explicit.v).all()


def test_implicit_direct_and_cg_agree_with_the_volume_term() -> None:
    model = sphere_model(1, ks=1e3, kd_shape=0.5, bulk_modulus_pa=1e4, pinned=[4], terms=Terms(volume=True))
    start = perturbed(model, 0.03, 0.1, batch=2)
    h = 10.0 * stable_dt(model, "rk4")
    cg = run(model, start, "implicit_euler", h, 3, tol=1e-12)
    direct = run(model, start, "implicit_euler", h, 3, solver="direct")
    np.testing.assert_allclose(cg.x, direct.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cg.v, direct.v, rtol=0, atol=1e-9)


def test_implicit_solver_failure_raises_or_marks_the_env() -> None:
    model = sphere_model(1, ks=1e5)
    start = perturbed(model, 0.03, 0.1, batch=2)
    h = 50.0 * stable_dt(model, "rk4")
    with pytest.raises(SolverError, match="cg did not converge in 1 iterations"):
        run(model, start, "implicit_euler", h, 1, max_iter=1)
    integ = make_integrator("implicit_euler", max_iter=1, on_failure="nan")
    assert isinstance(integ, ImplicitEuler)
    x, v = integ(model_dynamics(model), start.x, start.v, h)
    assert integ.last_stats.failed == [True, True]
    assert unstable_mask(model, x, v).all()


def test_new_integrators_keep_float32() -> None:
    model = sphere_model(1, dtype="float32")
    start = perturbed(model, 0.02, 0.0)
    for name in ("implicit_euler", "adaptive_rk"):
        out = run(model, start, name, 1e-3, 2)
        assert out.x.dtype == np.float32 and out.v.dtype == np.float32 and np.all(np.isfinite(out.x))


# --- stable-step estimate -----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["rk4", "semi_implicit_euler"])
def test_stable_dt_estimate_separates_bounded_from_blown_up(name: str) -> None:
    # Lightly damped; measured on this model, the estimate is sharp to about 5 %: bounded at 0.95x,
    # diverging at 1.05x (rk4 grows 3000x in 0.5 s there, semi-implicit Euler overflows).
    model = sphere_model(1, kd=0.005, gamma=0.002, pinned=[0, 1])
    start = perturbed(model, 1e-3, 0.0)
    e0 = total_energy(model, start.x, start.v)[0]
    h = stable_dt(model, name)
    below = run(model, start, name, 0.8 * h, 200)
    assert not unstable_mask(model, below.x, below.v)[0]
    assert total_energy(model, below.x, below.v)[0] < 1.5 * e0
    with np.errstate(all="ignore"):
        above = run(model, start, name, 1.5 * h, 200)
        blown = (
            unstable_mask(model, above.x, above.v)[0] or total_energy(model, above.x, above.v)[0] > 1e6 * e0
        )
    assert blown
