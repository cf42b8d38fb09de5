"""Per-edge and per-vertex constants: exact Jacobians, the stable-step estimate, energy as gradient."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.physics import Terms, diagnostics, forces
from cavity_env.physics.jacobians import force_jacobians
from cavity_env.physics.stable_step import top_mode
from tests.conftest import sphere_model
from tests.physics.test_jacobians import PARAMS, finite_difference, random_state, rel_err


def _scaled(terms: Terms, seed: int = 0, **params: float):  # type: ignore[no-untyped-def]
    base = sphere_model(1, pinned=[0, 5], terms=terms, **{**PARAMS, **params})
    rng = np.random.default_rng(seed)
    return base.replace(
        edge_scale=rng.uniform(0.2, 3.0, (base.n_edges, 2)),
        vertex_scale=rng.uniform(0.2, 3.0, (base.n_vertices, 3)),
    )


def test_jacobians_match_finite_differences_with_per_item_constants(rng) -> None:
    model = _scaled(Terms(surface_springs=True, shape_springs=True, node_damping=True, volume=True))
    x, v = random_state(model, rng)
    jac = force_jacobians(model, x, v)
    assert rel_err(jac.dense_dfdx(), finite_difference(model, x, v, "x", 1e-7)) < 1e-6
    assert rel_err(jac.dfdv.toarray(), finite_difference(model, x, v, "v", 1e-7)) < 1e-6


def test_energies_are_the_potentials_of_per_item_forces(rng) -> None:
    model = _scaled(Terms(surface_springs=True, shape_springs=True, node_damping=False), kd=0.0, kd_shape=0.0)
    x, _ = random_state(model, rng)
    f = forces.total_force(model, x[None], np.zeros_like(x)[None])[0]
    h = 1e-7
    for i, k in [(1, 0), (7, 2), (30, 1)]:
        plus, minus = x.copy(), x.copy()
        plus[i, k] += h
        minus[i, k] -= h
        de = diagnostics.potential_energy(model, plus[None]) - diagnostics.potential_energy(
            model, minus[None]
        )
        assert -de[0] / (2 * h) == pytest.approx(f[i, k], rel=1e-6)


def test_estimate_sees_the_stiffest_edge() -> None:
    """Doubling every factor doubles omega^2 (the estimate reads the per-item constants)."""
    base = sphere_model(1, gamma=0.0, kd=0.0)
    ones = base.replace(edge_scale=np.ones((base.n_edges, 2)), vertex_scale=np.ones((base.n_vertices, 3)))
    twice = base.replace(
        edge_scale=np.full((base.n_edges, 2), 2.0), vertex_scale=np.full((base.n_vertices, 3), 2.0)
    )
    assert top_mode(ones).omega == pytest.approx(top_mode(base).omega, rel=1e-12)
    assert top_mode(twice).omega == pytest.approx(np.sqrt(2.0) * top_mode(base).omega, rel=1e-9)
