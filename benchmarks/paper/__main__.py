"""``python -m benchmarks.paper``: see :mod:`benchmarks.paper`."""

from benchmarks.paper.cli import main

raise SystemExit(main())
