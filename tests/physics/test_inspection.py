"""The one-pass state summary: the compiled pass equals the NumPy guard and diagnostics it replaces."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from cavity_env.physics import (
    GuardLimits,
    Model,
    inspect_state,
    kernels,
    shape_error,
    unstable_mask,
    volume_ratio,
)
from cavity_env.physics.guard import guard_measures
from tests.conftest import sphere_model

FIELDS = ("max_strain", "max_displacement", "shape_error", "volume_ratio")


def _states(model: Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Eight states: rest, mild and strong deformations, and each way a state can be diverged."""
    r = model.bounding_radius
    x = np.repeat(model.rest_positions[None].astype(np.float64), 8, axis=0)
    v = np.zeros_like(x)
    x[1] += 0.01 * r * rng.standard_normal(x[1].shape)
    x[2] += 0.3 * r * rng.standard_normal(x[2].shape)
    v[1:3] = rng.standard_normal(v[1:3].shape)
    x[3, 4] = np.nan  # non-finite position
    v[4, 2, 1] = np.inf  # non-finite velocity only
    x[5, 0] += 150.0 * r  # one vertex flung past max_displacement
    x[6] *= 25.0  # strain ~24 > 20 while displacements stay below 100 radii
    x[7] = -x[7]  # inside out: finite, negative volume, not flagged
    return x.astype(model.float_dtype), v.astype(model.float_dtype)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_compiled_summary_equals_the_numpy_reference(dtype: str, rng) -> None:
    model = sphere_model(2, dtype=dtype, pinned=[0])
    x, v = _states(model, rng)
    fast = inspect_state(model, x, v)
    ref = inspect_state(model, x, v, backend="numpy")
    np.testing.assert_array_equal(fast.unstable, [False, False, False, True, True, True, True, False])
    np.testing.assert_array_equal(fast.unstable, ref.unstable)
    np.testing.assert_array_equal(ref.unstable, unstable_mask(model, x, v))
    rel = 1e-13 if dtype == "float64" else 2e-6  # the reference sums in the model dtype, the pass in float64
    finite = [0, 1, 2, 4, 5, 6, 7]  # env 3's NaN position makes its measures NaN in both
    for name in FIELDS:
        actual, expected = getattr(fast, name), getattr(ref, name)
        np.testing.assert_allclose(actual[finite], expected[finite], rtol=rel, err_msg=name)
        assert np.isnan(getattr(fast, name)[3]) == np.isnan(getattr(ref, name)[3]), name
    np.testing.assert_allclose(ref.shape_error[finite], shape_error(model, x)[finite], rtol=1e-6)
    np.testing.assert_allclose(ref.volume_ratio[finite], volume_ratio(model, x)[finite], rtol=1e-6)
    assert fast.volume_ratio[7] < 0.0 and ref.volume_ratio[7] < 0.0


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_rest_state_inspection_is_exact(dtype: str) -> None:
    """At rest: shape error 0, strain 0 and a volume ratio of exactly 1 (the pass's own rest volume)."""
    model = sphere_model(2, dtype=dtype)
    rest = model.state(3)
    s = inspect_state(model, rest.x, rest.v)
    assert not s.unstable.any()
    np.testing.assert_array_equal(s.shape_error, 0.0)
    np.testing.assert_array_equal(s.max_displacement, 0.0)
    np.testing.assert_array_equal(s.volume_ratio, 1.0)
    assert np.all(s.max_strain < (1e-15 if dtype == "float64" else 1e-6))


def test_flags_follow_the_limits(rng) -> None:
    """Each measure is judged against its own limit, inclusive; tighter limits flag more."""
    model = sphere_model(2)
    x, v = _states(model, rng)
    s = inspect_state(model, x, v)
    limit = float(s.max_strain[2])
    at = inspect_state(model, x, v, GuardLimits(max_strain=limit))
    below = inspect_state(model, x, v, GuardLimits(max_strain=np.nextafter(limit, 0.0)))
    assert not at.unstable[2] and below.unstable[2]
    disp = float(s.max_displacement[1])
    assert inspect_state(model, x, v, GuardLimits(max_displacement=0.99 * disp)).unstable[1]


def test_an_env_summary_does_not_depend_on_its_batch(rng) -> None:
    """Serial and threaded passes, any batch size: each env's values are the same bits."""
    model = sphere_model(2)
    x = model.rest_positions + 0.05 * model.bounding_radius * rng.standard_normal((20, model.n_vertices, 3))
    v = rng.standard_normal(x.shape)
    whole = kernels.inspect(model, x, v)
    for b in (0, 7, 19):
        one = kernels.inspect(model, x[b : b + 1], v[b : b + 1])
        for name, value in whole.items():
            assert value[b] == one[name][0], name
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        serial = kernels.inspect(model, x, v)
    finally:
        numba.set_num_threads(threads)
    for name, value in whole.items():
        np.testing.assert_array_equal(value, serial[name])


def test_guard_measures_are_what_unstable_mask_judges(rng) -> None:
    model = sphere_model(1)
    x, v = _states(model, rng)
    m = guard_measures(model, x, v)
    assert set(m) == {"finite", "max_strain", "max_displacement"}
    finite = np.isfinite(x).all(axis=(1, 2)) & np.isfinite(v).all(axis=(1, 2))
    np.testing.assert_array_equal(m["finite"] == 1.0, finite)


def test_bad_arguments_are_refused() -> None:
    model = sphere_model(1)
    rest = model.state(1)
    with pytest.raises(ValueError, match="backend 'gpu' is not one of"):
        inspect_state(model, rest.x, rest.v, backend="gpu")
    with pytest.raises(ValueError, match=r"kernels: x must be C-contiguous float64 \(1, 42, 3\)"):
        kernels.inspect(model, rest.x[:, :5], rest.v)
