"""Results of the speed/accuracy study: the CSV, ``tradeoff.md`` and ``stability_limits.md``."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from benchmarks.common import fmt_result, markdown_table, write_csv, write_text
from benchmarks.tradeoff.limits_report import mujoco_section, stability_markdown
from benchmarks.tradeoff.plot import plot
from benchmarks.tradeoff.presets import derive_presets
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


def _order(row: dict[str, Any]) -> tuple[Any, ...]:
    return (INTEGRATOR_ORDER.index(row["integrator"]), row["option"], -(row["dt_s"] or 0.0))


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
                fmt_result(r["dt_s"] * 1e6),
                fmt_result(r["richardson_error"]),
                fmt_result(best[(r["mesh_vertices"], r["stiffness"], r["workload"])]),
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
        out += [f"## {vertices} vertices, {stiffness} (ks = {fmt_result(cell[0]['ks'])} N/m)", ""]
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
                    fmt_result(any_row["dt_s"] * 1e3) if math.isfinite(any_row["dt_s"]) else "adaptive",
                    fmt_result(any_row["dt_over_estimate"]),
                    _cell_error(press),
                    _cell_error(reach),
                    fmt_result(sum(costs) / len(costs)) if costs else "-",
                    fmt_result(sum(cpus) / len(cpus)) if cpus else "-",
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
                    fmt_result(v["target"]),
                    v["integrator"],
                    fmt_result(v["fraction"]),
                    fmt_result(v["worst_error"]),
                    fmt_result(v["cost_mean"]),
                    fmt_result(v["cost_642_soft"]),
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
    return fmt_result(row["error"])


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
                fmt_result(r32["dt_over_estimate"]),
                fmt_result(r64["error"]),
                fmt_result(r32["error"]),
                fmt_result(r64["cpu_cost_s_per_sim_s"]),
                fmt_result(r32["cpu_cost_s_per_sim_s"]),
                fmt_result(r64["cpu_cost_s_per_sim_s"] / r32["cpu_cost_s_per_sim_s"], 2),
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
