"""Studies over the press-release experiment: a force sweep with the critical force, and an integrator table.

The force sweep runs both models over a range of press forces and finds the *critical force* of the
plain model: the smallest force after which it no longer recovers to 1 % shape error (refined by
bisection between the swept forces). The integrator study runs the same experiment with each
registered integrator at several steps, beyond the stable-step estimate included, and measures how
far each run strays from a fine-step RK4 reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cavity_env.experiments.press_release import (
    PLAIN,
    SHAPE_PRESERVING,
    VARIANTS,
    Log,
    PressReleaseResult,
    Trace,
    run_press_release,
)
from cavity_env.experiments.summary import Summary
from cavity_env.physics.integrators import INTEGRATORS
from cavity_env.physics.stable_step import stable_dt
from cavity_env.scene import load_scene

DEFAULT_FORCES_N = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
"""Press forces of the sweep, N: from forces both models survive to forces that collapse the plain one."""

DEFAULT_DTS_S = (0.5e-3, 1e-3, 2e-3, 2.5e-3, 4e-3)
"""Steps of the integrator study, s (the paper's kind of step: milliseconds)."""

INTEGRATOR_ORDER = ("explicit_euler", "semi_implicit_euler", "rk4", "implicit_euler", "adaptive_rk")
"""Integrators of the study, in table order, where registered."""

MAX_STUDY_RECORD_S = 0.05
"""Longest sampling period of the integrator study, s."""


def common_period_s(dts_s: Sequence[float]) -> float:
    """The least common multiple of the steps (to the nanosecond), so that every run samples the same times.

    Capped at :data:`MAX_STUDY_RECORD_S`; past it, runs are compared only where their samples coincide.
    """
    ns = [max(1, round(dt * 1e9)) for dt in dts_s]
    period = math.lcm(*ns) * 1e-9
    return period if period <= MAX_STUDY_RECORD_S else max(dts_s)


PERMANENT_SET = 1e-3
"""Residual shape error 4 s after release above which a model keeps a permanent set (0.1 % of the radius)."""


def permanent_set(summary: Summary) -> bool:
    """True if the model is still deformed by more than :data:`PERMANENT_SET` 4 s after release."""
    residual = summary.residual_shape_error_4s
    return not summary.stable or residual is None or residual > PERMANENT_SET


def recovers(summary: Summary) -> bool:
    """True if the model stayed stable and fell under 1 % shape error for good after release."""
    return summary.stable and summary.recovery_time_s is not None


def collapsed(summary: Summary) -> bool:
    """True if the model diverged or turned inside out (negative enclosed volume) at some point."""
    return not summary.stable or (summary.min_volume_ratio is not None and summary.min_volume_ratio <= 0.0)


@dataclass(frozen=True)
class CriticalForce:
    """The smallest press force at which a model fails to recover, bracketed by bisection."""

    below_n: float | None
    """Largest force found to recover, N (None if the smallest tried already fails)."""
    above_n: float | None
    """Smallest force found to fail, N (None if every force tried recovers)."""
    monotonic: bool
    """False if a swept force recovered above one that failed (then the bracket is the first one)."""

    @property
    def estimate_n(self) -> float | None:
        """Geometric middle of the bracket, N (None unless both ends are known)."""
        if self.below_n is None or self.above_n is None:
            return None
        return math.sqrt(self.below_n * self.above_n)


def bisect_critical(
    forces_n: Sequence[float],
    fails: Sequence[bool],
    probe: Callable[[float], bool],
    refine: int = 4,
) -> tuple[CriticalForce, list[tuple[float, bool]]]:
    """Bracket the first failing force of a sweep and halve the bracket (in log force) ``refine`` times.

    ``probe(force)`` runs one more case and says whether it fails. Returns the bracket and the extra
    (force, fails) points it tried.
    """
    order = np.argsort(forces_n)
    f = [float(forces_n[i]) for i in order]
    bad = [bool(fails[i]) for i in order]
    first = next((i for i, b in enumerate(bad) if b), None)
    monotonic = first is None or all(bad[first:])
    if first is None:
        return CriticalForce(below_n=f[-1], above_n=None, monotonic=True), []
    if first == 0:
        return CriticalForce(below_n=None, above_n=f[0], monotonic=monotonic), []
    lo, hi = f[first - 1], f[first]
    extra: list[tuple[float, bool]] = []
    for _ in range(refine):
        mid = math.sqrt(lo * hi)
        failed = probe(mid)
        extra.append((mid, failed))
        lo, hi = (lo, mid) if failed else (mid, hi)
    return CriticalForce(below_n=lo, above_n=hi, monotonic=monotonic), extra


@dataclass(frozen=True)
class SweepResult:
    """Residual shape error against press force for both models of one scene."""

    scene: str
    points: dict[str, list[tuple[float, Summary]]]
    """By variant: (force in N, summary), ascending force; the plain model's include the bisection."""
    critical: CriticalForce
    """Where the plain model stops recovering."""
    permanent_set_from_n: float | None
    """Smallest force tried after which the plain model keeps > 0.1 % shape error 4 s after release, N."""
    collapse_force_n: float | None
    """Smallest swept force at which the plain model turns inside out or diverges, N."""
    shape_preserving_critical: CriticalForce
    """The same bracket for the shape-preserving model, unrefined (usually: it recovers everywhere)."""


def force_sweep(
    scene: str,
    forces_n: Sequence[float] = DEFAULT_FORCES_N,
    overrides: Mapping[str, Any] | None = None,
    *,
    refine: int = 4,
    backend: str | None = None,
    log: Log | None = None,
) -> SweepResult:
    """Run both models at each force, then bisect the plain model's critical force."""
    base = dict(overrides or {})
    forces = sorted(float(f) for f in forces_n)

    def run(force: float, variants: Sequence[str]) -> PressReleaseResult:
        return run_press_release(
            scene, {**base, "press.force_n": force}, variants=variants, backend=backend, log=log
        )

    results = [run(f, VARIANTS) for f in forces]
    by: dict[str, dict[float, Summary]] = {v: {} for v in VARIANTS}
    for force, res in zip(forces, results, strict=True):
        for v in VARIANTS:
            by[v][force] = res.summaries[v]

    def probe(force: float) -> bool:
        summary = run(force, (PLAIN,)).summaries[PLAIN]
        by[PLAIN][force] = summary
        return not recovers(summary)

    plain_fails = [not recovers(by[PLAIN][f]) for f in forces]
    critical, _ = bisect_critical(forces, plain_fails, probe, refine=refine)
    sp_fails = [not recovers(by[SHAPE_PRESERVING][f]) for f in forces]
    sp_critical, _ = bisect_critical(forces, sp_fails, lambda _: True, refine=0)
    collapse = next((f for f in forces if collapsed(by[PLAIN][f])), None)
    permanent = next((f for f in sorted(by[PLAIN]) if permanent_set(by[PLAIN][f])), None)
    return SweepResult(
        scene=results[0].setup.name,
        points={v: sorted(by[v].items(), key=lambda p: p[0]) for v in VARIANTS},
        critical=critical,
        permanent_set_from_n=permanent,
        collapse_force_n=collapse,
        shape_preserving_critical=sp_critical,
    )


def registered_integrators() -> list[str]:
    """The study's integrators that are registered now, in table order (others appended)."""
    known = [name for name in INTEGRATOR_ORDER if name in INTEGRATORS]
    return known + sorted(set(INTEGRATORS) - set(known))


@dataclass(frozen=True)
class IntegratorRow:
    """One (integrator, step) run of the study."""

    integrator: str
    dt_s: float
    stable_dt_s: float
    """The stable-step estimate of this integrator for this model, s (inf if unbounded)."""
    backend: str
    """The backend that ran it ("numba" kernel or "numpy" reference)."""
    summary: Summary
    deviation: float | None
    """Largest RMS vertex distance from the reference run over the bounding radius (None if diverged)."""
    trace: Trace


@dataclass(frozen=True)
class IntegratorStudy:
    """The integrator table of one scene and model."""

    scene: str
    variant: str
    reference_integrator: str
    reference_dt_s: float
    reference: Trace
    rows: list[IntegratorRow]


def _deviation(trace: Trace, reference: Trace, radius_m: float) -> float | None:
    """Largest RMS vertex distance between two runs at their common sample times, over ``radius_m``."""
    if not trace.stable or trace.positions_m is None or reference.positions_m is None:
        return None
    ref_index = {round(t, 9): i for i, t in enumerate(reference.t_s)}
    pairs = [(i, ref_index[round(t, 9)]) for i, t in enumerate(trace.t_s) if round(t, 9) in ref_index]
    if not pairs:
        return None
    a = trace.positions_m[[i for i, _ in pairs]]
    b = reference.positions_m[[j for _, j in pairs]]
    rms = np.sqrt(np.mean(np.sum((a - b) ** 2, axis=2), axis=1))
    return float(np.max(rms) / radius_m)


def integrator_study(
    scene: str,
    integrators: Sequence[str] | None = None,
    dts_s: Sequence[float] = DEFAULT_DTS_S,
    overrides: Mapping[str, Any] | None = None,
    *,
    variant: str = SHAPE_PRESERVING,
    reference_dt_s: float | None = None,
    backend: str | None = None,
    log: Log | None = None,
) -> IntegratorStudy:
    """Run ``variant`` with each integrator at each step; compare with RK4 at a quarter of the finest step."""
    names = list(integrators) if integrators is not None else registered_integrators()
    ref_dt = min(dts_s) / 4.0 if reference_dt_s is None else reference_dt_s
    # Steps beyond the stable-step estimate are the point of the study: the scene must accept them.
    base = {
        **dict(overrides or {}),
        "simulation.allow_unstable_dt": True,
        "press.record_every_s": common_period_s([*dts_s, ref_dt]),
    }

    def run(integrator: str, dt: float) -> PressReleaseResult:
        changes = {**base, "simulation.integrator": integrator, "simulation.dt_s": dt}
        return run_press_release(
            scene, changes, variants=(variant,), backend=backend, keep_positions=True, log=log
        )

    press = load_scene(scene, overrides).press
    if press is not None:
        for dt in [*dts_s, ref_dt]:
            # A step that does not divide the press releases at another time: a different experiment.
            if abs(round(press.press_s / dt) * dt - press.press_s) > 1e-9 * press.press_s:
                raise ValueError(f"dt_s = {dt:g} s does not divide the press of {press.press_s:g} s")
    ref = run("rk4", ref_dt)
    model = ref.setup.model_for(variant)
    radius = model.bounding_radius
    rows = []
    for name in names:
        limit = stable_dt(model, name)
        for dt in dts_s:
            res = run(name, dt)
            trace = res.traces[variant]
            rows.append(
                IntegratorRow(
                    integrator=name,
                    dt_s=float(dt),
                    stable_dt_s=limit,
                    backend=res.setup.backend,
                    summary=res.summaries[variant],
                    deviation=_deviation(trace, ref.traces[variant], radius),
                    trace=trace,
                )
            )
    return IntegratorStudy(
        scene=ref.setup.name,
        variant=variant,
        reference_integrator="rk4",
        reference_dt_s=ref_dt,
        reference=ref.traces[variant],
        rows=rows,
    )
