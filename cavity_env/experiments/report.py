"""Tables (markdown), CSV files and JSON summaries of the press-release experiment and its studies."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cavity_env.experiments.press_release import (
    PLAIN,
    SHAPE_PRESERVING,
    VARIANTS,
    PressReleaseResult,
)
from cavity_env.experiments.studies import (
    PERMANENT_SET,
    IntegratorStudy,
    SweepResult,
    collapsed,
    permanent_set,
    recovers,
)
from cavity_env.experiments.summary import Summary, summary_dict

LABELS = {PLAIN: "plain (a)", SHAPE_PRESERVING: "shape-preserving (b)"}
"""Row labels: the paper's figure 2 (a) without and (b) with shape-preserving springs."""


def _pct(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    return f"{100.0 * value:.3g} %"


def _num(value: float | None, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    return f"{value * scale:.{digits}g}"


def _recovery(summary: Summary) -> str:
    return "never" if summary.recovery_time_s is None else f"{summary.recovery_time_s:.3f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


SUMMARY_HEADER = (
    "model",
    "dent at end of press (mm)",
    "dent change, last 0.5 s of press",
    "residual shape error 1 s after release",
    "residual shape error 4 s after release",
    "min volume ratio",
    "recovery to < 1 % (s after release)",
    "stable",
)


def summary_rows(summary: Summary, label: str) -> list[str]:
    """One row of :data:`SUMMARY_HEADER`."""
    return [
        label,
        _num(summary.dent_depth_end_of_press_m, 1e3),
        _pct(summary.dent_change_last_0_5s),
        _pct(summary.residual_shape_error_1s),
        _pct(summary.residual_shape_error_4s),
        _num(summary.min_volume_ratio),
        _recovery(summary),
        "yes" if summary.stable else f"no (t = {summary.unstable_at_s:.3f} s)",
    ]


def summary_table(result: PressReleaseResult) -> str:
    """Markdown table of both models' summary figures."""
    rows = [summary_rows(result.summaries[v], LABELS[v]) for v in VARIANTS if v in result.summaries]
    return _table(SUMMARY_HEADER, rows)


def setup_line(result: PressReleaseResult) -> str:
    """One line naming the scene, force, timing and integrator."""
    s = result.setup
    return (
        f"scene {s.name}: {s.model.n_vertices} vertices ({int(s.model.pinned.sum())} pinned), press"
        f" {s.force_n:g} N over {len(s.patch)} vertices for {s.release_s:g} s, run to"
        f" {s.total_steps * s.dt_s:g} s; {s.integrator} at dt = {s.dt_s * 1e3:g} ms ({s.backend});"
        + (" on a support plane under the pinned cap;" if s.model.planes is not None else "")
        + f" shape error in units of the bounding radius {s.model.bounding_radius * 1e3:.3g} mm"
    )


def summary_json(result: PressReleaseResult, **extra: Any) -> dict[str, Any]:
    """The machine-readable summary: ``{"scenario", "models": {"plain": F, "shape_preserving": F}, ...}``."""
    s = result.setup
    return {
        "scenario": s.name,
        "models": {v: summary_dict(result.summaries[v]) for v in VARIANTS if v in result.summaries},
        "force_n": s.force_n,
        "press_s": s.release_s,
        "duration_s": s.total_steps * s.dt_s,
        "dt_s": s.dt_s,
        "integrator": s.integrator,
        "backend": s.backend,
        "n_vertices": s.model.n_vertices,
        "n_pinned": int(s.model.pinned.sum()),
        "n_patch": len(s.patch),
        "support": s.model.planes is not None,
        "bounding_radius_m": s.model.bounding_radius,
        **extra,
    }


def write_timeseries_csv(result: PressReleaseResult, path: Path) -> Path:
    """Both models' time series side by side, one row per sample time."""
    variants = [v for v in VARIANTS if v in result.traces]
    traces = [result.traces[v] for v in variants]
    fields = (
        "shape_error",
        "volume_ratio",
        "dent_depth_m",
        "kinetic_energy_j",
        "potential_energy_j",
        "energy_j",
    )
    header = ["t_s"]
    for v in variants:
        header += [f"{v}_{f}" for f in fields] + [f"{v}_momentum_{c}_kg_m_s" for c in "xyz"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(header)
        for k, t in enumerate(traces[0].t_s):
            row: list[str] = [f"{t:.6g}"]
            for tr in traces:
                row += [f"{getattr(tr, f)[k]:.9g}" for f in fields]
                row += [f"{m:.9g}" for m in tr.momentum_kg_m_s[k]]
            out.writerow(row)
    return path


def sweep_table(result: SweepResult) -> str:
    """Markdown table: residual shape error 4 s after release against force, both models."""
    rows = []
    sp = dict(result.points[SHAPE_PRESERVING])
    for force, plain in result.points[PLAIN]:
        other = sp.get(force)
        rows.append(
            [
                f"{force:.4g}",
                _pct(plain.residual_shape_error_4s),
                _num(plain.min_volume_ratio),
                _recovery(plain),
                _outcome(plain),
                _pct(other.residual_shape_error_4s) if other else "(bisection)",
                _pct(other.shape_error_end_of_press) if other else "",
                _recovery(other) if other else "",
            ]
        )
    header = (
        "force (N)",
        "plain: residual 4 s",
        "plain: min volume ratio",
        "plain: recovery (s)",
        "plain: outcome",
        "shape-preserving: residual 4 s",
        "shape-preserving: shape error at end of press",
        "shape-preserving: recovery (s)",
    )
    return _table(header, rows)


def _outcome(summary: Summary) -> str:
    if collapsed(summary):
        return "collapsed (inside out)"
    if not recovers(summary):
        return "stuck (≥ 1 %)"
    return f"set (> {100 * PERMANENT_SET:g} %)" if permanent_set(summary) else "recovers"


def critical_table(results: Sequence[SweepResult]) -> str:
    """Markdown table of the critical force of each scene."""
    rows = []
    for r in results:
        c, sp = r.critical, r.shape_preserving_critical
        smallest = r.points[PLAIN][0][0]
        bracket = f"{_num(c.below_n, digits=3)} – {_num(c.above_n, digits=3)}"
        # At the smallest force tried, "from" only bounds the onset from above.
        permanent = _num(r.permanent_set_from_n)
        if r.permanent_set_from_n == smallest:
            permanent = f"≤ {permanent} (smallest tried)"
        sp_text = "recovers at every force tried" if sp.above_n is None else f"fails from {sp.above_n:.3g} N"
        rows.append(
            [
                r.scene,
                _num(c.estimate_n, digits=3),
                bracket,
                permanent,
                _num(r.collapse_force_n),
                sp_text,
                "yes" if c.monotonic else "no",
            ]
        )
    header = (
        "scene",
        "plain: critical force (N)",
        "bracket (N): recovers – stays deformed",
        f"plain: permanent set > {100 * PERMANENT_SET:g} % from (N)",
        "plain: collapses (inside out) from (N)",
        "shape-preserving",
        "monotonic in force",
    )
    return _table(header, rows)


def write_sweep_csv(results: Sequence[SweepResult], path: Path) -> Path:
    """One row per (scene, model, force) of the sweeps."""
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = list(summary_dict(results[0].points[PLAIN][0][1]))
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["scene", "model", "force_n", *keys])
        for r in results:
            for v in VARIANTS:
                for force, s in r.points[v]:
                    d = summary_dict(s)
                    out.writerow([r.scene, v, f"{force:.6g}", *("" if d[k] is None else d[k] for k in keys)])
    return path


INTEGRATOR_HEADER = (
    "integrator",
    "dt (ms)",
    "stable-step estimate (ms)",
    "stable",
    "max deviation from reference",
    "dent at end of press (mm)",
    "residual 1 s",
    "recovery (s)",
    "wall (s), backend",
)


def integrator_table(study: IntegratorStudy) -> str:
    """Markdown table of the integrator study."""
    rows = []
    for row in study.rows:
        s = row.summary
        limit = "∞" if math.isinf(row.stable_dt_s) else f"{row.stable_dt_s * 1e3:.3g}"
        beyond = " (beyond)" if row.dt_s > row.stable_dt_s else ""
        rows.append(
            [
                row.integrator,
                f"{row.dt_s * 1e3:g}{beyond}",
                limit,
                "yes" if s.stable else f"no: diverged at {s.unstable_at_s:.3f} s",
                _pct(row.deviation),
                _num(s.dent_depth_end_of_press_m, 1e3),
                _pct(s.residual_shape_error_1s),
                _recovery(s),
                f"{s.wall_s:.2f}, {row.backend}",
            ]
        )
    return _table(INTEGRATOR_HEADER, rows)


def write_integrator_csv(study: IntegratorStudy, path: Path) -> Path:
    """One row per (integrator, step) of the study."""
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = list(summary_dict(study.rows[0].summary))
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["scene", "model", "integrator", "backend", "dt_s", "stable_dt_s", "deviation", *keys])
        for row in study.rows:
            d = summary_dict(row.summary)
            dev = "" if row.deviation is None else f"{row.deviation:.6g}"
            values = ("" if d[k] is None else d[k] for k in keys)
            out.writerow(
                [study.scene, study.variant, row.integrator, row.dt_s, row.stable_dt_s, dev, *values]
            )
    return path
