"""The ``python -m benchmarks.material`` command: refinement study and anchor cost, one results file.

Refinement: the press_sphere scene (base pinned, a press over the top cap) on icospheres of 162, 642 and
2562 vertices, the same scene constants each time, pressed with ``--force`` N for ``--press-s`` s
(held to equilibrium: the table shows the largest speed left); the dent is the mean displacement of the
pressed vertices along the press (as the paper reproduction measures it). ``raw`` keeps the paper's
per-edge and per-vertex constants; ``per_unit`` spreads the same material per unit area
(``[material] constants``). Two more views of the same question: the linear response (the press's
limit as its force goes to zero, solved from the rest stiffness), under the vertex press and under a
fixed pressure (the force over the smooth cap's area, put on each patch vertex by its area, so that a
mesh whose cap rows fall elsewhere is not pressed harder), and the dent per newton of the per-unit
material against the press force, which shows where each mesh leaves the linear regime; and the held
press with the bending term (``[terms] bending``, the wall's plate rigidity), solved for its static
equilibrium by L-BFGS on the potential energy (the bending term runs on the NumPy reference only,
where a 3 s time-stepped hold of the 2562-vertex mesh takes minutes; the solver's result without
bending agrees with the time-stepped dents to 0.5 %, and its largest force residual is stated).
Anchor cost:
RK4 substeps of the stomach scene, world against shape-matched anchors, interleaved in one run (the
ratio is what holds on a shared machine).
"""

from __future__ import annotations

import argparse
import dataclasses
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
from cavity_env.experiments.trace import PressSetup
from cavity_env.physics import Control, Simulator
from cavity_env.physics.jacobians import linear_static_response
from cavity_env.scene import BuiltScene, build_scene, load_scene

SUBDIVISIONS = (2, 3, 4)
"""Icosphere levels of the refinement study: 162, 642 and 2562 vertices."""

CONSTANTS = ("raw", "per_unit")

AGREEMENT = 0.10
"""The target: dents on every mesh within 10 % of each other (largest over smallest, minus 1)."""

LOADS = ("vertex", "pressure")
"""How the press is spread: ``force / P`` on each of the P patch vertices (the experiment's press), or
a fixed pressure, ``force`` over the smooth sphere's cap area, times each patch vertex's area."""

SWEEP_N = (0.005, 0.05, 0.1, 0.2)
"""Press forces of the per-unit force sweep, N, beside ``--force``."""


def _built(level: int, constants: str, anchor: str, force_n: float) -> BuiltScene:
    """press_sphere on icosphere ``level``: the scene's step where it is stable, else half the estimate
    (a finer mesh is stiffer per mass)."""
    overrides = {
        "mesh.params.subdivisions": level,
        "material.constants": constants,
        "material.anchor": anchor,
        "press.force_n": force_n,
    }
    probe = build_scene(load_scene("press_sphere", {**overrides, "simulation.allow_unstable_dt": True}))
    dt_s = min(probe.scene.simulation.dt_s, 0.5 * probe.stable_dt_s)
    return build_scene(load_scene("press_sphere", {**overrides, "simulation.dt_s": dt_s}))


def press_load(built: BuiltScene, setup: PressSetup, load: str) -> np.ndarray:
    """The press forces (N, 3) of ``load`` (one of :data:`LOADS`) at the scene's press force: the
    scene's own press, or ``[press] load = "pressure"`` at the force over the smooth cap's area."""
    if load == "vertex":
        return setup.f_ext()[0]
    press = built.scene.press
    assert press is not None
    radius = float(built.scene.mesh.params["radius_m"])
    cap_area = press.patch_fraction * 4.0 * np.pi * radius**2  # a cap's area is its height's share
    pressed = dataclasses.replace(press, load="pressure", pressure_pa=setup.force_n / cap_area)
    return press_setup(
        dataclasses.replace(built, scene=dataclasses.replace(built.scene, press=pressed))
    ).f_ext()[0]


def static_dent(built: BuiltScene, setup: PressSetup, f: np.ndarray) -> tuple[float, float]:
    """The dent (mean patch displacement along the press, m) at the static equilibrium under ``f``
    (N, 3), and the largest force residual there, N: L-BFGS on ``potential energy - f . x`` over the
    free vertices, from rest (every term of a press_sphere model is conservative but the damping)."""
    import scipy.optimize as so

    from cavity_env.physics.diagnostics import potential_energy
    from cavity_env.physics.forces import total_force

    model = built.model
    free = ~np.asarray(model.pinned)
    rest = model.rest_positions.astype(np.float64)

    def energy(q: np.ndarray) -> tuple[float, np.ndarray]:
        x = rest.copy()
        x[free] = q.reshape(-1, 3)
        e = float(potential_energy(model, x[None])[0]) - float(np.sum(f * x))
        grad = -(total_force(model, x[None], np.zeros((1, *x.shape)))[0] + f)
        return e, grad[free].reshape(-1)

    options = {"maxiter": 20000, "maxcor": 30, "gtol": 1e-12, "ftol": 1e-15}
    found = so.minimize(energy, rest[free].reshape(-1), jac=True, method="L-BFGS-B", options=options)
    x = rest.copy()
    x[free] = found.x.reshape(-1, 3)
    dent = float(np.mean((x - rest)[setup.patch] @ setup.direction))
    return dent, float(np.abs(energy(found.x)[1]).max())


def bending_dents(subdivisions: Sequence[int], force_n: float) -> list[dict[str, Any]]:
    """One row per (bending, load, mesh): the per-unit held press's static dent at ``force_n`` N."""
    rows: list[dict[str, Any]] = []
    for bending in (False, True):
        for load in LOADS:
            for level in subdivisions:
                overrides = {
                    "mesh.params.subdivisions": level,
                    "material.constants": "per_unit",
                    "terms.bending": bending,
                    "press.force_n": force_n,
                    "simulation.allow_unstable_dt": True,  # no time step is taken
                }
                built = build_scene(load_scene("press_sphere", overrides))
                setup = press_setup(built, backend="numpy")
                started = time.perf_counter()
                dent, residual = static_dent(built, setup, press_load(built, setup, load))
                wall = time.perf_counter() - started
                rows.append(
                    {
                        "bending": bending,
                        "load": load,
                        "vertices": built.model.n_vertices,
                        "dent_mm": 1e3 * dent,
                        "residual_n": residual,
                        "rigidity_n_m": built.model.bending_rigidity if bending else 0.0,
                        "wall_s": wall,
                    }
                )
                log(
                    f"static, bending {bending}, {load:8s} {built.model.n_vertices:5d} vertices:"
                    f" dent {1e3 * dent:.4g} mm (residual {residual:.1e} N, {wall:.1f} s)"
                )
    return rows


def linear_dents(subdivisions: Sequence[int], force_n: float) -> list[dict[str, Any]]:
    """One row per (constants, load, mesh): the dent of the linear response, at ``force_n`` N."""
    rows: list[dict[str, Any]] = []
    for constants in CONSTANTS:
        for load in LOADS:
            for level in subdivisions:
                built = _built(level, constants, "world", force_n)
                setup = press_setup(built, backend="numba")
                f = press_load(built, setup, load)
                moved = linear_static_response(built.model, f)[setup.patch] @ setup.direction
                rows.append(
                    {
                        "constants": constants,
                        "load": load,
                        "vertices": built.model.n_vertices,
                        "dent_mm": 1e3 * float(np.mean(moved)),
                        "total_force_n": float(np.sum(f @ setup.direction)),
                    }
                )
    return rows


def dent_under_refinement(
    subdivisions: Sequence[int],
    force_n: float,
    press_s: float,
    anchor: str,
    constants: Sequence[str] = CONSTANTS,
) -> list[dict[str, Any]]:
    """One row per (constants, mesh): the dent at the end of a held press, and what it took."""
    rows: list[dict[str, Any]] = []
    for kind in constants:
        for level in subdivisions:
            built = _built(level, kind, anchor, force_n)
            setup = press_setup(built, backend="numba")
            model = built.model
            sim = Simulator(model, dt_s=setup.dt_s, substeps=round(press_s / setup.dt_s), integrator="rk4")
            started = time.perf_counter()
            state = sim.advance(model.state(), Control(setup.f_ext()))
            wall = time.perf_counter() - started
            moved = state.x[0, setup.patch] - model.rest_positions[setup.patch]
            dent = float(np.mean(moved @ setup.direction))
            row = {
                "constants": kind,
                "vertices": model.n_vertices,
                "force_n": force_n,
                "dent_mm": 1e3 * dent,
                "max_speed_mm_s": 1e3 * float(np.max(np.linalg.norm(state.v[0], axis=1))),
                "dt_s": setup.dt_s,
                "stable_dt_s": built.stable_dt_s,
                "wall_s": wall,
            }
            log(
                f"{kind:8s} {model.n_vertices:5d} vertices, {force_n:g} N:"
                f" dent {row['dent_mm']:.4g} mm ({wall:.1f} s)"
            )
            rows.append(row)
    return rows


def spread(rows: list[dict[str, Any]], **match: Any) -> float:
    """Largest over smallest dent of the rows matching ``match`` (e.g. ``constants="raw"``), minus 1."""
    dents = [float(r["dent_mm"]) for r in rows if all(r[k] == v for k, v in match.items())]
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


def plot(
    rows: list[dict[str, Any]],
    linear: list[dict[str, Any]],
    sweep: list[dict[str, Any]],
    bent: list[dict[str, Any]],
    path: Path,
) -> None:
    """Left: dent against vertex count at the press force, per kind of constants, with the per-unit
    linear response and the held press with bending under a fixed pressure. Right: the per-unit dent
    per newton against the force."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    fig, (left, right) = plt.subplots(1, 2, figsize=(10.5, 3.8), dpi=120)
    for constants, marker in zip(CONSTANTS, "os", strict=True):
        mine = [r for r in rows if r["constants"] == constants]
        left.plot([r["vertices"] for r in mine], [r["dent_mm"] for r in mine], marker=marker, label=constants)
    fixed = [r for r in linear if r["constants"] == "per_unit" and r["load"] == "pressure"]
    left.plot(
        [r["vertices"] for r in fixed],
        [r["dent_mm"] for r in fixed],
        "k--",
        marker="^",
        label="per_unit, linear, fixed pressure",
    )
    for load, marker in (("pressure", "D"), ("vertex", "v")):
        mine = [r for r in bent if r["bending"] and r["load"] == load]
        left.plot(
            [r["vertices"] for r in mine],
            [r["dent_mm"] for r in mine],
            marker=marker,
            color="tab:red",
            ls="-" if load == "pressure" else ":",
            label=f"per_unit + bending, {'fixed pressure' if load == 'pressure' else 'vertex press'}",
        )
    left.set_xscale("log")
    left.set_yscale("log")
    meshes = sorted({r["vertices"] for r in rows})
    left.set_xticks(meshes, [str(n) for n in meshes])
    left.minorticks_off()
    left.set_yticks([0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0])
    left.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    left.set_xlabel("vertices")
    left.set_ylabel("dent (mm)")
    left.set_title(f"dent under a held {rows[0]['force_n']:g} N press, same constants", fontsize=9)
    left.legend(fontsize=7)
    left.grid(True, alpha=0.3)
    for vertices in sorted({r["vertices"] for r in sweep}):
        mine = sorted((r for r in sweep if r["vertices"] == vertices), key=lambda r: r["force_n"])
        (line,) = right.plot(
            [r["force_n"] for r in mine],
            [r["dent_mm"] / r["force_n"] for r in mine],
            marker="o",
            label=f"{vertices} vertices",
        )
        base = next(
            r
            for r in linear
            if r["vertices"] == vertices and r["constants"] == "per_unit" and r["load"] == "vertex"
        )
        right.axhline(base["dent_mm"] / base["total_force_n"], color=line.get_color(), ls=":", lw=1)
    right.set_xscale("log")
    right.set_xlabel("press force (N)")
    right.set_ylabel("dent per newton (mm/N)")
    right.set_title("per_unit, vertex press (dotted: linear response)", fontsize=9)
    right.legend(fontsize=7)
    right.grid(True, alpha=0.3)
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
    linear = linear_dents(levels, args.force)
    bent = bending_dents(levels, args.force)
    sweep = [r for r in refine if r["constants"] == "per_unit"]
    for force in SWEEP_N[1:2] if args.quick else SWEEP_N:
        sweep += dent_under_refinement(levels, force, press_s, "world", ("per_unit",))
    matched = dent_under_refinement(levels[-1:], args.force, press_s, "shape_matched")
    cost = anchor_cost(substeps=12 if args.quick else 120, rounds=3 if args.quick else args.rounds)
    ref_fields = [
        "constants",
        "vertices",
        "force_n",
        "dent_mm",
        "max_speed_mm_s",
        "dt_s",
        "stable_dt_s",
        "wall_s",
    ]
    write_csv(out / "material_refinement.csv", refine, ref_fields, decimals=6)
    write_csv(out / "material_sweep.csv", sweep, ref_fields, decimals=6)
    bent_fields = ["bending", "load", "vertices", "dent_mm", "residual_n", "rigidity_n_m", "wall_s"]
    write_csv(out / "material_bending.csv", bent, bent_fields, decimals=9)
    write_csv(
        out / "material_linear.csv",
        linear,
        ["constants", "load", "vertices", "dent_mm", "total_force_n"],
        decimals=6,
    )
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
    plot(refine, linear, sweep, bent, out / "material_refinement.png")
    meshes = sorted({r["vertices"] for r in refine})
    forces = sorted({r["force_n"] for r in sweep})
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
            f"- {c}: the dents spread by {100 * spread(refine, constants=c):.1f} % (largest / smallest - 1;"
            " target"
            f" {100 * AGREEMENT:.0f} % for per_unit)."
            for c in CONSTANTS
        ),
        "",
        f"## Linear response (the press's limit as its force goes to zero, scaled to {args.force:g} N)",
        "",
        "Solved from the rest stiffness (`linear_static_response`). *vertex*: the experiment's press,"
        " the force shared equally by the patch vertices (the top cap's vertices, which cover a"
        " different share of the sphere on each mesh); *pressure*: the force over the smooth cap's area"
        " as a fixed pressure, on each patch vertex by its area (the total force is then the pressure"
        " times the patch's area on that mesh).",
        "",
        *markdown_table(
            ("constants", "load", *(f"{n} vertices (mm)" for n in meshes), "total force (N)", "spread"),
            [
                (
                    c,
                    load,
                    *(f"{r['dent_mm']:.4g}" for r in linear if r["constants"] == c and r["load"] == load),
                    " / ".join(
                        f"{r['total_force_n']:.3g}"
                        for r in linear
                        if r["constants"] == c and r["load"] == load
                    ),
                    f"{100 * spread(linear, constants=c, load=load):.1f} %",
                )
                for c in CONSTANTS
                for load in LOADS
            ],
        ),
        "",
        "## Dent per newton against the press force (per_unit, vertex press, held to equilibrium)",
        "",
        *markdown_table(
            ("press (N)", *(f"{n} vertices (mm/N)" for n in meshes), "spread"),
            [
                (
                    "0 (linear)",
                    *(
                        f"{r['dent_mm'] / r['total_force_n']:.4g}"
                        for r in linear
                        if r["constants"] == "per_unit" and r["load"] == "vertex"
                    ),
                    f"{100 * spread(linear, constants='per_unit', load='vertex'):.1f} %",
                ),
                *(
                    (
                        f"{force:g}",
                        *(f"{r['dent_mm'] / force:.4g}" for r in sweep if r["force_n"] == force),
                        f"{100 * spread(sweep, force_n=force):.1f} %",
                    )
                    for force in forces
                ),
            ],
        ),
        "",
        f"## With the bending term ({args.force:g} N, per_unit, static equilibrium)",
        "",
        "`[terms] bending` with the wall's plate rigidity D = E t^3 / (12 (1 - nu^2)) ="
        f" {max(r['rigidity_n_m'] for r in bent):.3g} N m (E, t the membrane's, nu = 1/3), the"
        " discrete-shells hinges; dents at the static equilibrium (L-BFGS on the potential energy;"
        f" largest force residual {max(r['residual_n'] for r in bent):.1e} N).",
        "",
        *markdown_table(
            ("bending", "load", *(f"{n} vertices (mm)" for n in meshes), "spread"),
            [
                (
                    "on" if bending else "off",
                    load,
                    *(f"{r['dent_mm']:.4g}" for r in bent if r["bending"] == bending and r["load"] == load),
                    f"{100 * spread(bent, bending=bending, load=load):.1f} %",
                )
                for bending in (False, True)
                for load in LOADS
            ],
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
