"""Timed runs of a workload on a case, and their error against a reference run.

Every physics step divides the control period, so force changes fall on step boundaries and each
scheme keeps its order across them. A run samples the positions at the end of each control period;
its error is measured against a converged reference run on the same mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.common import Stopwatch
from benchmarks.tradeoff.cases import CONTROL_S, Case, Cases, Workload
from cavity_env.physics import INTEGRATORS, Control, Simulator, make_integrator
from cavity_env.physics.adaptive import StepLimitError
from cavity_env.physics.implicit import SolverError
from cavity_env.physics.model import FloatArray


@dataclass
class RunResult:
    """Positions sampled at the end of each control period, and what the run cost."""

    samples: FloatArray
    """Positions (S, N, 3), float64, m; S < periods if the run diverged."""
    wall_s: float
    """Wall time of the stepping, s."""
    unstable: bool
    """True if the guard flagged the state, or the integrator gave up (solver / step limit)."""
    note: str = ""
    """Why the run stopped early, if it did."""
    evaluations: int = 0
    """Force evaluations (adaptive_rk only)."""
    skipped: bool = False
    """True if the run was stopped because it was projected to exceed its time budget."""
    cpu_s: float = math.nan
    """CPU time of this process during the stepping, s (robust to time-sharing on a loaded machine)."""


def substeps_for(dt_s: float) -> int:
    """Steps per control period for a requested step: the fewest with ``CONTROL_S / n <= dt_s``."""
    return max(1, math.ceil(CONTROL_S / dt_s * (1.0 - 1e-12)))


REPEAT_BELOW_S = 0.3
"""Runs faster than this are repeated (three times in all) and the best time kept: the machine is shared."""


def run(
    case: Case,
    workload: Workload,
    integrator: str,
    substeps: int,
    options: dict[str, Any] | None = None,
    backend: str = "auto",
    budget_s: float = math.inf,
) -> RunResult:
    """Run ``workload`` with ``substeps`` steps of ``integrator`` per control period.

    A run projected (from its first second) to take longer than ``budget_s`` is stopped and marked
    ``skipped``: the grid is sized to a wall-time budget, not to every combination. Short runs are
    repeated and timed by their best pass (the trajectory is deterministic, so every pass is the same).
    """
    result = _run_once(case, workload, integrator, substeps, options, backend, budget_s)
    for _ in range(2):
        if result.wall_s >= REPEAT_BELOW_S or result.skipped:
            break
        again = _run_once(case, workload, integrator, substeps, options, backend, budget_s)
        result.wall_s = min(result.wall_s, again.wall_s)
        result.cpu_s = min(result.cpu_s, again.cpu_s)
    return result


def _simulator(
    model: Any, integrator: str, substeps: int, options: dict[str, Any] | None, backend: str
) -> tuple[Simulator, Any]:
    """The run's simulator and, for a stateful integrator, its instance (for the statistics)."""
    dt = CONTROL_S / substeps
    if integrator == "adaptive_rk":
        dt, substeps = CONTROL_S, 1  # it subdivides each control period itself
    # Stateful integrators (adaptive step memory and statistics) run as one instance for the whole run.
    if not INTEGRATORS[integrator].kernel or backend == "numpy":
        instance = make_integrator(integrator, **(options or {}))
        return Simulator(model, dt_s=dt, substeps=substeps, integrator=instance), instance
    return Simulator(
        model, dt_s=dt, substeps=substeps, integrator=integrator, backend=backend, options=options
    ), None


def _run_once(
    case: Case,
    workload: Workload,
    integrator: str,
    substeps: int,
    options: dict[str, Any] | None,
    backend: str,
    budget_s: float,
) -> RunResult:
    model = case.model
    sim, instance = _simulator(model, integrator, substeps, options, backend)
    state = model.state()
    fdt = model.float_dtype
    controls = [Control(f_ext=np.ascontiguousarray(f[None], dtype=fdt)) for f in workload.forces]
    samples = []
    unstable, skipped, note = False, False, ""
    clock = Stopwatch()  # time in advance() only: the guard and the sampling are the study's, not the run's
    for control in controls:
        try:
            with clock, np.errstate(all="ignore"):
                state = sim.advance(state, control)
        except (StepLimitError, SolverError) as err:
            unstable, note = True, f"{type(err).__name__}"
            break
        if sim.inspect(state).unstable[0]:
            unstable, note = True, "guard"
            break
        samples.append(state.x[0].astype(np.float64))
        # Projected from CPU time: on a shared machine wall time would skip runs for others' load.
        projected = clock.cpu_s / len(samples) * workload.periods
        if clock.cpu_s > 1.0 and projected > budget_s and len(samples) < workload.periods:
            note, skipped = f"skipped: projected {projected:.0f} s", True
            break
    evals = instance.total_stats.evaluations if integrator == "adaptive_rk" else 0
    stacked = np.stack(samples) if samples else np.zeros((0, model.n_vertices, 3))
    return RunResult(stacked, clock.wall_s, unstable, note, evals, skipped, clock.cpu_s)


def warm_up(cases: Cases) -> None:
    """Compile (or load from numba's cache) every kernel scheme in both precisions before any timing."""
    for dtype in ("float64", "float32"):
        case = cases.make(1, dtype=dtype)
        force = Control(f_ext=np.zeros((1, case.n_vertices, 3), dtype=case.model.float_dtype))
        for name in ("explicit_euler", "semi_implicit_euler", "rk4"):
            sim = Simulator(case.model, dt_s=1e-4, substeps=2, integrator=name)
            for control in (Control(), force):
                sim.inspect(sim.advance(case.model.state(), control))


def trajectory_error(result: RunResult, reference: RunResult, rest: FloatArray) -> float:
    """Largest RMS vertex distance to the reference over the samples, over the reference's largest RMS
    displacement from rest (so 0.01 = 1 % of the motion); ``inf`` if the run diverged."""
    if result.unstable or len(result.samples) != len(reference.samples):
        return math.inf
    diff = np.sqrt(np.mean(np.sum((result.samples - reference.samples) ** 2, axis=2), axis=1))
    motion = np.sqrt(np.mean(np.sum((reference.samples - rest) ** 2, axis=2), axis=1))
    return float(np.max(diff) / np.max(motion))
