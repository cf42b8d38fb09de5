"""Progress output: on stderr, so that the tables a benchmark prints on stdout stay clean."""

from __future__ import annotations

import sys


def log(msg: str) -> None:
    """One progress line on stderr, flushed at once."""
    print(msg, file=sys.stderr, flush=True)
