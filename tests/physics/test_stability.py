"""Stability as physics: the divergence guard, the top mode against finite differences, stable steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cavity_env.physics import GuardLimits, Model, State, Terms, stable_dt, step, top_mode, unstable_mask
from cavity_env.physics import diagnostics as dg
from cavity_env.physics import forces as fo
from tests.conftest import sphere_model

EXPLICIT = ("explicit_euler", "semi_implicit_euler", "rk4")


def deformed(model: Model, rng: np.random.Generator, batch: int = 4, scale: float = 0.1) -> State:
    """A normally deformed batch: ``scale`` bounding radii of noise, velocities ~1 m/s."""
    shape = (batch, model.n_vertices, 3)
    x = model.rest_positions + scale * model.bounding_radius * rng.standard_normal(shape)
    return State(x=x, v=rng.standard_normal(shape))


# --- the divergence guard ------------------------------------------------------------------------------


def test_guard_flags_only_the_env_with_non_finite_state(rng: np.random.Generator) -> None:
    """NaN or inf in x or v flags exactly that environment of the batch."""
    model = sphere_model(1)
    state = deformed(model, rng, batch=6)
    state.x[1, 7, 2] = np.nan
    state.v[3, 0, 0] = np.inf
    state.x[4, 11, 1] = -np.inf
    state.v[5, 41, 2] = np.nan
    mask = unstable_mask(model, state.x, state.v)
    assert mask.dtype == np.bool_ and mask.shape == (6,)
    np.testing.assert_array_equal(mask, [False, True, False, True, True, True])


def test_guard_flags_blown_up_strain_alone(rng: np.random.Generator) -> None:
    """One vertex pulled 30 edge lengths out (strain > 20, displacement < 100 R) is flagged."""
    model = sphere_model(1)
    state = deformed(model, rng, batch=2, scale=0.01)
    state.x[1, 5] += 30.0 * model.rest_length.max() * np.array([0.0, 0.0, 1.0])
    displacement = np.linalg.norm(state.x[1] - model.rest_positions, axis=1).max() / model.bounding_radius
    assert displacement < GuardLimits().max_displacement
    np.testing.assert_array_equal(unstable_mask(model, state.x, state.v), [False, True])


def test_guard_flags_blown_up_displacement_alone(rng: np.random.Generator) -> None:
    """A rigid translation by 200 R (no strain at all) is flagged; 50 R is not."""
    model = sphere_model(1)
    x = np.stack(
        [model.rest_positions + d * model.bounding_radius * np.array([1.0, 0.0, 0.0]) for d in (50, 200)]
    )
    np.testing.assert_array_equal(unstable_mask(model, x, np.zeros_like(x)), [False, True])


def test_guard_leaves_normal_deformed_states_alone(rng: np.random.Generator) -> None:
    """Dents, squashes, rigid rotations and fast velocities are not divergence."""
    model = sphere_model(2)
    state = deformed(model, rng, batch=3, scale=0.1)
    state.x[1] = model.rest_positions * np.array([1.0, 1.0, 0.3])  # squashed to 30 % height
    state.x[2] = model.rest_positions * np.array([-1.0, -1.0, 1.0])  # turned by 180 degrees about z
    state.v *= 100.0
    np.testing.assert_array_equal(unstable_mask(model, state.x, state.v), False)


def test_guard_never_modifies_its_inputs(rng: np.random.Generator) -> None:
    """The guard reads x and v only: read-only inputs work and keep their NaNs and values."""
    model = sphere_model(1)
    state = deformed(model, rng, batch=3)
    state.x[0, 3] = np.nan
    state.v[2, 1] = np.inf
    x0, v0 = state.x.copy(), state.v.copy()
    state.x.setflags(write=False)
    state.v.setflags(write=False)
    unstable_mask(model, state.x, state.v)
    np.testing.assert_array_equal(state.x, x0)
    np.testing.assert_array_equal(state.v, v0)


# --- the top mode against finite differences -----------------------------------------------------------


def fd_matrices(model: Model, h: float = 1e-7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass-weighted stiffness and damping -dF/dx, -dF/dv at rest by central differences, free dofs only."""
    free = np.repeat(~model.pinned, 3)
    n3 = 3 * model.n_vertices
    steps = h * np.eye(n3)[free].reshape(-1, model.n_vertices, 3)
    rest = model.rest_positions[None]
    zero = np.zeros_like(steps)
    k = -(fo.total_force(model, rest + steps, zero) - fo.total_force(model, rest - steps, zero)) / (2 * h)
    c = -(
        fo.total_force(model, rest + 0 * steps, steps) - fo.total_force(model, rest + 0 * steps, -steps)
    ) / (2 * h)
    k, c = (m.reshape(len(steps), n3)[:, free].T for m in (k, c))
    inv_sqrt_m = 1.0 / np.sqrt(np.repeat(model.mass, 3)[free])
    scale = inv_sqrt_m[:, None] * inv_sqrt_m[None, :]
    return 0.5 * (k + k.T) * scale, 0.5 * (c + c.T) * scale, np.abs(k - k.T).max() * scale.max()


CASES = {
    "default": {},
    "pinned": {"pinned": [0, 5, 11, 17]},
    "no-shape-springs": {"terms": Terms(shape_springs=False)},
    "stiff": {"ks": 400.0, "kd": 0.3, "ks_shape": 40.0, "gamma": 0.0},
}


@pytest.mark.parametrize("case", list(CASES))
def test_top_mode_matches_dense_finite_difference_eigenproblem(case: str) -> None:
    """omega_max and its damping rate equal those of the dense M^-1 K, M^-1 C from force differences."""
    model = sphere_model(1, **CASES[case])
    a, c, asymmetry = fd_matrices(model)
    assert asymmetry < 1e-6 * np.abs(a).max()  # conservative: the stiffness is symmetric
    vals, vecs = np.linalg.eigh(a)
    mode = top_mode(model)
    assert mode.omega == pytest.approx(math.sqrt(vals[-1]), rel=1e-6)
    top = vecs[:, vals > vals[-1] * (1 - 1e-6)]  # the top eigenvalue of a symmetric sphere is degenerate
    rates = np.linalg.eigvalsh(top.T @ c @ top)
    assert mode.damping_rate == pytest.approx(rates.mean(), rel=1e-6, abs=1e-9)
    assert rates.max() - rates.min() <= 1e-6 * max(rates.max(), 1.0)  # so the rate is well defined


def test_top_mode_damping_rate_closed_form() -> None:
    """Uniform mass: c = (kd / ks)(omega^2 - k's / m) + gamma / m (proportional damping on the top mode)."""
    ks, kd, ks_shape, gamma = 80.0, 0.2, 6.0, 0.03
    model = sphere_model(1, ks=ks, kd=kd, ks_shape=ks_shape, gamma=gamma)
    m = float(model.mass[0])
    mode = top_mode(model)
    assert mode.damping_rate == pytest.approx(kd / ks * (mode.omega**2 - ks_shape / m) + gamma / m, rel=1e-10)


def test_top_mode_with_volume_is_an_upper_bound(rng: np.random.Generator) -> None:
    """With the volume term the estimate bounds the true top frequency from above, within a factor 1.5."""
    model = sphere_model(1, bulk_modulus_pa=2e4, terms=Terms(volume=True))
    a, _, _ = fd_matrices(model)
    true_omega = math.sqrt(np.linalg.eigvalsh(a)[-1])
    plain = top_mode(model.replace(terms=Terms())).omega
    omega = top_mode(model).omega
    assert plain < true_omega <= omega * (1 + 1e-9) and omega < 1.5 * true_omega


# --- stable steps --------------------------------------------------------------------------------------

UNDAMPED = {"kd": 0.0, "gamma": 0.0, "kd_shape": 0.0}


def test_undamped_stable_steps_match_the_textbook_limits() -> None:
    """Undamped: semi-implicit Euler h = 2/omega, RK4 h = 2 sqrt(2)/omega, explicit Euler 0 (never stable)."""
    model = sphere_model(1, **UNDAMPED)
    omega = top_mode(model).omega
    assert stable_dt(model, "semi_implicit_euler") == pytest.approx(2.0 / omega, rel=1e-9)
    assert stable_dt(model, "rk4") == pytest.approx(2.0 * math.sqrt(2.0) / omega, rel=1e-9)
    assert stable_dt(model, "explicit_euler") == 0.0


def test_damped_explicit_euler_step_is_c_over_omega_squared() -> None:
    """Explicit Euler on a damped mode is stable exactly for h <= c / omega^2 (|1 + h lambda|^2 <= 1)."""
    model = sphere_model(1)
    mode = top_mode(model)
    assert stable_dt(model, "explicit_euler") == pytest.approx(mode.damping_rate / mode.omega**2, rel=1e-9)


@pytest.mark.parametrize("params", [{}, {"kd": 0.2, "gamma": 0.0}], ids=["default", "heavy-kd"])
def test_damped_semi_implicit_euler_step_closed_form(params: dict[str, float]) -> None:
    """Semi-implicit Euler on a damped mode is stable up to h^2 omega^2 + 2 h c = 4 (Jury condition)."""
    mode = top_mode(sphere_model(1, **params))
    c, omega = mode.damping_rate, mode.omega
    expected = (math.sqrt(c * c + 4.0 * omega * omega) - c) / omega**2
    assert stable_dt(sphere_model(1, **params), "semi_implicit_euler") == pytest.approx(expected, rel=1e-9)


def test_stable_step_ordering_with_light_damping() -> None:
    """With light damping RK4 allows the largest step, then semi-implicit Euler, then explicit Euler."""
    model = sphere_model(1, kd=0.01, gamma=0.005)
    assert top_mode(model).damping_ratio < 0.1
    h = {name: stable_dt(model, name) for name in EXPLICIT}
    assert h["rk4"] > h["semi_implicit_euler"] > h["explicit_euler"] > 0.0


DAMPING = {"undamped": UNDAMPED, "default": {}, "heavy-kd": {"kd": 0.2, "gamma": 0.0}}


@pytest.mark.parametrize("damping", list(DAMPING))
@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "rk4"])
def test_stable_dt_separates_bounded_from_growing_runs(
    integrator: str, damping: str, rng: np.random.Generator
) -> None:
    """A 1e-6 R perturbation stays bounded at 0.97 stable_dt and grows 1000x at 1.03 stable_dt."""
    model = sphere_model(1, **DAMPING[damping])
    h = stable_dt(model, integrator)
    x0 = model.rest_positions + 1e-6 * model.bounding_radius * rng.standard_normal((1, model.n_vertices, 3))
    start = float(dg.shape_error(model, x0)[0])
    peaks = {}
    for factor in (0.97, 1.03):
        state, peak = State(x=x0.copy(), v=np.zeros_like(x0)), start
        for _ in range(40):
            state = step(model, state, dt=factor * h, substeps=10, integrator=integrator, backend="numpy")
            peak = max(peak, float(dg.shape_error(model, state.x)[0]))
            if peak > 1e3 * start:
                break
        peaks[factor] = peak / start
    assert peaks[0.97] < 3.0
    assert peaks[1.03] > 1e3
