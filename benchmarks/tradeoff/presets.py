"""Which of our kernel schemes, at which fraction of its stable-step estimate, each preset should be.

Read from the study's rows: ``cavity_env.physics.presets`` quotes the figures of the committed run.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

from benchmarks.common import fmt_result, markdown_table

PRESET_TARGETS = (("fast", 0.1), ("balanced", 0.01), ("accurate", 1e-4))
"""Worst-case error targets (over every mesh, stiffness and workload) the presets are chosen to meet."""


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
            (c[0], fmt_result(c[1]), fmt_result(c[2]), fmt_result(c[3]), fmt_result(c[4]), c[5])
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
