"""The ``python -m benchmarks.physics`` command: measure, print the tables, write the results."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    describe_machine,
    load_average,
    output_dir,
    write_text,
)
from benchmarks.physics import measure as m
from benchmarks.physics.report import report, write_rows_csv

FULL = m.Grid(subdivisions=(2, 3, 4, 5), batches=(1, 16, 64), budget_s=0.1, repeats=5)
QUICK = m.Grid(subdivisions=(2,), batches=(1, 4), budget_s=0.005, repeats=2, side_subdivisions=2)

METHOD = (
    "One step advances the whole batch by dt; us/step is the best wall time of several repeats (medians "
    "in the CSV); CPU us/step is the calling thread's CPU time, given for single-threaded runs only. "
    "RTF = simulated seconds per wall second of the whole batch at dt = 1 ms. Layouts: 'scalar' runs "
    "environments one by one (spread over threads), 'lanes' vectorises across environments "
    "(`cavity_env.physics.kernels`). The machine is shared: ratios within this run are what holds."
)


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print, and write ``physics.md`` and ``physics.csv``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m benchmarks.physics", description=__doc__)
    add_output_args(parser, RESULTS, "162 vertices, B = 1 and 4, tiny budgets (seconds)")
    args = parser.parse_args(argv)
    load_start = load_average()
    grid = QUICK if args.quick else FULL
    out = output_dir(args, RESULTS, "physics")
    compile_s = {} if args.quick else m.compile_times(cold=True)
    measured = m.measure(grid)
    side_vertices, side = m.side_studies(grid)
    if args.quick:  # from the cache the run has just filled: what ran is compiled
        compile_s = m.compile_times(cold=False, compiled=(("float64",), (1,)))
    head = [
        "# Physics speed: numba kernel, NumPy reference, MuJoCo",
        "",
        f"Command: `{command_line('benchmarks.physics', argv)}`  ",
        f"Machine: {describe_machine(load_start)}.",
        "",
        METHOD,
        "",
    ]
    text = report(measured, side, side_vertices, compile_s, head)
    print(text)
    write_text(out / "physics.md", text)
    write_rows_csv(out / "physics.csv", measured.rows)
    return 0
