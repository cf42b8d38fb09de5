"""The press-release experiment with and without a support plane under the pinned cap, side by side.

Run from the repository root::

    python -m cavity_env.experiments.support          # both scenes; benchmarks/press_release/support.md
    python -m cavity_env.experiments.support --quick  # press_sphere, 0.3 s press, 0.6 s run; prints only

Without the support (the paper's set-up, the pinned reproduction) the plain model is pressed through
its own pinned base; on the support it piles against the plane. The shape-preserving model barely
reaches the base either way.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from cavity_env.experiments.press_release import SUPPORT_LAW, run_press_release
from cavity_env.experiments.report import setup_line, summary_table

SCENES = ("press_sphere", "press_stomach")
OUT = Path(__file__).resolve().parents[2] / "benchmarks" / "press_release" / "support.md"
QUICK = {"press.press_s": 0.3, "press.duration_s": 0.6}


def report(scenes: Sequence[str], overrides: dict[str, float] | None = None) -> str:
    """Markdown: for each scene, the summary table without and with the support plane."""
    law = SUPPORT_LAW
    lines = [
        "# Press-release with a support plane under the pinned cap",
        "",
        "Command: `python -m cavity_env.experiments.support`",
        "",
        "The support is a static half-space through the outermost pinned vertex, its normal pointing back"
        f" into the body; contact law k = {law.stiffness:g} N/m^{law.exponent:g}, exponent {law.exponent:g},"
        f" damping {law.damping:g} s/m, no friction. 'without' is the paper's set-up (the pinned"
        " reproduction in RESULTS.md); 'with' adds the plane, nothing else changes.",
        "",
    ]
    for name in scenes:
        for support in (False, True):
            result = run_press_release(name, overrides, support=support)
            lines += [
                f"## {name}, {'with' if support else 'without'} the support",
                "",
                setup_line(result),
                "",
            ]
            lines += [summary_table(result), ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run both scenes (or the quick one) and write (or print) the report."""
    parser = argparse.ArgumentParser(prog="python -m cavity_env.experiments.support", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="press_sphere only, short press; prints only")
    parser.add_argument("--out", type=Path, default=None, help=f"report file (default {OUT.name} in results)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    text = report(SCENES[:1], QUICK) if args.quick else report(SCENES)
    print(text)
    if args.out is not None or not args.quick:
        path = OUT if args.out is None else args.out
        path.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
