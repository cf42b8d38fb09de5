"""Speed against accuracy of every integrator, its stability limit, and the same model in MuJoCo.

Run from the repository root::

    python -m benchmarks.tradeoff            # the full study, ~15 min on 2 cores
    python -m benchmarks.tradeoff --quick    # a smoke run, ~1 min (results go to a temporary folder)

For each mesh (icospheres of 162 to 10242 vertices), stiffness, precision, integrator and physics
step it runs two workloads (:mod:`benchmarks.tradeoff_runs`: the paper's press-release and a
CavityReach-like episode with fixed actions), measures the error against a converged RK4 reference on
the same mesh and the cost as wall time per simulated second. It bisects each integrator's stability
limit for several stiffness and mass values beside the model's ``stable_dt`` estimate, and runs the
same model in MuJoCo (:mod:`benchmarks.tradeoff_mujoco`) in the same process. Writes, under ``--out``:
``tradeoff.csv`` (every run), ``tradeoff.md`` (tables), ``stability_limits.md`` and
``tradeoff_pareto.png``. Progress goes to stderr; the tables also go to stdout.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import tradeoff_mujoco as mj
from benchmarks import tradeoff_report as report
from benchmarks import tradeoff_runs as tr
from benchmarks.machine import cpu_model
from benchmarks.tradeoff_runs import FRACTIONS, LIMIT_STEPS
from cavity_env.physics import step

IMPLICIT_SUBSTEPS = (1, 2, 5, 10, 20, 40)
"""Implicit Euler steps per control period (20 ms down to 0.5 ms): it has no stability limit."""

ADAPTIVE_RTOLS = (1e-3, 1e-5, 1e-7)
"""Tolerances of the adaptive pair (atol = rtol * 1e-3 in m and m/s)."""

MUJOCO_FRACTIONS = {
    "mujoco_euler": ("semi_implicit_euler", (1.5, 1.0, 0.5, 0.25)),
    "mujoco_implicitfast": ("semi_implicit_euler", (1.5, 1.0, 0.5)),
    "mujoco_rk4": ("rk4", (1.0, 0.5, 0.25)),
}
"""MuJoCo's integrators at fractions of the estimate of our corresponding scheme (same step as ours)."""

STIFFNESS = {"soft": 50.0, "stiff": 500.0, "very_stiff": 5000.0}
"""Surface stiffness ks of each level, N/m; the paper's material is "soft". ks_shape = ks / 10, and kd,
gamma scale with sqrt(ks / 50) so every level keeps the paper's damping ratios: a stiffer level is the
same motion, faster. (With the paper's damping at ks = 5000 the press buckles chaotically: two RK4 runs
at 26 and 52 us differed by 2 % of the motion, so no reference converges.)"""


@dataclass(frozen=True)
class Group:
    """One (mesh, stiffness) cell of the grid and what is run on it."""

    subdivisions: int
    stiffness: str
    fractions: Mapping[str, tuple[float, ...]]
    implicit_substeps: tuple[int, ...]
    adaptive_rtols: tuple[float, ...]
    float32_fractions: tuple[float, ...]
    mujoco: Mapping[str, tuple[str, tuple[float, ...]]]
    periods: tuple[int, int, int]
    """Press on, press off, reach control periods."""
    ref_fraction: float
    """Reference RK4 step as a fraction of the RK4 estimate (checked against twice that step)."""
    float32_integrators: tuple[str, ...] = ("explicit_euler", "semi_implicit_euler", "rk4")


def grid(quick: bool) -> list[Group]:
    """The grid: full dt sweeps at 162 and 642 vertices, fewer points at 2562 and 10242 (cost)."""
    if quick:
        few = {k: tuple(f for f in v if f in (1.5, 1.0, 0.5, 0.1)) for k, v in FRACTIONS.items()}
        return [
            Group(2, "soft", few, (1, 5, 20), (1e-4,), (1.0, 0.1), MUJOCO_FRACTIONS, (5, 5, 10), 1 / 16),
            Group(
                3,
                "soft",
                few,
                (2, 10),
                (),
                (1.0,),
                {"mujoco_euler": MUJOCO_FRACTIONS["mujoco_euler"]},
                (5, 5, 10),
                1 / 8,
            ),
        ]
    groups = []
    for sub in (2, 3):
        for level in STIFFNESS:
            groups.append(
                Group(
                    sub,
                    level,
                    FRACTIONS,
                    IMPLICIT_SUBSTEPS,
                    ADAPTIVE_RTOLS,
                    (1.0, 0.5, 0.1),
                    MUJOCO_FRACTIONS,
                    (15, 15, 30),
                    1 / 16,
                )
            )
    mid = {k: tuple(f for f in v if f in (1.5, 1.0, 0.5, 0.25, 0.1)) for k, v in FRACTIONS.items()}
    mj_mid = {k: (v[0], (1.0, 0.5)) for k, v in MUJOCO_FRACTIONS.items() if k != "mujoco_implicitfast"}
    groups.append(Group(4, "soft", mid, (2, 10), (1e-4,), (), mj_mid, (15, 15, 30), 1 / 8))
    fine = {"explicit_euler": (1.5, 0.5), "semi_implicit_euler": (1.5, 1.0, 0.5), "rk4": (1.5, 1.0)}
    groups.append(Group(5, "soft", fine, (2,), (), (), {}, (3, 2, 5), 1 / 4))
    return groups


def log(msg: str) -> None:
    """Progress on stderr."""
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Study:
    """Everything the run measured."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    references: list[dict[str, Any]] = field(default_factory=list)
    limits: list[dict[str, Any]] = field(default_factory=list)
    speed: list[dict[str, Any]] = field(default_factory=list)
    force_check: list[tuple[int, float]] = field(default_factory=list)


def _row(group: Group, case: tr.Case, wl: tr.Workload, integrator: str, **values: Any) -> dict[str, Any]:
    return {
        "mesh_vertices": case.n_vertices,
        "stiffness": group.stiffness,
        "ks": case.ks,
        "ks_shape": case.ks_shape,
        "dtype": case.dtype,
        "workload": wl.name,
        "integrator": integrator,
        **values,
    }


@dataclass(frozen=True, eq=False)
class Cell:
    """What every run of one (mesh, stiffness, workload) is measured against."""

    group: Group
    estimates: dict[str, float]
    reference: tr.RunResult
    reference_error: float
    rest: Any
    study: Study
    budget_s: float


def record(
    ctx: Cell,
    case: tr.Case,
    wl: tr.Workload,
    integrator: str,
    substeps: int,
    estimate: float,
    option: str = "",
    options: dict[str, Any] | None = None,
    fraction: float = math.nan,
) -> None:
    """Run one configuration, measure it against the cell's reference, and add its row."""
    res = tr.run(case, wl, integrator, substeps, options, budget_s=ctx.budget_s)
    err = tr.trajectory_error(res, ctx.reference, ctx.rest) if not res.skipped else math.nan
    dt = tr.CONTROL_S / substeps if integrator != "adaptive_rk" else math.nan
    sim = len(res.samples) * tr.CONTROL_S
    row = _row(
        ctx.group,
        case,
        wl,
        integrator,
        option=option,
        dt_s=dt,
        substeps=substeps,
        fraction=fraction,
        estimate_s=estimate,
        dt_over_estimate=dt / estimate if math.isfinite(estimate) else math.nan,
        dt_over_rk4_estimate=dt / ctx.estimates["rk4"],
        error=err,
        unstable=res.unstable,
        note=res.note,
        wall_s=res.wall_s,
        cpu_s=res.cpu_s,
        cost_s_per_sim_s=res.wall_s / sim if sim > 0 else math.nan,
        cpu_cost_s_per_sim_s=res.cpu_s / sim if sim > 0 else math.nan,
        evaluations=res.evaluations,
        reference_error=ctx.reference_error,
    )
    ctx.study.rows.append(row)
    log(
        f"   {wl.name:5s} {case.dtype} {integrator:20s} {option:12s} dt {dt * 1e6:9.3g} us"
        f" err {err:9.3g} cost {row['cost_s_per_sim_s']:8.3g} s/s"
        f" (CPU {row['cpu_cost_s_per_sim_s']:8.3g}) {res.note}"
    )


def run_group(group: Group, study: Study, budget_s: float) -> None:
    """Reference, sweeps and MuJoCo runs of one (mesh, stiffness) cell."""
    ks = STIFFNESS[group.stiffness]
    damping = math.sqrt(ks / tr.PAPER_KS)
    case = tr.make_case(group.subdivisions, ks, damping_scale=damping)
    case32 = tr.make_case(group.subdivisions, ks, dtype="float32", mode=case.mode, damping_scale=damping)
    on, off, reach_periods = group.periods
    est = {name: case.estimate_s(name) for name in ("explicit_euler", "semi_implicit_euler", "rk4")}
    log(
        f"== {case.n_vertices} vertices, {group.stiffness} (ks = {ks:g}): omega_max = {case.mode.omega:.4g}"
        f" rad/s, estimates " + ", ".join(f"{k} {v * 1e3:.4g} ms" for k, v in est.items())
    )
    rest = case.model.rest_positions.astype(np.float64)
    for make in (
        lambda c: tr.press_workload(c, on, off),
        lambda c: tr.reach_workload(c, reach_periods),
    ):
        wl, wl32 = make(case), make(case32)
        n_ref = tr.substeps_for(est["rk4"] * group.ref_fraction)
        t0 = time.perf_counter()
        ref = tr.run(case, wl, "rk4", n_ref)
        coarse = tr.run(case, wl, "rk4", n_ref // 2)
        # RK4 error falls as dt^4: the reference's own error is about |coarse - ref| / (2^4 - 1).
        ref_err = tr.trajectory_error(coarse, ref, rest) / 15.0
        log(
            f"   {wl.name}: reference rk4 dt = {tr.CONTROL_S / n_ref * 1e6:.3g} us, Richardson error estimate"
            f" {ref_err:.2e} ({time.perf_counter() - t0:.1f} s)"
        )
        study.references.append(
            {
                "mesh_vertices": case.n_vertices,
                "stiffness": group.stiffness,
                "workload": wl.name,
                "dt_s": tr.CONTROL_S / n_ref,
                "richardson_error": ref_err,
                "unstable": ref.unstable,
            }
        )

        ctx = Cell(group, est, ref, ref_err, rest, study, budget_s)
        for integrator, fractions in group.fractions.items():
            for frac in fractions:
                n = tr.substeps_for(frac * est[integrator])
                record(ctx, case, wl, integrator, n, est[integrator], fraction=frac)
                if integrator in group.float32_integrators and frac in group.float32_fractions:
                    record(ctx, case32, wl32, integrator, n, est[integrator], fraction=frac)
        for n in group.implicit_substeps:
            record(ctx, case, wl, "implicit_euler", n, math.inf)
        for rtol in group.adaptive_rtols:
            opts = {"rtol": rtol, "atol": rtol * 1e-3}
            record(ctx, case, wl, "adaptive_rk", 1, math.inf, option=f"rtol={rtol:g}", options=opts)
        run_mujoco_accuracy(group, case, wl, ref, ref_err, est, study, budget_s)


def run_mujoco_accuracy(
    group: Group,
    case: tr.Case,
    wl: tr.Workload,
    ref: tr.RunResult,
    ref_err: float,
    est: dict[str, float],
    study: Study,
    budget_s: float,
) -> None:
    """MuJoCo on the same mesh, step and forces, against our reference."""
    if not group.mujoco:
        return
    cavity = mj.build(case.model)
    rest = case.model.rest_positions.astype(np.float64)
    per_step = {}
    for name, (ours, fractions) in group.mujoco.items():
        cavity.set_integrator(name, est[ours])
        per_step[name] = mj.time_per_step(cavity, 50)[1]
        for frac in fractions:
            n = tr.substeps_for(frac * est[ours])
            predicted = per_step[name] * n * wl.periods
            if predicted > budget_s:
                log(f"   {wl.name:5s} {name:20s} skipped (predicted {predicted:.0f} s)")
                continue
            cavity.set_integrator(name, tr.CONTROL_S / n)
            samples, wall, cpu, diverged = mj.run_schedule(case.model, cavity, wl.forces, n)
            res = tr.RunResult(
                np.stack(samples) if samples else np.zeros((0, case.n_vertices, 3)),
                wall,
                diverged,
                "mjWARN_BADQACC or non-finite" if diverged else "",
                cpu_s=cpu,
            )
            err = tr.trajectory_error(res, ref, rest)
            dt = tr.CONTROL_S / n
            sim = len(samples) * tr.CONTROL_S
            study.rows.append(
                _row(
                    group,
                    case,
                    wl,
                    name,
                    option="",
                    dt_s=dt,
                    substeps=n,
                    fraction=frac,
                    estimate_s=est[ours],
                    dt_over_estimate=dt / est[ours],
                    dt_over_rk4_estimate=dt / est["rk4"],
                    error=err,
                    unstable=diverged,
                    note=res.note,
                    wall_s=wall,
                    cpu_s=cpu,
                    cost_s_per_sim_s=wall / sim if sim > 0 else math.nan,
                    cpu_cost_s_per_sim_s=cpu / sim if sim > 0 else math.nan,
                    evaluations=0,
                    reference_error=ref_err,
                )
            )
            log(
                f"   {wl.name:5s} float64 {name:20s} {'':12s} dt {dt * 1e6:9.3g} us err {err:9.3g}"
                f" cost {wall / sim if sim else math.nan:8.3g} s/s"
                f" (CPU {cpu / sim if sim else math.nan:8.3g}) {res.note}"
            )


LIMIT_CASES = ((10.0, 1e-3), (50.0, 0.1), (1e3, 1e-3), (1e3, 1.0), (1e5, 1e-3), (1e5, 1.0))
"""(ks N/m, total mass kg) of the stability bisection (ks_shape = ks / 10; kd, gamma the paper's)."""


def _ours_unstable(model: Any, name: str, steps: int, dt_s: float) -> bool:
    return tr.diverges(tr.ours_advance(model, name, dt_s), model, steps)


def _mujoco_unstable(
    model: Any, cavity: mj.MujocoCavity, name: str, x0: Any, steps: int, dt_s: float
) -> bool:
    cavity.set_integrator(name, dt_s)
    return mj.diverges(model, cavity, x0, steps, tr.BLOWUP_ENERGY_FACTOR)


def run_limits(study: Study, quick: bool) -> None:
    """Bisect each integrator's stability limit (ours and MuJoCo's) on the 642-vertex sphere."""
    cases = LIMIT_CASES[:2] if quick else LIMIT_CASES
    steps = 500 if quick else LIMIT_STEPS
    for ks, mass in cases:
        case = tr.make_case(3, ks, total_mass_kg=mass)
        model = case.model
        cavity = mj.build(model)
        x0 = tr.perturbed_state(model).x[0].astype(np.float64)
        for name in ("explicit_euler", "semi_implicit_euler", "rk4", *mj.INTEGRATORS):
            if name.startswith("mujoco") and (
                quick or (ks, mass) not in ((50.0, 0.1), (1e3, 1e-3), (1e5, 1.0))
            ):
                continue
            ours = {
                "mujoco_euler": "semi_implicit_euler",
                "mujoco_implicitfast": "semi_implicit_euler",
                "mujoco_rk4": "rk4",
            }.get(name, name)
            estimate = case.estimate_s(ours)
            t0 = time.perf_counter()
            if name.startswith("mujoco"):
                unstable = functools.partial(_mujoco_unstable, model, cavity, name, x0, steps)
            else:
                unstable = functools.partial(_ours_unstable, model, name, steps)
            guess = estimate if estimate > 0 else 1e-3 / case.mode.omega
            lo, hi = tr.bisect_limit(unstable, guess)
            study.limits.append(
                {
                    "ks": ks,
                    "total_mass_kg": mass,
                    "omega_max": case.mode.omega,
                    "damping_ratio": case.mode.damping_ratio,
                    "integrator": name,
                    "estimate_of": ours,
                    "estimate_s": estimate,
                    "measured_s": lo,
                    "unstable_at_s": hi,
                    "ratio": lo / estimate if estimate > 0 else math.inf,
                }
            )
            log(
                f"   limit ks {ks:g} m {mass:g} {name:20s} estimate {estimate:.4g} s measured {lo:.4g} s"
                f" ratio {lo / estimate if estimate > 0 else math.inf:.3f} ({time.perf_counter() - t0:.1f} s)"
            )
        # Implicit Euler has no limit: show it holds far beyond every explicit one.
        far = 1000.0 * case.estimate_s("semi_implicit_euler")
        held = not tr.diverges(tr.ours_advance(model, "implicit_euler", far), model, 50)
        study.limits.append(
            {
                "ks": ks,
                "total_mass_kg": mass,
                "omega_max": case.mode.omega,
                "damping_ratio": case.mode.damping_ratio,
                "integrator": "implicit_euler",
                "estimate_of": "",
                "estimate_s": math.inf,
                "measured_s": far if held else math.nan,
                "unstable_at_s": math.inf if held else far,
                "ratio": math.nan,
            }
        )
        outcome = "stable" if held else "DIVERGED"
        log(f"   implicit_euler at 1000x the semi-implicit estimate ({far:.3g} s): {outcome}")


def _best_of_three(fn: Any, steps: int) -> tuple[float, float]:
    """(wall, CPU) seconds per step of ``fn()`` (which runs ``steps`` steps), each the best of three."""
    wall = cpu = math.inf
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, (time.perf_counter() - t0) / steps)
        cpu = min(cpu, (time.process_time() - c0) / steps)
    return wall, cpu


def run_speed(study: Study, quick: bool) -> None:
    """Time per step of ours and MuJoCo's at the same step on every mesh (paper material)."""
    for sub in (2, 3) if quick else (2, 3, 4, 5):
        case = tr.make_case(sub)
        model = case.model
        dt = 0.5 * case.estimate_s("semi_implicit_euler")
        cavity = mj.build(model)
        study.force_check.append((model.n_vertices, mj.check_forces(model, cavity)))
        steps = max(20, int(2e5 / model.n_vertices))
        entry: dict[str, Any] = {"mesh_vertices": model.n_vertices, "dt_s": dt}
        for name, backend in (("semi_implicit_euler", "numba"), ("rk4", "numba"), ("rk4", "numpy")):
            n = steps if backend == "numba" else max(5, steps // 50)
            state = model.state()
            step(model, state, None, dt, substeps=1, integrator=name, backend=backend)  # compile / warm
            run = functools.partial(
                step, model, state, None, dt, substeps=n, integrator=name, backend=backend
            )
            entry[f"{name}_{backend}"], entry[f"{name}_{backend}_cpu"] = _best_of_three(run, n)
        for name in ("mujoco_euler", "mujoco_rk4"):
            cavity.set_integrator(name, dt)
            entry[name], entry[f"{name}_cpu"] = mj.time_per_step(cavity, max(10, steps // 4))
        study.speed.append(entry)
        log(
            "   speed "
            + ", ".join(
                f"{k} {v * 1e6:.1f} us" for k, v in entry.items() if k not in ("mesh_vertices", "dt_s")
            )
            + f" ({model.n_vertices} vertices)"
        )


def machine_info() -> dict[str, str]:
    """What ran the study."""
    import mujoco
    import numba

    cpu = cpu_model()
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
        dirty = subprocess.run(
            [
                "git",
                "status",
                "--porcelain",
                "--",
                "benchmarks/tradeoff*.py",
                "cavity_env/physics",
                "cavity_env/scene",
                "cavity_env/mesh",
            ],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        commit += " (with uncommitted changes)" if dirty else ""
    except OSError:
        commit = ""
    return {
        "cpu": cpu or platform.processor(),
        "cores": str(os.cpu_count()),
        "numba_threads": str(numba.get_num_threads()),
        "load_average_at_start": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "mujoco": mujoco.__version__,
        "platform": platform.platform(),
        "git_commit": commit,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study and write its results."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: two meshes, few points")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="results folder (default benchmarks/results; --quick: a temporary folder)",
    )
    parser.add_argument(
        "--budget-s",
        type=float,
        default=None,
        help="skip a run projected to take more CPU seconds than this (default 12, quick 3)",
    )
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = Path("/tmp/tradeoff_quick") if args.quick else Path(__file__).parent / "results"
    budget = args.budget_s if args.budget_s is not None else (3.0 if args.quick else 12.0)
    command = "python -m benchmarks.tradeoff" + (" --quick" if args.quick else "")
    info = machine_info()
    study = Study()
    start = time.perf_counter()
    log(f"tradeoff study: {command}; machine {info}")
    tr.warm_up()
    mj.quiet_warnings()
    for group in grid(args.quick):
        run_group(group, study, budget)
    log("== stability limits (642 vertices)")
    run_limits(study, args.quick)
    log("== speed at the same step")
    run_speed(study, args.quick)
    info["wall_time_of_study"] = f"{time.perf_counter() - start:.0f} s"
    args.out.mkdir(parents=True, exist_ok=True)
    report.write_all(args.out, study, command, info)
    log(f"done in {info['wall_time_of_study']}; results in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
