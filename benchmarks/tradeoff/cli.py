"""The ``python -m benchmarks.tradeoff`` command: run the study and write its results."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    has_mujoco,
    load_average,
    log,
    machine_info,
    output_dir,
)
from benchmarks.tradeoff import report
from benchmarks.tradeoff.cases import Cases
from benchmarks.tradeoff.grid import full_plan, quick_plan
from benchmarks.tradeoff.limits import run_limits
from benchmarks.tradeoff.runs import warm_up
from benchmarks.tradeoff.study import Study, run_group, run_speed


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study and write its results."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m benchmarks.tradeoff", description=__doc__)
    add_output_args(parser, RESULTS, "a smoke run: one tiny mesh, few points (seconds)")
    parser.add_argument(
        "--budget-s",
        type=float,
        default=None,
        help="skip a run projected to take more CPU seconds than this (default 12, quick 3)",
    )
    args = parser.parse_args(argv)
    plan = quick_plan() if args.quick else full_plan()
    budget = args.budget_s if args.budget_s is not None else plan.budget_s
    out = output_dir(args, RESULTS, "tradeoff")
    command = command_line("benchmarks.tradeoff", argv)
    info = machine_info(load_average())
    study = Study(mujoco=has_mujoco())
    if study.mujoco:
        from benchmarks.common import mujoco_cavity

        mujoco_cavity.quiet_warnings()
    else:
        log("MuJoCo is not importable: its runs are skipped")
    start = time.perf_counter()
    log(f"tradeoff study: {command}; machine {info}")
    cases = Cases()
    warm_up(cases)
    for group in plan.groups:
        run_group(cases, group, study, budget)
    log(f"== stability limits ({cases.make(plan.limits.subdivisions).n_vertices} vertices)")
    study.limits = run_limits(cases, plan.limits, study.mujoco)
    log("== speed at the same step")
    run_speed(cases, plan.speed_subdivisions, study)
    info["wall_time_of_study"] = f"{time.perf_counter() - start:.0f} s"
    report.write_all(out, study, command, info, plan.limits.steps)
    log(f"done in {info['wall_time_of_study']}; results in {out}")
    return 0
