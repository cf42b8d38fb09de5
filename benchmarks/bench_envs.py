"""``python -m benchmarks.envs`` under its old name, which the README quotes."""

from __future__ import annotations

if __name__ == "__main__":
    from benchmarks.envs.cli import main

    raise SystemExit(main())
