"""Stability limits and the MuJoCo comparison: `stability_limits.md` and a section of `tradeoff.md`."""

from __future__ import annotations

import math
from typing import Any

from benchmarks.common import fmt_result, markdown_table
from benchmarks.tradeoff.limits import BLOWUP_ENERGY_FACTOR, PERTURBATION_M
from benchmarks.tradeoff.study import Study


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
        + ", ".join(f"{fmt_result(e, 2)} ({n} vertices)" for n, e in study.force_check)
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
        return f"{fmt_result(entry[key] * 1e6)} / {fmt_result(entry[key + '_cpu'] * 1e6)}"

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
                fmt_result(s["dt_s"] * 1e3),
                both(s, "semi_implicit_euler_numba"),
                both(s, "rk4_numba"),
                both(s, "rk4_numpy"),
                both(s, "mujoco_euler"),
                both(s, "mujoco_rk4"),
                fmt_result(s["mujoco_euler_cpu"] / s["semi_implicit_euler_numba_cpu"], 2),
                fmt_result(s["mujoco_rk4_cpu"] / s["rk4_numba_cpu"], 2),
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
                fmt_result(r["ks"]),
                fmt_result(r["total_mass_kg"]),
                fmt_result(r["omega_max"], 4),
                fmt_result(r["damping_ratio"], 3),
                r["integrator"],
                r["estimate_of"],
                fmt_result(r["estimate_s"], 4),
                fmt_result(r["measured_s"], 4),
                fmt_result(r["ratio"], 3),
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
                fmt_result(r["ks"]),
                fmt_result(r["total_mass_kg"]),
                fmt_result(r["measured_s"] if math.isfinite(r["measured_s"]) else r["unstable_at_s"], 4),
                "stable" if math.isfinite(r["measured_s"]) else "diverged",
            )
            for r in study.limits
            if r["integrator"] == "implicit_euler"
        ),
    )
    out.append("")
    return out
