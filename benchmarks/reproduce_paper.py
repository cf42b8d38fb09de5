"""Reproduce the paper's experiment with numbers: ``python -m benchmarks.paper`` under its old name.

Run from the repository root (the README's command)::

    .venv/bin/python benchmarks/reproduce_paper.py [--quick] [--out DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run by path: make `benchmarks` importable
    from benchmarks.paper.cli import main

    raise SystemExit(main())
