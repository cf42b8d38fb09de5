"""The fast kernel equals the NumPy reference to round-off, and is deterministic batch for batch."""

from __future__ import annotations

import itertools

import numba
import numpy as np
import pytest

from cavity_env.physics import Model, State, Terms, forces, kernels, simulator
from tests.conftest import sphere_model

PINNED = [0, 7]
KERNEL_INTEGRATORS = ("explicit_euler", "semi_implicit_euler", "rk4")
TERM_NAMES = ("surface_springs", "shape_springs", "node_damping", "gravity", "volume")


def _model(terms: Terms | None = None, dtype: str = "float64", **params: float) -> Model:
    base = {"kd_shape": 0.02, "bulk_modulus_pa": 2e3, "target_volume_ratio": 1.1}
    terms = Terms() if terms is None else terms
    return sphere_model(1, pinned=PINNED, terms=terms, dtype=dtype, **{**base, **params})


def _state(model: Model, rng: np.random.Generator, batch: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Rest positions perturbed by ~2 % of the radius, velocities ~0.1 m/s, pinned vertices at rest."""
    r = model.bounding_radius
    x = model.rest_positions + 0.02 * r * rng.standard_normal((batch, model.n_vertices, 3))
    v = 0.1 * rng.standard_normal(x.shape)
    x[:, PINNED] = model.rest_positions[PINNED]
    v[:, PINNED] = 0.0
    return x.astype(model.dtype), v.astype(model.dtype)


def _assert_close(actual: np.ndarray, expected: np.ndarray, rel: float) -> None:
    """|actual - expected| <= rel * max|expected|: round-off relative to the array's scale."""
    scale = float(np.max(np.abs(expected)))
    err = float(np.max(np.abs(actual.astype(np.float64) - expected.astype(np.float64))))
    assert err <= rel * scale, f"max error {err:.3g} > {rel:g} * scale {scale:.3g}"


@pytest.mark.parametrize("on", list(itertools.product((False, True), repeat=len(TERM_NAMES))))
def test_force_equals_reference_for_every_term_combination(on: tuple[bool, ...], rng) -> None:
    model = _model(Terms(**dict(zip(TERM_NAMES, on, strict=True))))
    x, v = _state(model, rng)
    f_ext = 0.01 * rng.standard_normal(x.shape)
    for f in (None, f_ext):
        expected = forces.total_force(model, x, v, f)
        _assert_close(kernels.forces(model, x, v, f), expected, 1e-12)


def test_force_at_and_near_rest_with_shape_damping(rng) -> None:
    """dx = 0 (the undefined direction of eq. 3) and dx = 1e-300 (|dx|^2 underflows) stay finite."""
    model = _model(Terms(volume=True, gravity=True), kd_shape=0.5)
    x, v = _state(model, rng, batch=2)
    x[0, 1:5] = model.rest_positions[1:5]
    x[1, 3] = model.rest_positions[3]
    x[1, 3, 0] += 1e-300
    v[:, 1:5] = rng.standard_normal((2, 4, 3))
    expected = forces.total_force(model, x, v)
    actual = kernels.forces(model, x, v)
    assert np.all(np.isfinite(actual))
    _assert_close(actual, expected, 1e-12)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_force_is_exactly_zero_at_rest(dtype: str) -> None:
    """Rest is an exact equilibrium in both precisions (float32 lengths are those of its rounded shape)."""
    model = _model(Terms(gravity=False), dtype=dtype, kd_shape=0.5)
    state = model.state(2)
    assert np.array_equal(kernels.forces(model, state.x, state.v), np.zeros_like(state.x))
    assert np.array_equal(forces.total_force(model, state.x, state.v), np.zeros_like(state.x))
    # so no step, however long, moves it
    moved = simulator.step(model, state, None, 1.0, substeps=50, integrator="explicit_euler")
    assert np.array_equal(moved.x, state.x) and np.array_equal(moved.v, state.v)


def test_float32_rest_lengths_keep_a_prestress() -> None:
    """Given lengths that differ from the mesh's keep that difference when the model is rounded."""
    model = _model()
    stretched = model.replace(rest_length=1.01 * model.rest_length)
    low = stretched.replace(dtype="float32")
    np.testing.assert_allclose(low.rest_length, 1.01 * model.rest_length, rtol=2e-7)
    plain = model.replace(dtype="float32")
    x = plain.rest_positions
    d = x[plain.edges[:, 0]] - x[plain.edges[:, 1]]
    length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    assert np.array_equal(plain.rest_length, length)
    assert not np.array_equal(plain.rest_length, model.rest_length.astype(np.float32))  # not a plain cast


def _step(model: Model, x, v, f, integrator: str, backend: str, substeps: int = 20) -> State:
    return simulator.step(
        model, State(x, v), f, 2e-4, substeps=substeps, integrator=integrator, backend=backend
    )


@pytest.mark.parametrize("integrator", KERNEL_INTEGRATORS)
def test_advance_equals_numpy_reference(integrator: str, rng) -> None:
    model = _model(Terms(gravity=True, volume=True))
    x, v = _state(model, rng)
    f = 0.01 * rng.standard_normal(x.shape)
    fast = _step(model, x, v, f, integrator, "numba")
    ref = _step(model, x, v, f, integrator, "numpy")
    _assert_close(fast.x, ref.x, 1e-13)
    _assert_close(fast.v, ref.v, 1e-12)


@pytest.mark.parametrize("integrator", KERNEL_INTEGRATORS)
def test_float32_runs_in_float32_and_agrees_with_float64(integrator: str, rng) -> None:
    m64 = _model(Terms(gravity=True))
    m32 = _model(Terms(gravity=True), dtype="float32")
    x, v = _state(m64, rng, batch=1)
    fast32 = _step(m32, x.astype(np.float32), v.astype(np.float32), None, integrator, "numba")
    fast64 = _step(m64, x, v, None, integrator, "numba")
    ref32 = _step(m32, x.astype(np.float32), v.astype(np.float32), None, integrator, "numpy")
    assert fast32.x.dtype == np.float32 and fast32.v.dtype == np.float32
    # float32 round-off, amplified a little over 20 steps (eps = 1.2e-7)
    _assert_close(fast32.x, fast64.x, 1e-6)
    _assert_close(fast32.v, fast64.v, 1e-5)
    _assert_close(fast32.x, ref32.x, 1e-6)
    _assert_close(fast32.v, ref32.v, 1e-5)


@pytest.mark.parametrize("integrator", KERNEL_INTEGRATORS)
def test_batch_equals_single_runs_bit_for_bit(integrator: str, rng) -> None:
    """Bit-identical, not merely close: environments never share arithmetic, both layouts run the same
    IEEE operations in the same order, and without fast-math LLVM may not fuse or reorder them
    differently in the vectorised (lanes) and the scalar code. Batch 5 takes the scalar layout, the
    others the lanes layout, the last with more chunks than threads and a padded chunk."""
    model = _model(Terms(gravity=True, volume=True))
    threads = numba.get_num_threads()
    batches = (5, kernels.MIN_LANES * threads + 3, 2 * kernels.MAX_LANES * threads + 5)
    assert [kernels.layout(model, b)[0] for b in batches] == ["scalar", "lanes", "lanes"]
    x, v = _state(model, rng, batch=batches[-1])
    f = 0.01 * rng.standard_normal(x.shape)
    for batch in batches:
        out = _step(model, x[:batch], v[:batch], f[:batch], integrator, "numba")
        for b in (0, 1, 2, batch - 2, batch - 1):
            single = _step(model, x[b : b + 1], v[b : b + 1], f[b : b + 1], integrator, "numba")
            assert out.x[b].tobytes() == single.x[0].tobytes()
            assert out.v[b].tobytes() == single.v[0].tobytes()


def test_same_inputs_give_identical_outputs(rng) -> None:
    model = _model(Terms(gravity=True, volume=True))
    x, v = _state(model, rng, batch=4)
    first, second = (_step(model, x, v, None, "rk4", "numba") for _ in range(2))
    assert first.x.tobytes() == second.x.tobytes() and first.v.tobytes() == second.v.tobytes()


@pytest.mark.parametrize("integrator", KERNEL_INTEGRATORS)
def test_pinned_vertices_do_not_move(integrator: str, rng) -> None:
    model = _model(Terms(gravity=True, volume=True))
    x, v = _state(model, rng)
    out = _step(model, x, v, rng.standard_normal(x.shape), integrator, "numba")
    assert np.array_equal(out.x[:, PINNED], x[:, PINNED])
    assert np.array_equal(out.v[:, PINNED], np.zeros_like(v[:, PINNED]))


def test_flush_to_zero_stays_inside_the_kernel(rng) -> None:
    """FTZ/DAZ apply only while the kernel runs: NumPy keeps gradual underflow afterwards."""
    model = _model()
    x, v = _state(model, rng, batch=1)
    v *= 1e-300  # the velocities decay into denormals within a few steps
    kernels.advance(model, x, v, None, 1e-3, 50, "rk4", flush_denormals=True)
    assert np.all(np.isfinite(v))
    tiny = np.array([1e-300]) / np.array([1e10])
    assert tiny[0] != 0.0  # 1e-310 is a denormal, still representable


def test_flush_to_zero_changes_only_denormals(rng) -> None:
    model = _model()
    x, v = _state(model, rng, batch=1)
    v *= 1e-305
    x2, v2 = x.copy(), v.copy()
    kernels.advance(model, x, v, None, 1e-3, 20, "rk4", flush_denormals=True)
    kernels.advance(model, x2, v2, None, 1e-3, 20, "rk4", flush_denormals=False)
    assert np.max(np.abs(v - v2)) < np.finfo(np.float64).tiny
    _assert_close(x, x2, 1e-15)


def test_advance_rejects_bad_arguments(rng) -> None:
    model = _model()
    x, v = _state(model, rng, batch=1)
    with pytest.raises(ValueError, match="no kernel"):
        kernels.advance(model, x, v, None, 1e-3, 1, "implicit_euler")
    with pytest.raises(ValueError, match="float64"):
        kernels.advance(model, x.astype(np.float32), v, None, 1e-3, 1, "rk4")
    with pytest.raises(ValueError, match="C-contiguous"):
        kernels.advance(model, np.asfortranarray(x), v, None, 1e-3, 1, "rk4")
