"""The benchmarks' models: the one MuJoCo cavity (pins and term switches honoured) and the tradeoff
study's probe workload (through cavity_env.physics.probes)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.common import has_mujoco
from benchmarks.tradeoff.cases import FRICTION_COEFFICIENT, PAPER_KS, Cases, reach_workload
from cavity_env.mesh import build_topology, cap_vertices, icosphere
from cavity_env.physics import Model, Terms

needs_mujoco = pytest.mark.skipif(not has_mujoco(), reason="MuJoCo (the bench extra) is not installed")


def _pinned_sphere(terms: Terms) -> Model:
    mesh = icosphere(1, 0.05)
    pinned = cap_vertices(mesh, (0.0, 0.0, -1.0), 0.2)
    return Model.from_topology(build_topology(mesh, 0.1, pinned=pinned), terms=terms, kd_shape=0.0)


@needs_mujoco
@pytest.mark.parametrize(
    "terms",
    [
        Terms(),
        Terms(shape_springs=False),
        Terms(surface_springs=False),
        Terms(node_damping=False),
    ],
    ids=["all", "no-shape", "no-surface", "no-damping"],
)
def test_mujoco_cavity_has_our_passive_force(terms: Terms) -> None:
    """MuJoCo's passive force equals ours on a random state, with each term switched off in turn."""
    from benchmarks.common import mujoco_cavity

    model = _pinned_sphere(terms)
    cavity = mujoco_cavity.build(model)
    assert mujoco_cavity.check_forces(model, cavity) < 1e-9
    if not terms.shape_springs:
        assert np.all(cavity.model.jnt_stiffness == 0.0)


@needs_mujoco
def test_mujoco_cavity_keeps_pinned_vertices_at_rest() -> None:
    """Only free vertices get bodies; pinned ones stay at rest under a force on every vertex."""
    from benchmarks.common import mujoco_cavity

    model = _pinned_sphere(Terms())
    cavity = mujoco_cavity.build(model)
    assert np.array_equal(cavity.free, np.flatnonzero(~model.pinned)) and model.pinned.any()
    cavity.set_integrator("mujoco_euler", 1e-3)
    cavity.reset()
    cavity.set_force(np.full((model.n_vertices, 3), 1e-3))
    cavity.step(20)
    x = cavity.positions(model.n_vertices, model.rest_positions)
    assert np.array_equal(x[model.pinned], model.rest_positions[model.pinned])
    assert np.all(np.abs(x[~model.pinned] - model.rest_positions[~model.pinned]).max(axis=1) > 0)
    assert not cavity.diverged()
    with pytest.raises(ValueError, match="gravity"):
        mujoco_cavity.build(model.replace(terms=Terms(gravity=True)))


def test_reach_workload_is_the_probe_force_model() -> None:
    """Each period's forces total two push probes' forces inside the friction cone, none on a pin."""
    case = Cases().make(1)
    workload = reach_workload(case, periods=20, max_force_n=0.5)
    assert workload.periods == 20 and workload.name == "reach"
    f_max = 0.5 * case.ks / PAPER_KS
    centroid = case.model.rest_positions.mean(axis=0)
    pushed = 0
    for f in workload.forces:
        assert f.shape == (case.n_vertices, 3) and np.all(f[case.model.pinned] == 0.0)
        total = f.sum(axis=0)
        assert np.linalg.norm(total) <= 2 * f_max * np.hypot(1.0, FRICTION_COEFFICIENT) + 1e-12
        if np.any(f != 0.0):  # a push points inwards (a_n <= 0 is no contact: no force at all)
            pushed += 1
            assert float(np.sum((case.model.rest_positions - centroid) * f)) < 0.0
    assert 10 <= pushed < 20  # P(some probe pushes) = 3/4 per period
