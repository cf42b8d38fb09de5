"""Force Jacobians against central finite differences of forces.total_force, and their structure."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.physics import Model, Terms
from cavity_env.physics.forces import SHAPE_DAMPING_EPS, total_force
from cavity_env.physics.jacobians import Jacobians, force_jacobians, linear_static_response
from tests.conftest import sphere_model

ONLY = {
    "surface_springs": Terms(surface_springs=True, shape_springs=False, node_damping=False),
    "shape_springs": Terms(surface_springs=False, shape_springs=True, node_damping=False),
    "node_damping": Terms(surface_springs=False, shape_springs=False, node_damping=True),
    "gravity": Terms(surface_springs=False, shape_springs=False, node_damping=False, gravity=True),
    "volume": Terms(surface_springs=False, shape_springs=False, node_damping=False, volume=True),
    "all": Terms(surface_springs=True, shape_springs=True, node_damping=True, gravity=True, volume=True),
}
PARAMS = {"kd": 0.3, "kd_shape": 0.2, "gamma": 0.05, "bulk_modulus_pa": 5e3, "target_volume_ratio": 1.1}


def random_state(model: Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A state a few percent of the radius off rest (springs stretched and compressed), (N, 3) each."""
    n = model.n_vertices
    x = model.rest_positions + 0.05 * model.bounding_radius * rng.standard_normal((n, 3))
    return x, 0.1 * rng.standard_normal((n, 3))


def finite_difference(model: Model, x: np.ndarray, v: np.ndarray, wrt: str, h: float) -> np.ndarray:
    """Central differences of total_force, (3N, 3N): every column at once as one batch."""
    n3 = x.size
    step = (h * np.eye(n3)).reshape(n3, -1, 3)
    xs, vs = np.broadcast_to(x, step.shape), np.broadcast_to(v, step.shape)
    if wrt == "x":
        plus, minus = total_force(model, xs + step, vs), total_force(model, xs - step, vs)
    else:
        plus, minus = total_force(model, xs, vs + step), total_force(model, xs, vs - step)
    return ((plus - minus) / (2.0 * h)).reshape(n3, n3).T


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Frobenius relative error, with an absolute floor for identically zero Jacobians."""
    return float(np.linalg.norm(a - b)) / max(float(np.linalg.norm(b)), 1e-12)


@pytest.mark.parametrize("which", sorted(ONLY))
def test_jacobians_match_finite_differences(which: str, rng: np.random.Generator) -> None:
    model = sphere_model(1, pinned=[0, 5], terms=ONLY[which], **PARAMS)
    for _ in range(2):
        x, v = random_state(model, rng)
        jac = force_jacobians(model, x, v)
        assert rel_err(jac.dense_dfdx(), finite_difference(model, x, v, "x", 1e-7)) < 1e-6
        assert rel_err(jac.dfdv.toarray(), finite_difference(model, x, v, "v", 1e-7)) < 1e-6
        y = rng.standard_normal(x.size)
        np.testing.assert_allclose(jac.matvec_x(y), jac.dense_dfdx() @ y, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(jac.matvec_v(y), jac.dfdv @ y, rtol=1e-12, atol=1e-12)


def test_volume_low_rank_is_separate_and_sparse_stays_sparse(rng: np.random.Generator) -> None:
    model = sphere_model(1, terms=ONLY["all"], **PARAMS)
    x, v = random_state(model, rng)
    jac = force_jacobians(model, x, v)
    assert jac.low_rank is not None
    n = model.n_vertices
    # Diagonal blocks plus two blocks per edge: the dense volume coupling is not in the matrix.
    assert jac.dfdx.nnz == 9 * (n + 2 * model.n_edges)
    assert force_jacobians(model.replace(terms=ONLY["surface_springs"]), x, v).low_rank is None


def test_shape_damping_inside_eps_ball_has_zero_derivative(rng: np.random.Generator) -> None:
    model = sphere_model(1, terms=ONLY["shape_springs"], kd_shape=0.2)
    x, v = random_state(model, rng)
    at_rest = [3, 7]
    x[at_rest] = model.rest_positions[at_rest]
    x[7] += 0.5 * SHAPE_DAMPING_EPS * model.bounding_radius  # inside the ball, not exactly at rest
    jac = force_jacobians(model, x, v)
    dense_x, dense_v = jac.dense_dfdx(), jac.dfdv.toarray()
    assert np.all(np.isfinite(dense_x)) and np.all(np.isfinite(dense_v))
    for i in at_rest:
        block = slice(3 * i, 3 * i + 3)
        np.testing.assert_array_equal(dense_x[block, block], -model.ks_shape * np.eye(3))
        np.testing.assert_array_equal(dense_v[block, block], np.zeros((3, 3)))
    # Elsewhere it still matches finite differences (those columns step out of the ball, so skip them).
    keep = np.ones(x.size, dtype=bool)
    keep[[3 * i + k for i in at_rest for k in range(3)]] = False
    fd = finite_difference(model, x, v, "x", 1e-7)
    assert rel_err(dense_x[np.ix_(keep, keep)], fd[np.ix_(keep, keep)]) < 1e-6


def test_definite_approximation_is_symmetric_negative_semidefinite(rng: np.random.Generator) -> None:
    model = sphere_model(1, terms=ONLY["all"], **PARAMS)
    x, v = random_state(model, rng)
    jac = force_jacobians(model, x, v)
    for matrix in (jac.definite_dfdx.toarray(), jac.dfdv.toarray()):
        np.testing.assert_allclose(matrix, matrix.T, atol=1e-12)
        assert np.linalg.eigvalsh(matrix).max() <= 1e-9
    exact = jac.dfdx.toarray()
    assert np.abs(exact - exact.T).max() > 1e-6  # the damping derivative makes the exact one non-symmetric
    u, w = jac.low_rank  # type: ignore[misc]
    assert np.all(u * w <= 0.0) and np.allclose(np.outer(u, w), np.outer(w, u))  # -(K/V_t) g g^T


def test_system_matrix_decouples_pinned_vertices(rng: np.random.Generator) -> None:
    model = sphere_model(1, pinned=[2], **PARAMS)
    x, v = random_state(model, rng)
    jac: Jacobians = force_jacobians(model, x, v)
    h = 1e-3
    system = jac.system_matrix(h, model.mass, model.pinned, definite=False).toarray()
    expected = np.diag(np.repeat(model.mass, 3)) - h * jac.dfdv.toarray() - h * h * jac.dfdx.toarray()
    dofs = slice(6, 9)
    assert np.count_nonzero(system[dofs]) == 3 and np.count_nonzero(system[:, dofs]) == 3
    np.testing.assert_allclose(system[dofs, dofs], model.mass[2] * np.eye(3))
    free = np.repeat(~model.pinned, 3)
    np.testing.assert_allclose(system[np.ix_(free, free)], expected[np.ix_(free, free)], rtol=1e-13)


def test_rejects_wrong_shapes() -> None:
    model = sphere_model(1)
    with pytest.raises(ValueError, match=r"must be \(42, 3\)"):
        force_jacobians(model, model.rest_positions[None], np.zeros((1, 42, 3)))


@pytest.mark.parametrize("volume", [False, True])
def test_linear_static_response_is_the_small_load_equilibrium(volume: bool, rng: np.random.Generator) -> None:
    """``u`` solves the dense system over the free vertices (the volume's rank-1 part included), and
    ``rest + s u`` is an equilibrium under ``s f`` up to a residual of second order in ``s``."""
    terms = Terms(surface_springs=True, shape_springs=True, node_damping=True, volume=volume)
    model = sphere_model(1, pinned=[0, 5], terms=terms, bulk_modulus_pa=5e3)
    f = rng.standard_normal((model.n_vertices, 3))
    u = linear_static_response(model, f)
    assert np.all(u[model.pinned] == 0.0)
    free = np.repeat(~model.pinned, 3)
    rest = model.rest_positions
    dense = force_jacobians(model, rest, np.zeros_like(rest)).dense_dfdx()[np.ix_(free, free)]
    np.testing.assert_allclose(-dense @ u.reshape(-1)[free], f.reshape(-1)[free], rtol=1e-9, atol=1e-9)
    residual = []
    for s in (1e-5, 5e-6):
        force = total_force(model, (rest + s * u)[None], np.zeros((1, *rest.shape)))[0] + s * f
        residual.append(float(np.linalg.norm(force[~model.pinned])))
    assert residual[1] < 0.3 * residual[0]  # second order: halving s quarters it
    assert residual[0] < 1e-3 * 1e-5 * float(np.linalg.norm(f))


def test_linear_static_response_refuses_what_it_cannot_solve() -> None:
    with pytest.raises(ValueError, match="world anchors"):
        linear_static_response(sphere_model(1).replace(anchor="shape_matched"), np.zeros((42, 3)))
    loose = sphere_model(1, terms=Terms(surface_springs=True, shape_springs=False, node_damping=False))
    with pytest.raises(ValueError, match="singular"):
        linear_static_response(loose, np.ones((42, 3)))
    with pytest.raises(ValueError, match=r"must be \(42, 3\)"):
        linear_static_response(sphere_model(1), np.zeros((1, 42, 3)))
