"""Force terms of the NumPy reference as physics: momentum balance, energy gradients, dissipation, limits.

Also the contract of the frozen :class:`Model` the terms read (validation, read-only arrays, precision).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cavity_env.physics import Model, Terms, step, total_force
from cavity_env.physics import diagnostics as dg
from cavity_env.physics import forces as fo
from tests.conftest import sphere_model

RADIUS = 0.05  # m, the conftest default


def perturbed(model: Model, rng: np.random.Generator, batch: int = 3, scale: float = 0.1) -> Any:
    """Rest positions plus Gaussian noise of ``scale`` bounding radii, and random velocities ~0.1 m/s."""
    shape = (batch, model.n_vertices, 3)
    x = model.rest_positions + scale * model.bounding_radius * rng.standard_normal(shape)
    v = 0.1 * rng.standard_normal(shape)
    return x, v


def fd_gradient(energy: Callable[[Model, np.ndarray], np.ndarray], model: Model, x: np.ndarray, h: float):
    """Central finite-difference gradient (N, 3) of ``energy`` at one configuration ``x`` (N, 3)."""
    n3 = x.size
    steps = h * np.eye(n3).reshape(n3, *x.shape)
    e_plus = energy(model, x[None] + steps)
    e_minus = energy(model, x[None] - steps)
    return ((e_plus - e_minus) / (2.0 * h)).reshape(x.shape)


def two_node_model(**params: Any) -> Model:
    """One edge between two unit-mass nodes 1 cm apart (no faces)."""
    return Model(
        rest_positions=np.array([[0.01, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        faces=np.zeros((0, 3), dtype=np.int64),
        edges=np.array([[0, 1]]),
        rest_length=np.array([0.01]),
        mass=np.ones(2),
        pinned=np.zeros(2, dtype=bool),
        **params,
    )


INTERNAL = Terms(surface_springs=True, shape_springs=False, node_damping=False, gravity=False, volume=True)


# --- momentum balance -------------------------------------------------------------------------------


@settings(derandomize=True, max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.01, 0.5), kd=st.floats(0.0, 1.0))
def test_internal_forces_sum_to_zero_and_exert_no_torque(seed: int, scale: float, kd: float) -> None:
    """Surface springs (eq. 2, with damping) and the volume term are internal: zero net force and torque."""
    model = sphere_model(1, kd=kd, bulk_modulus_pa=2e4, target_volume_ratio=1.3, terms=INTERNAL)
    x, v = perturbed(model, np.random.default_rng(seed), scale=scale)
    for name in ("surface_springs", "volume"):
        f = fo.TERMS[name](model, x, v)
        scale_f = np.abs(f).sum(axis=(1, 2))
        assert np.all(scale_f > 0.0), name
        np.testing.assert_array_less(np.abs(f.sum(axis=1)).max(axis=1), 1e-13 * scale_f)
        torque = np.cross(x, f).sum(axis=1)
        np.testing.assert_array_less(np.abs(torque).max(axis=1), 1e-13 * scale_f * model.bounding_radius)


def test_edge_spring_pair_is_antisymmetric_and_central(rng: np.random.Generator) -> None:
    """On one edge, g2 = -g1 and g1 = -[ks (|dx| - r) + kd dv.u] u (eq. 2), pulling in when stretched."""
    model = two_node_model(ks=30.0, kd=0.7, terms=Terms(shape_springs=False, node_damping=False))
    for _ in range(20):
        x = model.rest_positions + 0.01 * rng.standard_normal((1, 2, 3))
        v = rng.standard_normal((1, 2, 3))
        g = fo.surface_spring_force(model, x, v)[0]
        np.testing.assert_array_equal(g[1], -g[0])
        dx, dv = x[0, 0] - x[0, 1], v[0, 0] - v[0, 1]
        length = np.linalg.norm(dx)
        u = dx / length
        expected = -(30.0 * (length - 0.01) + 0.7 * dv @ u) * u
        np.testing.assert_allclose(g[0], expected, rtol=1e-13, atol=1e-15)
        elastic = fo.surface_spring_force(model, x, np.zeros_like(v))[0, 0]
        assert np.sign(elastic @ dx) == -np.sign(length - 0.01)


def test_node_damping_is_external_drag_on_the_net_force(rng: np.random.Generator) -> None:
    """Node damping (eq. 1) is drag against the fixed frame: it adds exactly -gamma sum v to the net force."""
    model = sphere_model(1, gamma=0.3, terms=Terms(shape_springs=False, volume=True))
    x, v = perturbed(model, rng)
    np.testing.assert_array_equal(fo.node_damping_force(model, x, v), -0.3 * v)
    net = total_force(model, x, v).sum(axis=1)
    np.testing.assert_allclose(net, -0.3 * v.sum(axis=1), rtol=1e-10, atol=1e-14)


def test_shape_springs_are_anchored_with_elastic_part_minus_ks_dx(rng: np.random.Generator) -> None:
    """Eq. 3 with k'd = 0 is exactly -k's (x - x0); under a translation d its net force is -N k's d, not 0."""
    model = sphere_model(1, ks_shape=7.0, kd_shape=0.0)
    x, v = perturbed(model, rng)
    f = fo.shape_spring_force(model, x, v)
    np.testing.assert_allclose(f, -7.0 * (x - model.rest_positions), rtol=1e-15, atol=0.0)
    d = np.array([0.003, -0.001, 0.002])
    net = fo.shape_spring_force(model, (model.rest_positions + d)[None], v[:1]).sum(axis=1)[0]
    np.testing.assert_allclose(net, -model.n_vertices * 7.0 * d, rtol=1e-12)


def test_gravity_is_m_g_at_every_vertex(rng: np.random.Generator) -> None:
    """Gravity is m_i g on every vertex whatever the state: net force M g."""
    g = (0.5, -1.0, -9.81)
    model = sphere_model(1, gravity=g, terms=Terms(gravity=True))
    x, v = perturbed(model, rng)
    f = fo.gravity_force(model, x, v)
    np.testing.assert_allclose(f, np.broadcast_to(model.mass[:, None] * np.array(g), x.shape), rtol=1e-15)
    np.testing.assert_allclose(f.sum(axis=1), np.tile(model.mass.sum() * np.array(g), (3, 1)), rtol=1e-12)


# --- the rest state is an exact equilibrium ------------------------------------------------------------

REST_TERMS = ["surface_springs", "shape_springs", "node_damping", "volume"]


@pytest.mark.parametrize("subdivisions", [1, 2, 3])
@pytest.mark.parametrize("name", REST_TERMS)
def test_every_term_is_exactly_zero_at_rest(name: str, subdivisions: int) -> None:
    """At the rest shape with v = 0 each internal/elastic term is exactly 0 N, not merely round-off."""
    model = sphere_model(subdivisions, kd_shape=0.3, bulk_modulus_pa=1e4)
    state = model.state(2)
    np.testing.assert_array_equal(fo.TERMS[name](model, state.x, state.v), 0.0)


@pytest.mark.parametrize("name", list(fo.TERMS))
def test_each_env_force_is_bit_identical_whatever_the_batch(name: str, rng: np.random.Generator) -> None:
    """A term's force on env b does not depend on which or how many other envs share the batch."""
    model = sphere_model(2, kd_shape=0.3, bulk_modulus_pa=1e4, target_volume_ratio=1.1)
    x, v = perturbed(model, rng, batch=16)
    full = fo.TERMS[name](model, x, v)
    for b, size in ((0, 1), (0, 2), (3, 1), (5, 4)):
        part = fo.TERMS[name](model, x[b : b + size].copy(), v[b : b + size].copy())
        np.testing.assert_array_equal(part, full[b : b + size])


# --- conservative terms: force = -grad energy ---------------------------------------------------------

CONSERVATIVE = [
    ("surface_springs", dg.spring_energy, {"ks": 50.0}),
    ("shape_springs", dg.shape_spring_energy, {"ks_shape": 5.0}),
    ("gravity", dg.gravity_energy, {"gravity": (0.3, -0.2, -9.81)}),
    ("volume", dg.volume_energy, {"bulk_modulus_pa": 2e4, "target_volume_ratio": 1.2}),
]


@pytest.mark.parametrize(("name", "energy", "params"), CONSERVATIVE, ids=[c[0] for c in CONSERVATIVE])
def test_conservative_force_is_minus_energy_gradient(
    name: str, energy: Callable[..., np.ndarray], params: dict[str, Any], rng: np.random.Generator
) -> None:
    """Each conservative term equals minus the central finite-difference gradient of its energy."""
    model = sphere_model(1, **params)
    x, _ = perturbed(model, rng, batch=1, scale=0.15)
    force = fo.TERMS[name](model, x, np.zeros_like(x))[0]
    grad = fd_gradient(energy, model, x[0], h=1e-7)
    assert np.linalg.norm(force) > 0.0
    assert np.linalg.norm(force + grad) <= 1e-6 * np.linalg.norm(force)


def test_total_conservative_force_is_minus_grad_potential_energy(rng: np.random.Generator) -> None:
    """With every term on and v = 0, the total force is -grad potential_energy (no term left out)."""
    terms = Terms(surface_springs=True, shape_springs=True, node_damping=True, gravity=True, volume=True)
    model = sphere_model(1, kd=0.2, kd_shape=0.3, bulk_modulus_pa=1e4, target_volume_ratio=0.8, terms=terms)
    x, _ = perturbed(model, rng, batch=1, scale=0.15)
    force = total_force(model, x, np.zeros_like(x))[0]
    grad = fd_gradient(dg.potential_energy, model, x[0], h=1e-7)
    assert np.linalg.norm(force + grad) <= 1e-6 * np.linalg.norm(force)


# --- damping dissipates -------------------------------------------------------------------------------


def damping_part(term: Callable[..., np.ndarray], model: Model, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The velocity-dependent part of a force term at fixed positions."""
    return term(model, x, v) - term(model, x, np.zeros_like(v))


def test_eq2_damping_power_is_minus_kd_sum_of_squared_rates(rng: np.random.Generator) -> None:
    """Eq. 2 damping dissipates: v . F = -kd sum_e (dv_e . u_e)^2 <= 0 for random velocities."""
    model = sphere_model(1, kd=0.4)
    x, v = perturbed(model, rng, batch=8)
    power = np.einsum("bnk,bnk->b", v, damping_part(fo.surface_spring_force, model, x, v))
    dx = x[:, model.edges[:, 0]] - x[:, model.edges[:, 1]]
    u = dx / np.linalg.norm(dx, axis=2, keepdims=True)
    rate = np.einsum("bek,bek->be", v[:, model.edges[:, 0]] - v[:, model.edges[:, 1]], u)
    assert np.all(power < 0.0)
    np.testing.assert_allclose(power, -0.4 * (rate**2).sum(axis=1), rtol=1e-10)


def test_eq3_damping_power_is_minus_kd_shape_sum_of_squared_rates(rng: np.random.Generator) -> None:
    """Eq. 3 damping dissipates: v . F = -k'd sum_i (v_i . u_i)^2 <= 0 for random velocities."""
    model = sphere_model(1, kd_shape=0.6)
    x, v = perturbed(model, rng, batch=8)
    power = np.einsum("bnk,bnk->b", v, damping_part(fo.shape_spring_force, model, x, v))
    dx = x - model.rest_positions
    u = dx / np.linalg.norm(dx, axis=2, keepdims=True)
    assert np.all(power < 0.0)
    np.testing.assert_allclose(power, -0.6 * (np.einsum("bnk,bnk->bn", v, u) ** 2).sum(axis=1), rtol=1e-10)


def test_node_damping_power_is_minus_gamma_v_squared(rng: np.random.Generator) -> None:
    """Node damping dissipates: v . F = -gamma |v|^2 < 0."""
    model = sphere_model(1, gamma=0.05)
    x, v = perturbed(model, rng, batch=8)
    power = np.einsum("bnk,bnk->b", v, fo.node_damping_force(model, x, v))
    np.testing.assert_allclose(power, -0.05 * np.einsum("bnk,bnk->b", v, v), rtol=1e-14)


# --- eq. 3 at its singular point ----------------------------------------------------------------------


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_eq3_damping_convention_at_and_near_dx_zero(dtype: str, rng: np.random.Generator) -> None:
    """Eq. 3 is finite without warnings at dx = 0 and underflowing dx; damping drops inside the eps ball."""
    ks, kd = 5.0, 0.5
    model = sphere_model(1, ks_shape=ks, kd_shape=kd, dtype=dtype)
    ball = fo.SHAPE_DAMPING_EPS * model.bounding_radius
    tiny = 1e-300 if dtype == "float64" else 1e-30  # |dx|^2 underflows to 0
    out = 4.0 if dtype == "float64" else 1e3  # float32 cannot resolve 4 balls on a 5 cm coordinate
    offsets = np.zeros((model.n_vertices, 3))
    offsets[1] = [tiny, 0.0, 0.0]
    offsets[2] = [tiny, -tiny, tiny]
    offsets[3] = [0.5 * ball, 0.0, 0.0]  # inside the ball
    offsets[4] = [0.0, 0.0, -out * ball]  # outside the ball
    offsets[5] = [0.3 * RADIUS, 0.0, 0.0]  # far outside
    x = (model.rest_positions.astype(np.float64) + offsets).astype(dtype)[None]
    dx = (x - model.rest_positions)[0].astype(np.float64)
    v = rng.standard_normal((1, model.n_vertices, 3)).astype(dtype)
    with warnings.catch_warnings(), np.errstate(divide="raise", invalid="raise", over="raise"):
        warnings.simplefilter("error")
        f = fo.shape_spring_force(model, x, v)[0].astype(np.float64)
    assert np.all(np.isfinite(f))
    rtol = 1e-12 if dtype == "float64" else 1e-5
    inside = [i for i in range(model.n_vertices) if np.linalg.norm(dx[i]) <= ball]
    assert {0, 1, 2, 3} <= set(inside)
    np.testing.assert_array_equal(f[0], 0.0)
    np.testing.assert_allclose(f[inside], -ks * dx[inside], rtol=rtol, atol=0.0)
    for i in (4, 5):
        u = dx[i] / np.linalg.norm(dx[i])
        expected = -ks * dx[i] - kd * (v[0, i].astype(np.float64) @ u) * u
        np.testing.assert_allclose(f[i], expected, rtol=rtol, atol=1e-6 * kd * ball)
    elastic = fo.shape_spring_force(model, x, np.zeros_like(v))[0].astype(np.float64)
    np.testing.assert_allclose(elastic, -ks * dx, rtol=rtol, atol=0.0)


# --- the model contract -------------------------------------------------------------------------------


def sphere_arrays(**overrides: Any) -> dict[str, Any]:
    """The array fields of the conftest sphere model, some replaced."""
    base = sphere_model(1)
    fields = {
        "rest_positions": base.rest_positions,
        "faces": base.faces,
        "edges": base.edges,
        "rest_length": base.rest_length,
        "mass": base.mass,
        "pinned": base.pinned,
    }
    fields.update(overrides)
    return fields


BASE = sphere_model(1)
BAD_MODELS = [
    ("ks", {}, {"ks": -1.0}),
    ("kd", {}, {"kd": math.nan}),
    ("ks_shape", {}, {"ks_shape": math.inf}),
    ("kd_shape", {}, {"kd_shape": -0.1}),
    ("gamma", {}, {"gamma": math.nan}),
    ("bulk_modulus_pa", {}, {"bulk_modulus_pa": -5.0}),
    ("target_volume_ratio", {}, {"target_volume_ratio": 0.0}),
    ("dtype", {}, {"dtype": "float16"}),
    ("mass", {"mass": np.where(np.arange(BASE.n_vertices) == 3, np.nan, BASE.mass)}, {}),
    ("mass", {"mass": -BASE.mass}, {}),
    ("mass", {"mass": BASE.mass[:-1]}, {}),
    ("rest_positions", {"rest_positions": BASE.rest_positions[:, :2]}, {}),
    ("pinned", {"pinned": np.zeros(BASE.n_vertices + 1, dtype=bool)}, {}),
    ("rest_length", {"rest_length": BASE.rest_length[:-1]}, {}),
    ("edges", {"edges": np.hstack([BASE.edges, BASE.edges[:, :1]])}, {}),
    ("faces", {"faces": np.hstack([BASE.faces, BASE.faces[:, :1]])}, {}),
]


@pytest.mark.parametrize(
    ("field", "arrays", "params"), BAD_MODELS, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD_MODELS)]
)
def test_invalid_model_raises_naming_the_field(
    field: str, arrays: dict[str, Any], params: dict[str, Any]
) -> None:
    """An invalid field (negative constant, NaN mass, wrong shape, unknown dtype) raises naming that field."""
    with pytest.raises(ValueError, match=rf"Model\.{field}\b"):
        Model(**sphere_arrays(**arrays), **params)


def test_model_arrays_are_read_only_copies() -> None:
    """Model arrays are frozen copies: writing raises, and editing the source arrays changes nothing."""
    source = sphere_arrays(rest_positions=BASE.rest_positions.copy(), mass=BASE.mass.copy())
    model = Model(**source)
    for name in ("rest_positions", "faces", "edges", "rest_length", "mass", "pinned", "inv_mass"):
        array = getattr(model, name)
        with pytest.raises(ValueError, match="read-only"):
            array[0] = array[0]
    source["rest_positions"][0] = 1.0
    source["mass"][0] = 1.0
    np.testing.assert_array_equal(model.rest_positions, BASE.rest_positions)
    np.testing.assert_array_equal(model.mass, BASE.mass)


def test_float32_model_keeps_float32_everywhere(rng: np.random.Generator) -> None:
    """A float32 model gives float32 state, forces and stepped state."""
    terms = Terms(gravity=True, volume=True)
    model = sphere_model(1, dtype="float32", kd_shape=0.1, bulk_modulus_pa=1e3, terms=terms)
    state = model.state(2)
    assert state.x.dtype == np.float32 and state.v.dtype == np.float32
    x, v = (a.astype(np.float32) for a in perturbed(model, rng, batch=2))
    for name in model.terms.names():
        assert fo.TERMS[name](model, x, v).dtype == np.float32, name
    assert total_force(model, x, v).dtype == np.float32
    state.x[:] = x
    out = step(model, state, dt=1e-4, substeps=3, integrator="rk4", backend="numpy")
    assert out.x.dtype == np.float32 and out.v.dtype == np.float32
