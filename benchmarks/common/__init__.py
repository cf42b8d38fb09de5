"""What every benchmark shares: timing, machine info, progress, tables and output folders.

The MuJoCo model of a cavity is :mod:`benchmarks.common.mujoco_cavity` (imported on its own: MuJoCo is
an optional dependency, in the ``bench`` extra).
"""

from benchmarks.common.machine import cpu_model, describe_machine, has_mujoco, load_average, machine_info
from benchmarks.common.outputs import RESULTS, ROOT, add_output_args, command_line, output_dir, write_text
from benchmarks.common.progress import log
from benchmarks.common.tables import fmt_count, fmt_g, fmt_result, markdown_section, markdown_table, write_csv
from benchmarks.common.timing import Stopwatch, Timing, Trial, best_of, interleave, sized_best_of

__all__ = [
    "RESULTS",
    "ROOT",
    "Stopwatch",
    "Timing",
    "Trial",
    "add_output_args",
    "best_of",
    "command_line",
    "cpu_model",
    "describe_machine",
    "fmt_count",
    "fmt_g",
    "fmt_result",
    "has_mujoco",
    "interleave",
    "load_average",
    "log",
    "machine_info",
    "markdown_section",
    "markdown_table",
    "output_dir",
    "sized_best_of",
    "write_csv",
    "write_text",
]
