"""Material and force extremes: ks, ks_shape 1e-2..1e7 N/m, masses 1e-6..1e3 kg, kd 0..overdamped, forces
up to 1e9 N, and zero or negative values where they are invalid.

Every case ends in an honest outcome (see ``conftest.py``): refused at load, a correct stable run, or a
run the guard flags - never a non-finite state that passes, another exception, or a hang.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from cavity_env.physics import stable_dt
from cavity_env.physics.stable_step import accepted_dt
from cavity_env.scene import SceneError, load_scene
from cavity_env.scene.spec import MAX_SETTLE_STEPS

from .conftest import built_sphere, probe_forces, relative_error, simulate

EXPLICIT = ("explicit_euler", "semi_implicit_euler", "rk4")
ALL = (*EXPLICIT, "implicit_euler", "adaptive_rk")
SUBSTEPS = 10
PERIODS = 10

CORRECT_TOLERANCE = {"explicit_euler": 0.15, "semi_implicit_euler": 0.15, "rk4": 1e-3}
"""Largest relative trajectory error against RK4 at a quarter of the step, at 0.25 x the estimate and a
small force (the study measured at most ~5 % for the Euler schemes and ~6e-5 for RK4 there)."""

INVALID = [
    ("material.ks", -1.0),
    ("material.ks_shape", -1e-3),
    ("material.kd", -0.1),
    ("material.kd_shape", -1.0),
    ("material.gamma", -0.02),
    ("material.total_mass_kg", 0.0),
    ("material.total_mass_kg", -1.0),
    ("material.ks", math.nan),
    ("material.ks", math.inf),
    ("material.total_mass_kg", math.inf),
    ("material.bulk_modulus_pa", -1.0),
    ("simulation.dt_s", 0.0),
    ("simulation.dt_s", -1e-3),
    ("simulation.substeps", 0),
    ("simulation.substeps", -5),
    ("probes.max_force_n", 0.0),
    ("probes.max_force_n", -1.0),
    ("probes.max_force_n", math.nan),
    ("mesh.params.radius_m", 0.0),
    ("mesh.params.radius_m", -0.05),
]


@pytest.mark.parametrize(("key", "value"), INVALID)
def test_invalid_values_are_refused_at_load(key: str, value: Any) -> None:
    """Zero, negative and non-finite values where they are invalid: a SceneError naming the key."""
    with pytest.raises(SceneError, match=key.split(".")[-1]):
        built_sphere({key: value})


def _material(ks: float, ks_shape: float, mass_kg: float, damping: str) -> dict[str, Any]:
    """Overrides for one material; "over" damps every mode past critical, "none" has no damping at all."""
    node_mass = mass_kg / 162
    if damping == "none":
        kd = gamma = 0.0
    else:  # zeta = 2.47 kd / (2 sqrt(ks m)) for the edge modes, gamma / (2 sqrt(k m)) for every mode
        kd = min(4.0 * math.sqrt(ks * node_mass), 1e6)
        gamma = min(4.0 * math.sqrt((6.1 * ks + ks_shape) * node_mass), 1e6)
    return {
        "material.ks": ks,
        "material.ks_shape": ks_shape,
        "material.total_mass_kg": mass_kg,
        "material.kd": kd,
        "material.gamma": gamma,
        "simulation.allow_unstable_dt": True,
    }


CORNERS = list(itertools.product((1e-2, 1e7), (1e-2, 1e7), (1e-6, 1e3), ("none", "over")))


@pytest.mark.parametrize(("ks", "ks_shape", "mass_kg", "damping"), CORNERS)
def test_material_corners(ks: float, ks_shape: float, mass_kg: float, damping: str) -> None:
    """Each corner of the material box, each explicit scheme at 0.9 x its estimate: a small force runs
    stable, 1e9 N runs stable or is flagged; damped, at 0.25 x the estimate, the small-force run is
    correct (close to RK4 at a quarter of that step)."""
    built = built_sphere(_material(ks, ks_shape, mass_kg, damping))
    model, mode = built.model, built.top_mode
    if damping == "over":
        assert mode.damping_ratio >= 1.0
    rng = np.random.default_rng(0)
    small_n = 0.01 * max(ks, ks_shape) * model.bounding_radius  # dents ~1 % of the radius: linear
    small = probe_forces(model, rng, small_n, PERIODS)
    huge = probe_forces(model, rng, 1e9, PERIODS)
    for name in EXPLICIT:
        estimate = stable_dt(model, name, mode)
        if estimate == 0.0:
            # Undamped explicit Euler grows at every step: refused at load unless overridden.
            assert name == "explicit_euler" and damping == "none"
            with pytest.raises(SceneError, match="stable-step estimate"):
                built_sphere(
                    {
                        **_material(ks, ks_shape, mass_kg, damping),
                        "simulation.allow_unstable_dt": False,
                        "simulation.integrator": name,
                    }
                )
            continue
        dt = 0.9 * estimate
        assert simulate(model, small, dt, SUBSTEPS, name).kind == "stable", name
        simulate(model, huge, dt, SUBSTEPS, name)  # either outcome; simulate asserts it is honest
        if damping == "none":
            continue  # undamped oscillators accumulate phase error: "correct" is checked where damped
        fine = simulate(model, small, 0.25 * estimate, SUBSTEPS, name)
        rk4_dt = min(0.25 * estimate, 0.25 * stable_dt(model, "rk4", mode)) / 4.0
        ref = simulate(model, small, rk4_dt, round(0.25 * estimate * SUBSTEPS / rk4_dt), "rk4")
        assert fine.kind == ref.kind == "stable"
        assert relative_error(fine, ref, model) < CORRECT_TOLERANCE[name], name


@pytest.mark.parametrize("name", ["implicit_euler", "adaptive_rk"])
@pytest.mark.parametrize(("ks", "mass_kg"), [(1e-2, 1e3), (1e7, 1e-6), (1e7, 1e3), (1e-2, 1e-6)])
def test_unconditional_integrators_at_the_corners(name: str, ks: float, mass_kg: float) -> None:
    """Implicit Euler and adaptive RK have no step limit: at the scene's 2 ms step, on the stiffest and
    lightest corner too, they run stable, are flagged, or give up with their own error (bounded)."""
    built = built_sphere({**_material(ks, ks, mass_kg, "over"), "simulation.integrator": name})
    forces = probe_forces(built.model, np.random.default_rng(1), 0.5, 3)
    out = simulate(built.model, forces, 2e-3, SUBSTEPS, name)
    assert out.kind in ("stable", "flagged")


def test_zero_stiffness_is_a_free_cloud() -> None:
    """ks = ks_shape = 0 is valid (nothing holds the nodes): only the damping bounds the step, and a
    force carries the nodes away until the guard flags it - it never runs non-finite unnoticed."""
    built = built_sphere({"material.ks": 0.0, "material.ks_shape": 0.0})
    model = built.model
    assert built.top_mode.omega == 0.0 and built.stable_dt_s > 0.0
    forces = probe_forces(model, np.random.default_rng(2), 1e3, 30)
    out = simulate(model, forces, 2e-3, SUBSTEPS, "rk4")
    assert out.kind == "flagged" and out.why == "guard"


@settings(derandomize=True, max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    log_ks=st.floats(-2.0, 7.0),
    log_ks_shape=st.floats(-2.0, 7.0),
    log_mass=st.floats(-6.0, 3.0),
    damping=st.sampled_from(["none", "paper", "over"]),
    name=st.sampled_from(ALL),
    log_fraction=st.floats(-1.0, 1.0),
    allow=st.booleans(),
    log_force=st.floats(-3.0, 9.0),
    seed=st.integers(0, 2**16),
)
def test_any_scene_any_forces_ends_honestly(
    log_ks: float,
    log_ks_shape: float,
    log_mass: float,
    damping: str,
    name: str,
    log_fraction: float,
    allow: bool,
    log_force: float,
    seed: int,
) -> None:
    """Random materials, integrators, steps (0.1-10 x the estimate) and probe-force sequences (up to
    1e9 N): refused at load (past the accepted share of the estimate), stable, or flagged; an explicit
    step >= 1.5 x its estimate is never 'stable' after 30 periods of forcing."""
    ks, ks_shape, mass = 10.0**log_ks, 10.0**log_ks_shape, 10.0**log_mass
    overrides = _material(ks, ks_shape, mass, "over" if damping == "over" else "none")
    if damping == "paper":
        overrides.update({"material.kd": 0.05, "material.gamma": 0.02})
    probe = built_sphere(overrides)  # allow_unstable_dt: only to read the estimate
    model, mode = probe.model, probe.top_mode
    estimate = stable_dt(model, name, mode)
    if math.isinf(estimate):
        estimate = stable_dt(model, "rk4", mode)  # implicit / adaptive: a step on the RK4 scale
    fraction = 10.0**log_fraction
    dt = fraction * estimate
    if not (0.0 < dt <= 0.1):  # the schema's range of dt_s: refused at load
        with pytest.raises(SceneError, match="dt_s"):
            load_scene("sphere", {**overrides, "simulation.dt_s": dt})
        event("refused at load: dt_s out of the schema's range")
        return
    scene_overrides = {
        **overrides,
        "simulation.integrator": name,
        "simulation.dt_s": dt,
        "simulation.substeps": SUBSTEPS,
        "simulation.allow_unstable_dt": allow,
    }
    if load_scene("sphere").goal.settle_time_s / dt > MAX_SETTLE_STEPS:
        with pytest.raises(SceneError, match="settle_time_s"):
            built_sphere(scene_overrides)
        event("refused at load: goal settling would take too many steps")
        return
    if name in EXPLICIT and dt > accepted_dt(model, name, mode) and not allow:
        with pytest.raises(SceneError, match="stable-step estimate"):
            built_sphere(scene_overrides)
        event("refused at load: past the accepted share of the stable-step estimate")
        return
    built = built_sphere(scene_overrides)
    forces = probe_forces(built.model, np.random.default_rng(seed), 10.0**log_force, 30)
    sim = built.scene.simulation
    out = simulate(built.model, forces, sim.dt_s, sim.substeps, sim.integrator)
    event(f"ran: {out.kind}")
    if name in EXPLICIT and fraction >= 1.5:
        assert out.kind == "flagged", "a step 1.5x past the estimate ran 'stable'"
