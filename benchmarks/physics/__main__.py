"""``python -m benchmarks.physics``: see :mod:`benchmarks.physics`."""

from benchmarks.physics.cli import main

raise SystemExit(main())
