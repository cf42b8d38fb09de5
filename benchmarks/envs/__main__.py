"""``python -m benchmarks.envs``: see :mod:`benchmarks.envs`."""

from benchmarks.envs.cli import main

raise SystemExit(main())
