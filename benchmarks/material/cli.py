"""The ``python -m benchmarks.material`` command: refinement study and anchor cost, one results file.

Refinement: the press_sphere scene (base pinned, a press over the top cap) on icospheres of 162, 642 and
2562 vertices, the same scene constants each time, pressed with ``--force`` N for ``--press-s`` s
(held to equilibrium: the table shows the largest speed left); the dent is the mean displacement of the
pressed vertices along the press (as the paper reproduction measures it). ``raw`` keeps the paper's
per-edge and per-vertex constants; ``per_unit`` spreads the same material per unit area
(``[material] constants``). Anchor cost: RK4 substeps of the stomach scene, world against
shape-matched anchors, interleaved in one run (the ratio is what holds on a shared machine).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (
    RESULTS,
    Trial,
    add_output_args,
    command_line,
    describe_machine,
    interleave,
    load_average,
    log,
    markdown_table,
    output_dir,
    write_csv,
    write_text,
)
from cavity_env.experiments.press_release import press_setup
from cavity_env.physics import Control, Simulator
from cavity_env.scene import build_scene, load_scene

SUBDIVISIONS = (2, 3, 4)
"""Icosphere levels of the refinement study: 162, 642 and 2562 vertices."""

CONSTANTS = ("raw", "per_unit")

AGREEMENT = 0.10
"""The target: dents on every mesh within 10 % of each other (largest over smallest, minus 1)."""


def dent_under_refinement(
    subdivisions: Sequence[int], force_n: float, press_s: float, anchor: str
) -> list[dict[str, Any]]:
    """One row per (constants, mesh): the dent at the end of a held press, and what it took."""
    rows: list[dict[str, Any]] = []
    for constants in CONSTANTS:
        for level in subdivisions:
            overrides = {
                "mesh.params.subdivisions": level,
                "material.constants": constants,
                "material.anchor": anchor,
                "press.force_n": force_n,
            }
            probe = build_scene(
                load_scene("press_sphere", {**overrides, "simulation.allow_unstable_dt": True})
            )
            # the scene's step where it is stable, else half the estimate (a finer mesh is stiffer per mass)
            dt_s = min(probe.scene.simulation.dt_s, 0.5 * probe.stable_dt_s)
            built = build_scene(load_scene("press_sphere", {**overrides, "simulation.dt_s": dt_s}))
            setup = press_setup(built, backend="numba")
            model = built.model
            sim = Simulator(model, dt_s=setup.dt_s, substeps=round(press_s / setup.dt_s), integrator="rk4")
            started = time.perf_counter()
            state = sim.advance(model.state(), Control(setup.f_ext()))
            wall = time.perf_counter() - started
            moved = state.x[0, setup.patch] - model.rest_positions[setup.patch]
            dent = float(np.mean(moved @ setup.direction))
            row = {
                "constants": constants,
                "vertices": model.n_vertices,
                "dent_mm": 1e3 * dent,
                "max_speed_mm_s": 1e3 * float(np.max(np.linalg.norm(state.v[0], axis=1))),
                "dt_s": setup.dt_s,
                "stable_dt_s": built.stable_dt_s,
                "wall_s": wall,
            }
            log(f"{constants:8s} {model.n_vertices:5d} vertices: dent {row['dent_mm']:.4g} mm ({wall:.1f} s)")
            rows.append(row)
    return rows


def spread(rows: list[dict[str, Any]], constants: str) -> float:
    """Largest over smallest dent of one kind of constants, minus 1."""
    dents = [float(r["dent_mm"]) for r in rows if r["constants"] == constants]
    return max(dents) / min(dents) - 1.0


def anchor_cost(substeps: int, rounds: int) -> list[dict[str, Any]]:
    """Time per RK4 substep of the stomach scene (one environment, the kernel), per anchor, interleaved."""
    trials, names = [], []
    for anchor in ("world", "shape_matched"):
        built = build_scene(load_scene("stomach", {"material.anchor": anchor}))
        model = built.model
        sim = Simulator(model, dt_s=built.scene.simulation.dt_s, substeps=substeps, integrator="rk4")
        rng = np.random.default_rng(0)
        start = model.state()
        start.x += 0.01 * model.bounding_radius * rng.standard_normal(start.x.shape)
        start.x[:, model.pinned] = model.rest_positions[model.pinned]
        push = np.zeros_like(start.x)
        push[0, ~model.pinned, 1] = 0.5 / int((~model.pinned).sum())
        control = Control(push)
        sim.advance(start.copy(), control)  # compile

        def run(sim: Simulator = sim, start: object = start, control: Control = control) -> None:
            sim.advance(start.copy(), control)  # type: ignore[attr-defined]

        trials.append(Trial(run, units=substeps))
        names.append((anchor, model.n_vertices))
    timings = interleave(trials, rounds)
    base, base_cpu, base_median = timings[0].best_s, timings[0].cpu_s, timings[0].median_s
    return [
        {
            "anchor": anchor,
            "vertices": n,
            "best_us_per_substep": 1e6 * t.best_s,
            "median_us_per_substep": 1e6 * t.median_s,
            "ratio_to_world": t.best_s / base,
            "best_cpu_us_per_substep": 1e6 * t.cpu_s,
            "cpu_ratio_to_world": t.cpu_s / base_cpu,
            "median_ratio_to_world": t.median_s / base_median,
        }
        for (anchor, n), t in zip(names, timings, strict=True)
    ]


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Dent against vertex count, one line per kind of constants."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=120)
    for constants, marker in zip(CONSTANTS, "os", strict=True):
        mine = [r for r in rows if r["constants"] == constants]
        ax.plot([r["vertices"] for r in mine], [r["dent_mm"] for r in mine], marker=marker, label=constants)
    ax.set_xscale("log")
    ax.set_xlabel("vertices")
    ax.set_ylabel("dent (mm)")
    ax.set_title("press_sphere: dent under a held press, same constants")
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    log(f"wrote {path}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run both studies and write ``material.md``, the CSVs and the plot."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.material", description=__doc__)
    add_output_args(parser, RESULTS, "two meshes, a 0.2 s press, a few timing rounds")
    parser.add_argument("--force", type=float, default=0.5, help="press force, N (default %(default)s)")
    parser.add_argument("--press-s", type=float, default=3.0, help="press held for, s (default %(default)s)")
    parser.add_argument(
        "--rounds", type=int, default=40, help="interleaved timing rounds (default %(default)s)"
    )
    args = parser.parse_args(argv)
    argv = list(argv) if argv is not None else []
    out = output_dir(args, RESULTS, "material")
    load_start = load_average()
    levels = SUBDIVISIONS[:2] if args.quick else SUBDIVISIONS
    press_s = 0.2 if args.quick else args.press_s
    refine = dent_under_refinement(levels, args.force, press_s, "world")
    matched = dent_under_refinement(levels[-1:], args.force, press_s, "shape_matched")
    cost = anchor_cost(substeps=12 if args.quick else 120, rounds=3 if args.quick else args.rounds)
    ref_fields = ["constants", "vertices", "dent_mm", "max_speed_mm_s", "dt_s", "stable_dt_s", "wall_s"]
    write_csv(out / "material_refinement.csv", refine, ref_fields, decimals=6)
    cost_fields = [
        "anchor",
        "vertices",
        "best_us_per_substep",
        "median_us_per_substep",
        "best_cpu_us_per_substep",
        "ratio_to_world",
        "median_ratio_to_world",
        "cpu_ratio_to_world",
    ]
    write_csv(out / "material_anchor.csv", cost, cost_fields, decimals=4)
    plot(refine, out / "material_refinement.png")
    lines = [
        "# Material: mesh independence and shape-matched anchors",
        "",
        f"Made by `{command_line('benchmarks.material', argv)}`. {describe_machine(load_start)}.",
        "",
        f"## Dent under refinement ({args.force:g} N held {press_s:g} s, press_sphere, world anchors)",
        "",
        *markdown_table(
            ("constants", "vertices", "dent (mm)", "largest speed left (mm/s)", "dt (s)", "stable dt (s)"),
            [
                (
                    r["constants"],
                    r["vertices"],
                    f"{r['dent_mm']:.4g}",
                    f"{r['max_speed_mm_s']:.2g}",
                    f"{r['dt_s']:g}",
                    f"{r['stable_dt_s']:.3g}",
                )
                for r in refine
            ],
        ),
        "",
        *(
            f"- {c}: the dents spread by {100 * spread(refine, c):.1f} % (largest / smallest - 1; target"
            f" {100 * AGREEMENT:.0f} % for per_unit)."
            for c in CONSTANTS
        ),
        "",
        "Shape-matched anchors on the finest mesh, same press: "
        + ", ".join(f"{r['constants']} {r['dent_mm']:.4g} mm" for r in matched)
        + ": deeper than with world anchors, since the virtual nodes follow the fit of the pressed"
        " shape (its centroid moves and turns with the dent), so they resist only what is not rigid.",
        "",
        "## Cost of shape-matched anchors (stomach, RK4, one environment, kernel, interleaved)",
        "",
        *markdown_table(
            (
                "anchor",
                "vertices",
                "best us/substep",
                "median us/substep",
                "best CPU us/substep",
                "best / world",
                "median / world",
                "CPU / world",
            ),
            [
                (
                    r["anchor"],
                    r["vertices"],
                    f"{r['best_us_per_substep']:.1f}",
                    f"{r['median_us_per_substep']:.1f}",
                    f"{r['best_cpu_us_per_substep']:.1f}",
                    f"{r['ratio_to_world']:.3f}",
                    f"{r['median_ratio_to_world']:.3f}",
                    f"{r['cpu_ratio_to_world']:.3f}",
                )
                for r in cost
            ],
        ),
        "",
    ]
    write_text(out / "material.md", "\n".join(lines))
    return 0
