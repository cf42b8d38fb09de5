"""The ``python -m benchmarks.paper`` command: run the ``cavity-env`` commands, then write RESULTS.md."""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from benchmarks.common import ROOT, add_output_args, log, output_dir, write_text

PAPER_RESULTS = ROOT / "benchmarks" / "press_release"
"""The committed results of the reproduction (the README and tests/test_pinned.py read them)."""

SCENES = ("press_sphere", "press_stomach")

QUICK_SETS = ("--set", "press.press_s=0.05", "--set", "press.duration_s=0.1", "--no-plots")
"""Overrides of the quick run: a 50 ms press, 50 ms after it, no PNGs."""


def full_commands(out: str, scenes: Sequence[str] = SCENES) -> list[list[str]]:
    """The ``cavity-env`` argument lists of the reproduction."""
    return [
        *(["press-release", "--scenario", s, "--out", out] for s in scenes),
        ["sweep", *(a for s in scenes for a in ("--scenario", s)), "--out", out],
        *(["integrators", "--scenario", s, "--out", out] for s in scenes),
    ]


def quick_commands(out: str) -> list[list[str]]:
    """A smoke run of every command on press_sphere: short runs, two forces, two steps, no plots."""
    scene = SCENES[0]
    commands = [
        ["press-release", "--scenario", scene],
        ["sweep", "--scenario", scene, "--forces", "0.01", "1", "--refine", "1"],
        ["integrators", "--scenario", scene, "--dt-ms", "0.5", "1", "--integrators", "explicit_euler", "rk4"],
    ]
    return [[*c, *QUICK_SETS, "--out", out] for c in commands]


def _shown(command: Sequence[str]) -> str:
    """A command as RESULTS.md shows it: the output folder relative to the root where it is inside."""
    out = Path(command[-1])
    shown = out.relative_to(ROOT) if out.is_absolute() and out.is_relative_to(ROOT) else out
    return shlex.join([*command[:-1], str(shown)])


def results_markdown(
    out: Path, commands: list[list[str]], scenes: Sequence[str], timings: list[tuple[str, float]]
) -> str:
    """The RESULTS.md text from the tables the commands wrote into ``out``."""
    from cavity_env.experiments.studies import PERMANENT_SET

    def read(name: str) -> str:
        return (out / name).read_text().strip()

    lines = [
        "# The paper's experiment, with numbers",
        "",
        "Made by `.venv/bin/python benchmarks/reproduce_paper.py` (from the repository root), which runs:",
        "",
        "```bash",
        *(f"cavity-env {_shown(c)}" for c in commands),
        "```",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()},"
        f" {platform.system()}. Wall time per command: "
        + ", ".join(f"`{name}` {t:.0f} s" for name, t in timings)
        + ".",
        "",
        "Shape error: RMS vertex displacement from the rest shape over the bounding radius."
        " Dent depth: mean displacement of the pressed vertices along the press. Recovery: seconds after"
        " release until the shape error falls, and stays, under 1 %.",
        "",
        "## Press 2 s, release, run to 6 s",
        "",
    ]
    for scene in scenes:
        lines += [
            f"### {scene}",
            "",
            read(f"{scene}_summary.md"),
            "",
            f"![curves]({scene}_curves.png)",
            "",
            f"![snapshots: (a) plain, (b) shape-preserving]({scene}_snapshots.png)",
            "",
            f"Time series: [`{scene}_timeseries.csv`]({scene}_timeseries.csv).",
            "",
        ]
    lines += [
        "## Force sweep and critical force",
        "",
        "Critical force: the smallest press after which the plain model no longer recovers to 1 % shape"
        " error (bisected between the swept forces). Permanent set: still deformed by more than"
        f" {100 * PERMANENT_SET:g} % of the radius 4 s after release.",
        "",
        read("critical_forces.md"),
        "",
        "![sweep](sweep.png)",
        "",
    ]
    for scene in scenes:
        lines += [f"### {scene}", "", read(f"sweep_{scene}.md"), ""]
    lines += ["All points: [`sweep.csv`](sweep.csv).", "", "## Integrators at the paper's steps", ""]
    for scene in scenes:
        lines += [
            f"### {scene} (shape-preserving model)",
            "",
            "Deviation: the largest RMS vertex distance from an RK4 run at a quarter of the finest step, over"
            " the bounding radius, over the whole run. *(beyond)*: the step exceeds the integrator's"
            " stable-step estimate (allowed here with `simulation.allow_unstable_dt`).",
            "",
            read(f"integrators_{scene}.md"),
            "",
            f"![integrators](integrators_{scene}.png)",
            "",
        ]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Run every command, then write RESULTS.md; the first failing command's status otherwise."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.paper", description=__doc__)
    add_output_args(parser, PAPER_RESULTS, "press_sphere only, 0.1 s runs, no plots (seconds)")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    out = output_dir(args, PAPER_RESULTS, "paper").resolve()
    from cavity_env.cli import main as cli

    commands = quick_commands(str(out)) if args.quick else full_commands(str(out))
    scenes = SCENES[:1] if args.quick else SCENES
    timings = []
    for command in commands:
        log(f"$ cavity-env {shlex.join(command)}")
        started = time.perf_counter()
        code = cli(command)
        if code != 0:
            return code
        timings.append((shlex.join(command[:-2]), time.perf_counter() - started))  # without --out
    write_text(out / "RESULTS.md", results_markdown(out, commands, scenes, timings))
    return 0
