"""Reproduce the paper's experiment with numbers: every table, CSV and figure in benchmarks/press_release/.

Run from the repository root:

    .venv/bin/python benchmarks/reproduce_paper.py

It runs, in-process, exactly these commands and then writes ``benchmarks/press_release/RESULTS.md``
from the tables they wrote:

    cavity-env press-release --scenario press_sphere  --out benchmarks/press_release
    cavity-env press-release --scenario press_stomach --out benchmarks/press_release
    cavity-env sweep --scenario press_sphere --scenario press_stomach --out benchmarks/press_release
    cavity-env integrators --scenario press_sphere  --out benchmarks/press_release
    cavity-env integrators --scenario press_stomach --out benchmarks/press_release
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = Path("benchmarks") / "press_release"
SCENES = ("press_sphere", "press_stomach")

COMMANDS = [
    *(["press-release", "--scenario", s, "--out", str(OUT)] for s in SCENES),
    ["sweep", *(a for s in SCENES for a in ("--scenario", s)), "--out", str(OUT)],
    *(["integrators", "--scenario", s, "--out", str(OUT)] for s in SCENES),
]


def _read(name: str) -> str:
    return (ROOT / OUT / name).read_text().strip()


def results_markdown(timings: list[tuple[str, float]]) -> str:
    """The RESULTS.md text from the tables the commands wrote."""
    from cavity_env.experiments.studies import PERMANENT_SET

    lines = [
        "# The paper's experiment, with numbers",
        "",
        "Made by `.venv/bin/python benchmarks/reproduce_paper.py` (from the repository root), which runs:",
        "",
        "```bash",
        *(f"cavity-env {shlex.join(c)}" for c in COMMANDS),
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
    for scene in SCENES:
        lines += [
            f"### {scene}",
            "",
            _read(f"{scene}_summary.md"),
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
        _read("critical_forces.md"),
        "",
        "![sweep](sweep.png)",
        "",
    ]
    for scene in SCENES:
        lines += [f"### {scene}", "", _read(f"sweep_{scene}.md"), ""]
    lines += ["All points: [`sweep.csv`](sweep.csv).", "", "## Integrators at the paper's steps", ""]
    for scene in SCENES:
        lines += [
            f"### {scene} (shape-preserving model)",
            "",
            "Deviation: the largest RMS vertex distance from an RK4 run at a quarter of the finest step, over"
            " the bounding radius, over the whole run. *(beyond)*: the step exceeds the integrator's"
            " stable-step estimate (allowed here with `simulation.allow_unstable_dt`).",
            "",
            _read(f"integrators_{scene}.md"),
            "",
            f"![integrators](integrators_{scene}.png)",
            "",
        ]
    return "\n".join(lines) + "\n"


def main() -> int:
    """Run every command, then write RESULTS.md."""
    os.chdir(ROOT)
    sys.path.insert(0, str(ROOT))
    from cavity_env.cli import main as cli

    timings = []
    for command in COMMANDS:
        print(f"$ cavity-env {shlex.join(command)}", file=sys.stderr, flush=True)
        started = time.perf_counter()
        code = cli(command)
        if code != 0:
            return code
        timings.append((shlex.join(command[:-2]), time.perf_counter() - started))
    (ROOT / OUT / "RESULTS.md").write_text(results_markdown(timings))
    print(f"wrote {OUT / 'RESULTS.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
