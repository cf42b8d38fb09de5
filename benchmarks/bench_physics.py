"""``python -m benchmarks.physics`` under its old name, which the README quotes."""

from __future__ import annotations

if __name__ == "__main__":
    from benchmarks.physics.cli import main

    raise SystemExit(main())
