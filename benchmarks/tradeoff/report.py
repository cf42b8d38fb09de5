"""Results of the speed/accuracy study: the CSV, ``tradeoff.md`` and ``stability_limits.md``."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from benchmarks.common import fmt_g, markdown_table, write_csv, write_text
from benchmarks.tradeoff.limits import BLOWUP_ENERGY_FACTOR, PERTURBATION_M
from benchmarks.tradeoff.plot import plot
from benchmarks.tradeoff.study import Study

INTEGRATOR_ORDER = (
    "explicit_euler",
    "semi_implicit_euler",
    "rk4",
    "implicit_euler",
    "adaptive_rk",
    "mujoco_euler",
    "mujoco_implicitfast",
    "mujoco_rk4",
)
CSV_FIELDS = (
    "mesh_vertices",
    "stiffness",
    "ks",
    "ks_shape",
    "dtype",
    "workload",
    "integrator",
    "option",
    "dt_s",
    "substeps",
    "fraction",
    "estimate_s",
    "dt_over_estimate",
    "dt_over_rk4_estimate",
    "error",
    "unstable",
    "note",
    "wall_s",
    "cpu_s",
    "cost_s_per_sim_s",
    "cpu_cost_s_per_sim_s",
    "evaluations",
    "reference_error",
)

PRESET_TARGETS = (("fast", 0.1), ("balanced", 0.01), ("accurate", 1e-4))
"""Worst-case error targets (over every mesh, stiffness and workload) the presets are chosen to meet."""


def _g(value: float, digits: int = 3) -> str:
    return fmt_g(value, digits, infinite="diverged")


def _order(row: dict[str, Any]) -> tuple[Any, ...]:
    return (INTEGRATOR_ORDER.index(row["integrator"]), row["option"], -(row["dt_s"] or 0.0))


PRESET_MAX_FRACTION = 0.9
"""A preset keeps at least 10 % below the estimate: the estimate is the linear limit at rest, and a
deformation stiffens the model (a step at 1.0 x had no margin left in the study)."""


def _geomean(values: list[float]) -> float:
    return math.exp(sum(math.log(v) for v in values) / len(values)) if values else math.nan


def derive_presets(rows: list[dict[str, Any]]) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """For each error target, the cheapest of our kernel schemes at a fraction (<= 0.9) of its estimate
    whose worst float64 error over every cell stays under it. Cost: the geometric mean CPU cost over
    the 162- and 642-vertex cells (three stiffness levels, both workloads), where every fraction ran."""
    by_fraction: dict[tuple[str, float], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        kernel = row["integrator"] in ("explicit_euler", "semi_implicit_euler", "rk4")
        if row["dtype"] != "float64" or not kernel or row["note"].startswith("skipped"):
            continue
        by_fraction[(row["integrator"], row["fraction"])].append(row)
    candidates = []
    for (integrator, frac), group in sorted(by_fraction.items()):
        worst = max(r["error"] for r in group)
        costs = [
            r["cpu_cost_s_per_sim_s"]
            for r in group
            if r["mesh_vertices"] in (162, 642) and math.isfinite(r["cpu_cost_s_per_sim_s"])
        ]
        soft = [
            r["cpu_cost_s_per_sim_s"] for r in group if r["mesh_vertices"] == 642 and r["stiffness"] == "soft"
        ]
        cells = len({(r["mesh_vertices"], r["stiffness"]) for r in group})
        if costs and soft:
            candidates.append((integrator, frac, worst, _geomean(costs), sum(soft) / len(soft), cells))
    lines = markdown_table(
        (
            "integrator",
            "fraction of estimate",
            "worst error (all cells)",
            "CPU cost, geometric mean 162 + 642, s/s",
            "CPU cost at 642 soft, s/s",
            "cells",
        ),
        (
            (c[0], _g(c[1]), _g(c[2]), _g(c[3]), _g(c[4]), c[5])
            for c in sorted(candidates, key=lambda c: c[3])
        ),
    )
    chosen = {}
    for name, target in PRESET_TARGETS:
        ok = [c for c in candidates if c[2] <= target and c[1] <= PRESET_MAX_FRACTION]
        if ok:
            best = min(ok, key=lambda c: c[3])
            chosen[name] = {
                "integrator": best[0],
                "fraction": best[1],
                "worst_error": best[2],
                "cost_mean": best[3],
                "cost_642_soft": best[4],
                "target": target,
            }
    return lines, chosen


def markdown(study: Study, command: str, info: dict[str, str]) -> list[str]:
    """The tables of tradeoff.md."""
    rows = study.rows
    out = [
        "# Speed against accuracy: integrators, steps, stiffness, mesh size, precision",
        "",
        f"Made by `{command}` (wall time {info.get('wall_time_of_study', '?')}).",
        "",
        "Machine: " + "; ".join(f"{k} {v}" for k, v in info.items() if k != "wall_time_of_study") + ".",
        "The machine is shared: absolute times carry noise; ratios measured side by side are what holds.",
        "",
        "**Error**: the largest RMS vertex distance to the reference over the samples (end of each 20 ms",
        "control period), divided by the reference's largest RMS displacement from rest: 0.01 = 1 % of",
        "the motion. *diverged* = the guard flagged the run (or the integrator gave up). **Cost**: seconds",
        "of stepping per simulated second (1 = real time), as wall time and as this process's CPU time.",
        "The machine was shared with other CPU-bound jobs during the run (see the load average), so wall",
        "times are inflated unevenly; CPU time is what a run costs on a free core (every run here is",
        "single-threaded), so the plot and the presets use it. Our explicit schemes run on the numba",
        "kernel; implicit Euler and adaptive RK on the NumPy reference (they have no kernel).",
        "",
        "**Reference**: RK4 at a step of 1/16 (162, 642 vertices), 1/8 (2562) or 1/4 (10242) of its",
        "stable-step estimate on the same mesh. Its own error is estimated by Richardson extrapolation",
        "against RK4 at twice that step (|x_2h - x_h| / 15, RK4 being 4th order):",
        "",
    ]
    best: dict[tuple[Any, ...], float] = defaultdict(lambda: math.inf)
    for r in rows:
        key = (r["mesh_vertices"], r["stiffness"], r["workload"])
        if r["dtype"] == "float64" and math.isfinite(r["error"]):
            best[key] = min(best[key], r["error"])
    out += markdown_table(
        (
            "vertices",
            "stiffness",
            "workload",
            "reference dt, us",
            "reference error (Richardson)",
            "smallest measured error",
        ),
        (
            (
                r["mesh_vertices"],
                r["stiffness"],
                r["workload"],
                _g(r["dt_s"] * 1e6),
                _g(r["richardson_error"]),
                _g(best[(r["mesh_vertices"], r["stiffness"], r["workload"])]),
            )
            for r in study.references
        ),
    )
    out += [
        "",
        "Grid: full step sweeps at 162 and 642 vertices for three stiffness levels (ks = 50, 500, 5000",
        "N/m, ks_shape = ks / 10, forces scaled with ks so every level dents alike); at 2562 vertices the",
        "soft material with fewer steps; at 10242 the soft material with a few steps and shorter workloads",
        "(0.1 s instead of 0.6 s each), no adaptive RK and no MuJoCo accuracy run (each would take minutes",
        "there). float32 at three steps of each kernel scheme at 162 and 642. Runs projected to exceed the",
        "per-run budget are stopped and shown as skipped in the CSV.",
        "",
    ]
    for (vertices, stiffness), cell in _cells(rows):
        out += [f"## {vertices} vertices, {stiffness} (ks = {_g(cell[0]['ks'])} N/m)", ""]
        table_rows = []
        pairs: dict[tuple[Any, ...], dict[str, dict[str, Any]]] = defaultdict(dict)
        for r in cell:
            if r["dtype"] == "float64":
                pairs[(r["integrator"], r["option"], r["substeps"])][r["workload"]] = r
        for (integ, option, _), by_wl in sorted(
            pairs.items(), key=lambda kv: _order(next(iter(kv[1].values())))
        ):
            any_row = next(iter(by_wl.values()))
            press, reach = by_wl.get("press"), by_wl.get("reach")
            costs = [r["cost_s_per_sim_s"] for r in by_wl.values() if math.isfinite(r["cost_s_per_sim_s"])]
            cpus = [
                r["cpu_cost_s_per_sim_s"] for r in by_wl.values() if math.isfinite(r["cpu_cost_s_per_sim_s"])
            ]
            table_rows.append(
                (
                    integ + (f" ({option})" if option else ""),
                    _g(any_row["dt_s"] * 1e3) if math.isfinite(any_row["dt_s"]) else "adaptive",
                    _g(any_row["dt_over_estimate"]),
                    _cell_error(press),
                    _cell_error(reach),
                    _g(sum(costs) / len(costs)) if costs else "-",
                    _g(sum(cpus) / len(cpus)) if cpus else "-",
                )
            )
        out += markdown_table(
            ("integrator", "dt, ms", "dt / estimate", "error press", "error reach", "wall, s/s", "CPU, s/s"),
            table_rows,
        )
        out.append("")
    out += _float32_table(rows)
    lines, chosen = derive_presets(rows)
    out += [
        "## Preset derivation",
        "",
        "Our kernel schemes at each fraction of their own stable-step estimate: the worst float64 error",
        "over every cell run (meshes, stiffness levels, both workloads) and the CPU cost (geometric mean",
        "over the 162- and 642-vertex cells, where every fraction ran; and on the soft 642-vertex",
        "sphere). A preset is the cheapest candidate at <= 0.9 x its estimate meeting its error target",
        "(fast 10 %, balanced 1 %, accurate 0.01 % of the motion):",
        "",
    ]
    out += lines
    out += [
        "",
        *markdown_table(
            (
                "preset",
                "target",
                "integrator",
                "fraction",
                "worst error",
                "CPU cost, mean 162 + 642, s/s",
                "CPU cost at 642 soft, s/s",
            ),
            (
                (
                    k,
                    _g(v["target"]),
                    v["integrator"],
                    _g(v["fraction"]),
                    _g(v["worst_error"]),
                    _g(v["cost_mean"]),
                    _g(v["cost_642_soft"]),
                )
                for k, v in chosen.items()
            ),
        ),
        "",
    ]
    out += mujoco_section(study)
    return out


def _cell_error(row: dict[str, Any] | None) -> str:
    if row is None:
        return "-"
    if row["note"].startswith("skipped"):
        return "skipped"
    return _g(row["error"])


def _cells(rows: list[dict[str, Any]]) -> list[tuple[tuple[int, str], list[dict[str, Any]]]]:
    cells: dict[tuple[int, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        cells[(r["mesh_vertices"], r["stiffness"])].append(r)
    levels = ("soft", "stiff", "very_stiff")
    return sorted(cells.items(), key=lambda kv: (kv[0][0], levels.index(kv[0][1])))


def _float32_table(rows: list[dict[str, Any]]) -> list[str]:
    index = {
        (r["mesh_vertices"], r["stiffness"], r["workload"], r["integrator"], r["substeps"], r["dtype"]): r
        for r in rows
    }
    table = []
    for key, r32 in index.items():
        if key[5] != "float32":
            continue
        r64 = index.get((*key[:5], "float64"))
        if r64 is None:
            continue
        table.append(
            (
                key[0],
                key[1],
                key[2],
                key[3],
                _g(r32["dt_over_estimate"]),
                _g(r64["error"]),
                _g(r32["error"]),
                _g(r64["cpu_cost_s_per_sim_s"]),
                _g(r32["cpu_cost_s_per_sim_s"]),
                _g(r64["cpu_cost_s_per_sim_s"] / r32["cpu_cost_s_per_sim_s"], 2),
            )
        )
    if not table:
        return []
    return [
        "## float32 against float64 (same run, same step)",
        "",
        *markdown_table(
            (
                "vertices",
                "stiffness",
                "workload",
                "integrator",
                "dt / estimate",
                "error f64",
                "error f32",
                "CPU cost f64",
                "CPU cost f32",
                "speed-up f32",
            ),
            table,
        ),
        "",
    ]


def mujoco_section(study: Study) -> list[str]:
    """MuJoCo's force check, speed and largest stable step beside ours."""
    if not study.mujoco:
        return ["## MuJoCo on the same model", "", "Not measured: MuJoCo is not importable.", ""]
    out = [
        "## MuJoCo on the same model (same run)",
        "",
        'The same mesh as a 1D `flexcomp type="direct"` (edges with stiffness ks and damping kd) and',
        "three slide joints per free vertex (stiffness ks_shape to the rest position, damping gamma), the",
        "lumped masses copied: its passive force matched our NumPy force to "
        + ", ".join(f"{_g(e, 2)} ({n} vertices)" for n, e in study.force_check)
        + " (relative).",
        "Divergence = `mjWARN_BADQACC` in `data.warning` (MuJoCo then resets silently), non-finite",
        "state, or energy x100.",
        "",
        "### Time per step at the same step (paper material, dt = 0.5 x our semi-implicit estimate)",
        "",
        "Microseconds per step, wall / CPU, each the best of three runs, all from rest:",
        "",
    ]

    def both(entry: dict[str, Any], key: str) -> str:
        return f"{_g(entry[key] * 1e6)} / {_g(entry[key + '_cpu'] * 1e6)}"

    out += markdown_table(
        (
            "vertices",
            "dt, ms",
            "ours semi-implicit (numba)",
            "ours RK4 (numba)",
            "ours RK4 (numpy)",
            "MuJoCo Euler",
            "MuJoCo RK4",
            "MuJoCo Euler / ours semi (CPU)",
            "MuJoCo RK4 / ours RK4 (CPU)",
        ),
        (
            (
                s["mesh_vertices"],
                _g(s["dt_s"] * 1e3),
                both(s, "semi_implicit_euler_numba"),
                both(s, "rk4_numba"),
                both(s, "rk4_numpy"),
                both(s, "mujoco_euler"),
                both(s, "mujoco_rk4"),
                _g(s["mujoco_euler_cpu"] / s["semi_implicit_euler_numba_cpu"], 2),
                _g(s["mujoco_rk4_cpu"] / s["rk4_numba_cpu"], 2),
            )
            for s in study.speed
        ),
    )
    out += [
        "",
        "Steps per second (CPU) are the inverse: "
        + "; ".join(
            f"{s['mesh_vertices']} vertices: ours semi-implicit"
            f" {1 / s['semi_implicit_euler_numba_cpu']:.3g}/s,"
            f" MuJoCo Euler {1 / s['mujoco_euler_cpu']:.3g}/s, ours RK4 {1 / s['rk4_numba_cpu']:.3g}/s,"
            f" MuJoCo RK4 {1 / s['mujoco_rk4_cpu']:.3g}/s"
            for s in study.speed
        )
        + ".",
        "",
        "### Largest stable step (642 vertices, bisection)",
        "",
    ]
    out += limits_table([r for r in study.limits if r["integrator"] != "implicit_euler"])
    out.append("")
    return out


def limits_table(limits: list[dict[str, Any]]) -> list[str]:
    """Measured limits beside the estimate."""
    return markdown_table(
        (
            "ks, N/m",
            "mass, kg",
            "omega_max, rad/s",
            "damping ratio",
            "integrator",
            "estimate (of)",
            "estimate, s",
            "measured limit, s",
            "measured / estimate",
        ),
        (
            (
                _g(r["ks"]),
                _g(r["total_mass_kg"]),
                _g(r["omega_max"], 4),
                _g(r["damping_ratio"], 3),
                r["integrator"],
                r["estimate_of"],
                _g(r["estimate_s"], 4),
                _g(r["measured_s"], 4),
                _g(r["ratio"], 3),
            )
            for r in limits
        ),
    )


def stability_markdown(study: Study, command: str, info: dict[str, str], steps: int) -> list[str]:
    """stability_limits.md."""
    out = [
        "# Stability limits: measured by bisection, beside `stable_dt`'s estimate",
        "",
        f"Made by `{command}`. Machine: {info.get('cpu', '?')}, {info.get('cores', '?')} cores.",
        "",
        "642-vertex sphere (r = 5 cm, base cap pinned), kd = 0.05 N s/m, gamma = 0.02 N s/m,",
        f"ks_shape = ks / 10. A trial runs {steps} steps from rest plus a seeded random displacement",
        f"of {PERTURBATION_M:g} m (linear regime) with no external force; it is unstable if the state ends",
        f"non-finite, flagged by the guard, or with energy above {BLOWUP_ENERGY_FACTOR:g}x the initial",
        "energy (MuJoCo: also `mjWARN_BADQACC`). Bisection in log step to 1 %; *measured* is the largest",
        "stable step found.",
        "MuJoCo's integrators are set beside the estimate of our corresponding scheme (Euler and",
        "implicitfast: semi-implicit Euler; RK4: RK4).",
        "",
    ]
    out += limits_table([r for r in study.limits if r["integrator"] != "implicit_euler"])
    out += [
        "",
        "Implicit Euler (no estimate: A-stable), run 50 steps at 1000x the semi-implicit estimate:",
        "",
    ]
    out += markdown_table(
        ("ks, N/m", "mass, kg", "step, s", "outcome"),
        (
            (
                _g(r["ks"]),
                _g(r["total_mass_kg"]),
                _g(r["measured_s"] if math.isfinite(r["measured_s"]) else r["unstable_at_s"], 4),
                "stable" if math.isfinite(r["measured_s"]) else "diverged",
            )
            for r in study.limits
            if r["integrator"] == "implicit_euler"
        ),
    )
    out.append("")
    return out


def write_all(out: Path, study: Study, command: str, info: dict[str, str], limit_steps: int) -> None:
    """Write the CSV, the two Markdown files and the plot under ``out``; print the tables."""
    write_csv(out / "tradeoff.csv", study.rows, CSV_FIELDS)
    md = markdown(study, command, info)
    write_text(out / "tradeoff.md", "\n".join(md) + "\n")
    st = stability_markdown(study, command, info, limit_steps)
    write_text(out / "stability_limits.md", "\n".join(st) + "\n")
    plot(out / "tradeoff_pareto.png", study.rows)
    print("\n".join(md))
    print("\n".join(st))
