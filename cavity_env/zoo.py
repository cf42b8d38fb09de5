"""Where the shipped rl-zoo3 hyper-parameter files are: ``python -m cavity_env.zoo ppo`` prints the path.

The files (``ppo.yml``, ``sac.yml``: SAC with HER) live in the shipped scene folder's ``zoo/``
subfolder, so a wheel install has them too, keyed by env id (``CavityReach-v0``,
``CavityReach-Sphere-v0``, ...)::

    python -m rl_zoo3.train --algo ppo --env CavityReach-Sphere-v0 --gym-packages cavity_env \\
        --conf-file "$(python -m cavity_env.zoo ppo)"
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from cavity_env.scene import shipped_dir

ALGOS = ("ppo", "sac")
"""Algorithms with a shipped hyper-parameter file (``sac`` is SAC with ``HerReplayBuffer``)."""


def zoo_dir() -> Path:
    """The folder of the shipped rl-zoo3 files (inside the installed package, or the checkout's)."""
    return shipped_dir() / "zoo"


def config_path(algo: str) -> Path:
    """Path of the rl-zoo3 hyper-parameter file for ``algo`` (one of :data:`ALGOS`); it exists."""
    if algo not in ALGOS:
        raise ValueError(f"algo: {algo!r} has no shipped rl-zoo3 file; choose one of {list(ALGOS)}")
    path = zoo_dir() / f"{algo}.yml"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the shipped rl-zoo3 file is missing (a broken install?)")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Print the path of the file for the algorithm named on the command line."""
    parser = argparse.ArgumentParser(
        prog="python -m cavity_env.zoo",
        description="Print the path of a shipped rl-zoo3 hyper-parameter file (for --conf-file).",
    )
    parser.add_argument("algo", choices=ALGOS, help="algorithm: ppo, or sac (SAC with HER)")
    args = parser.parse_args(argv)
    try:
        print(config_path(args.algo))
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
