"""Where results go: ``--quick`` and ``--out`` for every benchmark, and the committed results folders.

A full run writes its committed results (``benchmarks/results/``, ``benchmarks/press_release/``);
``--quick`` writes to a new temporary folder or to ``--out``, and refuses a committed folder, so that a
smoke run never overwrites results the README quotes.
"""

from __future__ import annotations

import argparse
import shlex
import tempfile
from collections.abc import Sequence
from pathlib import Path

from benchmarks.common.progress import log

ROOT = Path(__file__).resolve().parents[2]
"""The repository root."""

RESULTS = ROOT / "benchmarks" / "results"
"""The committed results of the physics, envs, tradeoff and agents benchmarks."""

COMMITTED = (RESULTS, ROOT / "benchmarks" / "press_release")
"""Folders of committed results: never written by ``--quick``."""


def add_output_args(parser: argparse.ArgumentParser, default_out: Path, quick: str) -> None:
    """``--quick`` (described by ``quick``) and ``--out``."""
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{quick}; writes to a new temporary folder (or --out), never to the committed results",
    )
    shown = default_out.relative_to(ROOT) if default_out.is_relative_to(ROOT) else default_out
    parser.add_argument(
        "--out", type=Path, default=None, help=f"results folder (default {shown}; --quick: a temporary one)"
    )


def is_committed(path: Path) -> bool:
    """True if ``path`` is one of :data:`COMMITTED` or inside one."""
    resolved = path.resolve()
    return any(resolved == c or c in resolved.parents for c in COMMITTED)


def output_dir(args: argparse.Namespace, default_out: Path, name: str) -> Path:
    """The folder a run writes to (created): ``--out``, else ``default_out``, else for ``--quick`` a new
    temporary folder; ``--quick`` into a committed folder exits with an error."""
    if args.out is not None:
        out = Path(args.out)
    elif args.quick:
        out = Path(tempfile.mkdtemp(prefix=f"bench-{name}-"))
    else:
        out = default_out
    if args.quick and is_committed(out):
        raise SystemExit(f"--quick writes no committed results: {out} is one; pick another --out")
    out.mkdir(parents=True, exist_ok=True)
    return out


def command_line(module: str, argv: Sequence[str]) -> str:
    """The command that ran, for a results header (``--out`` and its value left out)."""
    shown: list[str] = []
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--out":
            skip = True
        elif not arg.startswith("--out="):
            shown.append(arg)
    return shlex.join(["python", "-m", module, *shown])


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` and say so on stderr."""
    path.write_text(text)
    log(f"wrote {path}")
    return path
