"""``python -m benchmarks.tradeoff``: see :mod:`benchmarks.tradeoff`."""

from benchmarks.tradeoff.cli import main

raise SystemExit(main())
