"""Stability limits by bisection: ours (every explicit scheme, implicit Euler's hold) and MuJoCo's."""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.common import log
from benchmarks.tradeoff.cases import Cases
from cavity_env.physics import Model, Simulator, State, total_energy, unstable_mask
from cavity_env.physics.adaptive import StepLimitError
from cavity_env.physics.implicit import SolverError
from cavity_env.physics.model import FloatArray

PERTURBATION_M = 1e-6
"""Random initial displacement of the bisection runs, m: small, so the model stays linear about rest."""

LIMIT_STEPS = 2000
"""Steps of each bisection trial."""

BLOWUP_ENERGY_FACTOR = 100.0
"""A trial is unstable when its energy ends above this multiple of the initial energy (or non-finite)."""

LIMIT_CASES = ((10.0, 1e-3), (50.0, 0.1), (1e3, 1e-3), (1e3, 1.0), (1e5, 1e-3), (1e5, 1.0))
"""(ks N/m, total mass kg) of the stability bisection (ks_shape = ks / 10; kd, gamma the paper's)."""

MUJOCO_LIMIT_CASES = ((50.0, 0.1), (1e3, 1e-3), (1e5, 1.0))
"""The cases MuJoCo's limits are bisected on too."""

MUJOCO_OURS = {
    "mujoco_euler": "semi_implicit_euler",
    "mujoco_implicitfast": "semi_implicit_euler",
    "mujoco_rk4": "rk4",
}
"""MuJoCo's integrators and our scheme whose estimate each is set beside (MuJoCo's Euler is
semi-implicit with implicit joint damping)."""


@dataclass(frozen=True)
class LimitsPlan:
    """What :func:`run_limits` bisects."""

    subdivisions: int
    """Mesh of the bisection (3: 642 vertices)."""
    cases: tuple[tuple[float, float], ...]
    steps: int
    mujoco_cases: tuple[tuple[float, float], ...]
    mujoco_integrators: tuple[str, ...]


def perturbed_state(model: Model, seed: int = 0) -> State:
    """Rest plus a seeded random displacement of ``PERTURBATION_M`` at free vertices, zero velocity."""
    rng = np.random.default_rng(seed)
    state = model.state()
    d = rng.standard_normal(state.x.shape) * PERTURBATION_M
    d[:, model.pinned] = 0.0
    state.x = (state.x + d).astype(model.float_dtype)
    return state


def diverges(advance: Callable[[int], tuple[FloatArray, FloatArray]], model: Model, steps: int) -> bool:
    """True if ``advance(steps)`` -> (x, v) ends non-finite, flagged by the guard, or with energy x100."""
    x0 = perturbed_state(model)
    e0 = float(total_energy(model, x0.x.astype(np.float64), x0.v.astype(np.float64))[0])
    with np.errstate(all="ignore"):
        x, v = advance(steps)
        if unstable_mask(model, x, v)[0]:
            return True
        e = float(total_energy(model, x.astype(np.float64), v.astype(np.float64))[0])
    return not (math.isfinite(e) and e <= BLOWUP_ENERGY_FACTOR * e0)


def ours_advance(
    model: Model, integrator: str, dt_s: float
) -> Callable[[int], tuple[FloatArray, FloatArray]]:
    """A ``steps -> (x, v)`` runner of our integrator from the perturbed state (kernel where it exists)."""
    sim = Simulator(model, dt_s=dt_s, integrator=integrator)

    def advance(steps: int) -> tuple[FloatArray, FloatArray]:
        state = perturbed_state(model)
        try:
            out = sim.advance(state, substeps=steps)
        except (StepLimitError, SolverError):
            nan = np.full_like(state.x, np.nan)
            return nan, nan
        return out.x, out.v

    return advance


def bisect_limit(
    is_unstable: Callable[[float], bool], guess_s: float, rel_tol: float = 0.01, max_factor: float = 1e4
) -> tuple[float, float]:
    """Bracket ``[stable, unstable]`` steps around ``guess_s`` and halve it (in log) to ``rel_tol``.

    Returns ``(largest stable, smallest unstable)`` found; the second is ``inf`` when nothing up to
    ``max_factor * guess_s`` diverged, the first 0 when nothing down to ``guess_s / max_factor`` held.
    """
    lo, hi = guess_s, guess_s
    if is_unstable(guess_s):
        while is_unstable(lo):
            lo /= 1.5
            if lo < guess_s / max_factor:
                return 0.0, lo * 1.5
        hi = lo * 1.5
    else:
        while not is_unstable(hi):
            hi *= 1.5
            if hi > guess_s * max_factor:
                return hi, math.inf
        lo = hi / 1.5
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if is_unstable(mid) else (mid, hi)
    return lo, hi


def _ours_unstable(model: Model, name: str, steps: int, dt_s: float) -> bool:
    return diverges(ours_advance(model, name, dt_s), model, steps)


def _mujoco_unstable(model: Model, cavity: Any, name: str, x0: FloatArray, steps: int, dt_s: float) -> bool:
    from benchmarks.common import mujoco_cavity

    cavity.set_integrator(name, dt_s)
    return mujoco_cavity.diverges(model, cavity, x0, steps, BLOWUP_ENERGY_FACTOR)


def run_limits(cases: Cases, plan: LimitsPlan, mujoco: bool) -> list[dict[str, Any]]:
    """Bisect each integrator's stability limit (ours, and MuJoCo's where ``mujoco``) per case; one
    row each, and one per case for implicit Euler at 1000x the semi-implicit estimate."""
    limits: list[dict[str, Any]] = []
    for ks, mass in plan.cases:
        case = cases.make(plan.subdivisions, ks, total_mass_kg=mass)
        model = case.model
        names = ["explicit_euler", "semi_implicit_euler", "rk4"]
        cavity = None
        if mujoco and (ks, mass) in plan.mujoco_cases:
            from benchmarks.common import mujoco_cavity

            cavity = mujoco_cavity.build(model)
            names += plan.mujoco_integrators
        x0 = perturbed_state(model).x[0].astype(np.float64)
        for name in names:
            ours = MUJOCO_OURS.get(name, name)
            estimate = case.estimate_s(ours)
            t0 = time.perf_counter()
            if name in MUJOCO_OURS:
                unstable = functools.partial(_mujoco_unstable, model, cavity, name, x0, plan.steps)
            else:
                unstable = functools.partial(_ours_unstable, model, name, plan.steps)
            guess = estimate if estimate > 0 else 1e-3 / case.mode.omega
            lo, hi = bisect_limit(unstable, guess)
            ratio = lo / estimate if estimate > 0 else math.inf
            limits.append(
                {
                    "ks": ks,
                    "total_mass_kg": mass,
                    "omega_max": case.mode.omega,
                    "damping_ratio": case.mode.damping_ratio,
                    "integrator": name,
                    "estimate_of": ours,
                    "estimate_s": estimate,
                    "measured_s": lo,
                    "unstable_at_s": hi,
                    "ratio": ratio,
                }
            )
            log(
                f"   limit ks {ks:g} m {mass:g} {name:20s} estimate {estimate:.4g} s measured {lo:.4g} s"
                f" ratio {ratio:.3f} ({time.perf_counter() - t0:.1f} s)"
            )
        # Implicit Euler has no limit: show it holds far beyond every explicit one.
        far = 1000.0 * case.estimate_s("semi_implicit_euler")
        held = not diverges(ours_advance(model, "implicit_euler", far), model, 50)
        limits.append(
            {
                "ks": ks,
                "total_mass_kg": mass,
                "omega_max": case.mode.omega,
                "damping_ratio": case.mode.damping_ratio,
                "integrator": "implicit_euler",
                "estimate_of": "",
                "estimate_s": math.inf,
                "measured_s": far if held else math.nan,
                "unstable_at_s": math.inf if held else far,
                "ratio": math.nan,
            }
        )
        outcome = "stable" if held else "DIVERGED"
        log(f"   implicit_euler at 1000x the semi-implicit estimate ({far:.3g} s): {outcome}")
    return limits
