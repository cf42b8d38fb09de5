"""Steps at and past the stability limit: each explicit integrator's measured limit lies within a stated
factor of the model's estimate, a step past the estimate is refused at load (unless the scene allows it)
and, when allowed, flagged at run time; implicit Euler holds far past every explicit limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cavity_env.physics import Model, State, stable_dt, step, top_mode, total_energy, unstable_mask
from cavity_env.physics.stable_step import accepted_dt
from cavity_env.scene import SceneError

from .conftest import built_sphere, probe_forces, simulate

EXPLICIT = ("explicit_euler", "semi_implicit_euler", "rk4")

LIMIT_FACTOR = {"explicit_euler": (0.97, 1.5), "semi_implicit_euler": (0.97, 1.1), "rk4": (0.97, 1.1)}
"""Measured limit / estimate must lie in this range (1000-step trials, energy x100 = unstable). The
estimate is the exact linear limit of the top mode at rest, so with a small perturbation semi-implicit
Euler and RK4 match it to the bisection's 1 % (the study, benchmarks/results/stability_limits.md: 1.00
in all six materials on 642 vertices). Explicit Euler's growth just past its limit is slow when the top
mode is lightly damped (|1 + h lambda|^2 - 1 = 4 zeta^2 (h / h*) (h / h* - 1)), so a finite trial sees
the divergence only some way past the estimate: 1.2x here (zeta ~ 0.05), and 5.7x in the study at
zeta = 0.005. The estimate is right; a finite run cannot show it sharply."""


MATERIALS = [
    pytest.param({}, id="paper"),
    pytest.param(
        {"material.ks": 1e4, "material.ks_shape": 1e3, "material.total_mass_kg": 1e-2}, id="stiff-light"
    ),
    pytest.param(
        {"material.ks": 1.0, "material.ks_shape": 0.1, "material.total_mass_kg": 10.0}, id="soft-heavy"
    ),
]


def _perturbed(model: Model, amplitude_m: float = 1e-6) -> State:
    state = model.state()
    d = np.random.default_rng(0).standard_normal(state.x.shape) * amplitude_m
    d[:, model.pinned] = 0.0
    state.x = state.x + d
    return state


def _diverges(model: Model, name: str, dt_s: float, steps: int = 1000) -> bool:
    """A small perturbation of rest, ``steps`` steps without force: non-finite, flagged or energy x100."""
    start = _perturbed(model)
    e0 = float(total_energy(model, start.x, start.v)[0])
    with np.errstate(all="ignore"):
        end = step(model, start, None, dt_s, substeps=steps, integrator=name)
        if unstable_mask(model, end.x, end.v)[0]:
            return True
        e = float(total_energy(model, end.x, end.v)[0])
    return not (math.isfinite(e) and e <= 100.0 * e0)


def _measured_limit(model: Model, name: str, guess_s: float, rel_tol: float = 0.01) -> float:
    """Largest stable step found by bracketing around ``guess_s`` and bisecting in log step."""
    lo = hi = guess_s
    if _diverges(model, name, guess_s):
        while _diverges(model, name, lo):
            lo /= 1.2
        hi = lo * 1.2
    else:
        while not _diverges(model, name, hi):
            hi *= 1.2
        lo = hi / 1.2
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if _diverges(model, name, mid) else (mid, hi)
    return lo


@pytest.mark.parametrize("overrides", MATERIALS)
def test_measured_limit_is_within_the_stated_factor_of_the_estimate(overrides: dict[str, float]) -> None:
    """Bisection of each explicit scheme's stability limit, beside stable_dt's estimate."""
    built = built_sphere({**overrides, "simulation.allow_unstable_dt": True})
    model, mode = built.model, built.top_mode
    for name in EXPLICIT:
        estimate = stable_dt(model, name, mode)
        lo, hi = LIMIT_FACTOR[name]
        ratio = _measured_limit(model, name, estimate) / estimate
        assert lo <= ratio <= hi, f"{name}: measured / estimate = {ratio:.3f}, stated {lo}..{hi}"


@pytest.mark.parametrize("name", EXPLICIT)
def test_a_step_past_the_estimate_is_refused_at_load(name: str) -> None:
    """1 % past the accepted share of the estimate (accepted_dt, room for deformed states): SceneError
    naming the estimate and the way out; at that share: builds."""
    built = built_sphere({"simulation.integrator": name, "simulation.allow_unstable_dt": True})
    limit = built.stable_dt_s
    accepted = accepted_dt(built.model, name)
    assert 0.75 * limit < accepted < limit  # explicit Euler: ~0.81 (its damped limit goes as 1 / omega^2)
    with pytest.raises(SceneError, match=r"beyond the stable-step estimate .* allow_unstable_dt"):
        built_sphere({"simulation.integrator": name, "simulation.dt_s": 1.01 * accepted})
    assert built_sphere({"simulation.integrator": name, "simulation.dt_s": accepted}).stable_dt_s == limit


@pytest.mark.parametrize("factor", [1.5, 3.0, 10.0])
@pytest.mark.parametrize("name", EXPLICIT)
def test_an_allowed_step_past_the_limit_is_flagged_at_run_time(name: str, factor: float) -> None:
    """With allow_unstable_dt, 1.5-10 x the estimate: an ordinary probe episode is flagged by the guard
    within 30 control periods - it never runs on looking 'stable', and never passes a non-finite state."""
    built = built_sphere({"simulation.integrator": name, "simulation.allow_unstable_dt": True})
    model = built.model
    forces = probe_forces(model, np.random.default_rng(5), 0.5, 30)
    out = simulate(model, forces, factor * built.stable_dt_s, 10, name)
    assert out.kind == "flagged" and out.why == "guard"


@pytest.mark.parametrize("factor", [10.0, 1000.0])
def test_implicit_euler_holds_far_past_every_explicit_limit(factor: float) -> None:
    """Implicit Euler (A-stable) at 10 and 1000 x the semi-implicit estimate: holding a probe force for
    at least a second (and ten steps) is stable and ends at the equilibrium RK4 reaches."""
    built = built_sphere({"simulation.allow_unstable_dt": True})
    model = built.model
    mode = top_mode(model)
    dt = factor * stable_dt(model, "semi_implicit_euler", mode)
    steps = max(10, math.ceil(1.0 / dt))  # one Newton iteration per step: give it ten to converge
    force = probe_forces(model, np.random.default_rng(6), 0.5, 1)
    implicit = simulate(model, force, dt, steps, "implicit_euler")
    assert implicit.kind == "stable"
    rk4_dt = 0.5 * stable_dt(model, "rk4", mode)
    reference = simulate(model, force, rk4_dt, math.ceil(steps * dt / rk4_dt), "rk4")
    motion = np.abs(reference.final.x - model.rest_positions).max()
    assert np.abs(implicit.final.x - reference.final.x).max() < 0.05 * motion
