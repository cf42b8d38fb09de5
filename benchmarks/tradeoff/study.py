"""The measurements of one run: per grid cell a reference, the step sweeps and MuJoCo; then speed."""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchmarks.common import best_of, log
from benchmarks.tradeoff.cases import PAPER_KS, Case, Cases, Workload, press_workload, reach_workload
from benchmarks.tradeoff.grid import STIFFNESS, Group
from benchmarks.tradeoff.runs import CONTROL_S, RunResult, run, substeps_for, trajectory_error
from cavity_env.physics import Simulator


@dataclass
class Study:
    """Everything the run measured."""

    mujoco: bool = True
    """False if MuJoCo was not importable (its rows and sections are missing)."""
    rows: list[dict[str, Any]] = field(default_factory=list)
    references: list[dict[str, Any]] = field(default_factory=list)
    limits: list[dict[str, Any]] = field(default_factory=list)
    speed: list[dict[str, Any]] = field(default_factory=list)
    force_check: list[tuple[int, float]] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class Cell:
    """What every run of one (mesh, stiffness, workload) is measured against."""

    group: Group
    case: Case
    workload: Workload
    estimates: dict[str, float]
    reference: RunResult
    reference_error: float
    rest: Any
    study: Study
    budget_s: float

    def add(
        self, case: Case, integrator: str, res: RunResult, substeps: int, estimate: float, **values: Any
    ) -> None:
        """One row: the run's error against the reference and its cost, beside ``values``."""
        err = trajectory_error(res, self.reference, self.rest) if not res.skipped else math.nan
        dt = CONTROL_S / substeps if integrator != "adaptive_rk" else math.nan
        sim = len(res.samples) * CONTROL_S
        row = {
            "mesh_vertices": case.n_vertices,
            "stiffness": self.group.stiffness,
            "ks": case.ks,
            "ks_shape": case.ks_shape,
            "dtype": case.dtype,
            "workload": self.workload.name,
            "integrator": integrator,
            "option": "",
            "dt_s": dt,
            "substeps": substeps,
            "estimate_s": estimate,
            "dt_over_estimate": dt / estimate if math.isfinite(estimate) else math.nan,
            "dt_over_rk4_estimate": dt / self.estimates["rk4"],
            "error": err,
            "unstable": res.unstable,
            "note": res.note,
            "wall_s": res.wall_s,
            "cpu_s": res.cpu_s,
            "cost_s_per_sim_s": res.wall_s / sim if sim > 0 else math.nan,
            "cpu_cost_s_per_sim_s": res.cpu_s / sim if sim > 0 else math.nan,
            "evaluations": res.evaluations,
            "reference_error": self.reference_error,
            **values,
        }
        self.study.rows.append(row)
        log(
            f"   {self.workload.name:5s} {case.dtype} {integrator:20s} {row['option']:12s}"
            f" dt {dt * 1e6:9.3g} us err {err:9.3g} cost {row['cost_s_per_sim_s']:8.3g} s/s"
            f" (CPU {row['cpu_cost_s_per_sim_s']:8.3g}) {res.note}"
        )

    def record(
        self,
        case: Case,
        workload: Workload,
        integrator: str,
        substeps: int,
        estimate: float,
        option: str = "",
        options: dict[str, Any] | None = None,
        fraction: float = math.nan,
    ) -> None:
        """Run one configuration of ours and add its row."""
        res = run(case, workload, integrator, substeps, options, budget_s=self.budget_s)
        self.add(case, integrator, res, substeps, estimate, option=option, fraction=fraction)


def run_group(cases: Cases, group: Group, study: Study, budget_s: float) -> None:
    """Reference, sweeps and MuJoCo runs of one (mesh, stiffness) cell."""
    ks = STIFFNESS[group.stiffness]
    damping = math.sqrt(ks / PAPER_KS)
    case = cases.make(group.subdivisions, ks, damping_scale=damping)
    case32 = cases.make(group.subdivisions, ks, dtype="float32", damping_scale=damping)
    on, off, reach_periods = group.periods
    est = {name: case.estimate_s(name) for name in ("explicit_euler", "semi_implicit_euler", "rk4")}
    log(
        f"== {case.n_vertices} vertices, {group.stiffness} (ks = {ks:g}): omega_max = {case.mode.omega:.4g}"
        " rad/s, estimates " + ", ".join(f"{k} {v * 1e3:.4g} ms" for k, v in est.items())
    )
    rest = case.model.rest_positions.astype(np.float64)
    for make in (lambda c: press_workload(c, on, off), lambda c: reach_workload(c, reach_periods)):
        wl, wl32 = make(case), make(case32)
        n_ref = substeps_for(est["rk4"] * group.ref_fraction)
        t0 = time.perf_counter()
        ref = run(case, wl, "rk4", n_ref)
        coarse = run(case, wl, "rk4", n_ref // 2)
        # RK4 error falls as dt^4: the reference's own error is about |coarse - ref| / (2^4 - 1).
        ref_err = trajectory_error(coarse, ref, rest) / 15.0
        log(
            f"   {wl.name}: reference rk4 dt = {CONTROL_S / n_ref * 1e6:.3g} us, Richardson error estimate"
            f" {ref_err:.2e} ({time.perf_counter() - t0:.1f} s)"
        )
        study.references.append(
            {
                "mesh_vertices": case.n_vertices,
                "stiffness": group.stiffness,
                "workload": wl.name,
                "dt_s": CONTROL_S / n_ref,
                "richardson_error": ref_err,
                "unstable": ref.unstable,
            }
        )
        cell = Cell(group, case, wl, est, ref, ref_err, rest, study, budget_s)
        for integrator, fractions in group.fractions.items():
            for frac in fractions:
                n = substeps_for(frac * est[integrator])
                cell.record(case, wl, integrator, n, est[integrator], fraction=frac)
                if integrator in group.float32_integrators and frac in group.float32_fractions:
                    cell.record(case32, wl32, integrator, n, est[integrator], fraction=frac)
        for n in group.implicit_substeps:
            cell.record(case, wl, "implicit_euler", n, math.inf)
        for rtol in group.adaptive_rtols:
            opts = {"rtol": rtol, "atol": rtol * 1e-3}
            cell.record(case, wl, "adaptive_rk", 1, math.inf, option=f"rtol={rtol:g}", options=opts)
        if study.mujoco:
            run_mujoco_accuracy(cell)


def run_mujoco_accuracy(cell: Cell) -> None:
    """MuJoCo on the same mesh, step and forces, against our reference."""
    from benchmarks.common import mujoco_cavity

    if not cell.group.mujoco:
        return
    case, wl = cell.case, cell.workload
    cavity = mujoco_cavity.build(case.model)
    for name, (ours, fractions) in cell.group.mujoco.items():
        cavity.set_integrator(name, cell.estimates[ours])
        per_step = mujoco_cavity.time_per_step(cavity, 50).cpu_s
        for frac in fractions:
            n = substeps_for(frac * cell.estimates[ours])
            predicted = per_step * n * wl.periods
            if predicted > cell.budget_s:
                log(f"   {wl.name:5s} {name:20s} skipped (predicted {predicted:.0f} s)")
                continue
            cavity.set_integrator(name, CONTROL_S / n)
            samples, wall, cpu, diverged = mujoco_cavity.run_schedule(case.model, cavity, wl.forces, n)
            res = RunResult(
                np.stack(samples) if samples else np.zeros((0, case.n_vertices, 3)),
                wall,
                diverged,
                "mjWARN_BADQACC or non-finite" if diverged else "",
                cpu_s=cpu,
            )
            cell.add(case, name, res, n, cell.estimates[ours], fraction=frac)


def run_speed(cases: Cases, subdivisions: tuple[int, ...], study: Study) -> None:
    """Time per step of ours and MuJoCo's at the same step on every mesh (paper material)."""
    for sub in subdivisions:
        case = cases.make(sub)
        model = case.model
        dt = 0.5 * case.estimate_s("semi_implicit_euler")
        steps = max(20, int(2e5 / model.n_vertices))
        entry: dict[str, Any] = {"mesh_vertices": model.n_vertices, "dt_s": dt}
        for name, backend in (("semi_implicit_euler", "numba"), ("rk4", "numba"), ("rk4", "numpy")):
            n = steps if backend == "numba" else max(5, steps // 50)
            sim = Simulator(model, dt_s=dt, substeps=n, integrator=name, backend=backend)
            state = model.state()
            sim.advance(state, substeps=1)  # compile / warm
            t = best_of(functools.partial(sim.advance, state), 3, units=n)
            entry[f"{name}_{backend}"], entry[f"{name}_{backend}_cpu"] = t.best_s, t.cpu_s
        if study.mujoco:
            from benchmarks.common import mujoco_cavity

            cavity = mujoco_cavity.build(model)
            study.force_check.append((model.n_vertices, mujoco_cavity.check_forces(model, cavity)))
            for name in ("mujoco_euler", "mujoco_rk4"):
                cavity.set_integrator(name, dt)
                t = mujoco_cavity.time_per_step(cavity, max(10, steps // 4))
                entry[name], entry[f"{name}_cpu"] = t.best_s, t.cpu_s
        study.speed.append(entry)
        log(
            "   speed "
            + ", ".join(
                f"{k} {v * 1e6:.1f} us" for k, v in entry.items() if k not in ("mesh_vertices", "dt_s")
            )
            + f" ({model.n_vertices} vertices)"
        )
