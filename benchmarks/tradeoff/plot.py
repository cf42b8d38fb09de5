"""The Pareto plot of the speed/accuracy study: error against CPU cost, one curve per step sweep."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

COLORS = {
    "explicit_euler": "tab:red",
    "semi_implicit_euler": "tab:orange",
    "rk4": "tab:blue",
    "implicit_euler": "tab:green",
    "adaptive_rk": "tab:purple",
    "mujoco_euler": "tab:brown",
    "mujoco_implicitfast": "tab:pink",
    "mujoco_rk4": "tab:gray",
}
MARKERS = {162: "o", 642: "s", 2562: "^", 10242: "D"}


def plot(path: Path, rows: list[dict[str, Any]]) -> None:
    """Pareto plot: error against cost, one curve per integrator, mesh size as marker."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    levels = [lvl for lvl in ("soft", "stiff", "very_stiff") if any(r["stiffness"] == lvl for r in rows)]
    fig, axes = plt.subplots(2, len(levels), figsize=(5.2 * len(levels), 8.5), squeeze=False, sharey=True)
    for i, workload in enumerate(("press", "reach")):
        for j, level in enumerate(levels):
            ax = axes[i][j]
            curves: dict[tuple[Any, ...], list[tuple[float, float]]] = defaultdict(list)
            for r in rows:
                ok = math.isfinite(r["error"]) and math.isfinite(r["cpu_cost_s_per_sim_s"])
                if r["workload"] == workload and r["stiffness"] == level and r["dtype"] == "float64" and ok:
                    curves[(r["integrator"], r["mesh_vertices"])].append(
                        (r["cpu_cost_s_per_sim_s"], max(r["error"], 1e-16))
                    )
            for (integ, n), pts in sorted(curves.items()):
                pts.sort()
                style = "--" if integ.startswith("mujoco") else "-"
                ax.plot(
                    *zip(*pts, strict=True),
                    style,
                    color=COLORS[integ],
                    marker=MARKERS.get(n, "x"),
                    markersize=4,
                    linewidth=1,
                )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.grid(True, which="major", alpha=0.3)
            ax.set_title(f"{workload}, {level}")
            if i == 1:
                ax.set_xlabel("cost: CPU s per simulated s")
            if j == 0:
                ax.set_ylabel("error: RMS distance / RMS motion")
    handles = [
        Line2D([], [], color=c, label=k, linestyle="--" if k.startswith("mujoco") else "-")
        for k, c in COLORS.items()
        if any(r["integrator"] == k for r in rows)
    ]
    handles += [
        Line2D([], [], color="k", marker=m, linestyle="", label=f"{n} vertices")
        for n, m in MARKERS.items()
        if any(r["mesh_vertices"] == n for r in rows)
    ]
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=8)
    fig.suptitle("Error against cost (diverged runs omitted; each curve is one step sweep)")
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)
