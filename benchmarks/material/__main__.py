"""``python -m benchmarks.material``: see :mod:`benchmarks.material`."""

from benchmarks.material.cli import main

raise SystemExit(main())
