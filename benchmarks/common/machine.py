"""What machine a benchmark ran on: CPU model, cores, load average, thread counts, versions, commit."""

from __future__ import annotations

import importlib.util
import os
import platform
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np

from benchmarks.common.outputs import ROOT


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo (or platform's guess)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def cores() -> int:
    """CPUs this process may run on (its affinity; ``nproc``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def load_average() -> tuple[float, float, float]:
    """The 1, 5 and 15 minute load averages."""
    one, five, fifteen = os.getloadavg()
    return one, five, fifteen


def has_mujoco() -> bool:
    """True if MuJoCo (the ``bench`` extra) is importable; the MuJoCo parts of a study need it."""
    return importlib.util.find_spec("mujoco") is not None


def threading_layer() -> str:
    """numba's threading layer, or "not started" before the first parallel kernel has run."""
    try:
        return str(numba.threading_layer())
    except ValueError:
        return "not started"


def thread_counts() -> dict[str, str]:
    """numba's threads and layer, and the BLAS / OpenMP thread settings of the environment."""
    out = {"numba_threads": str(numba.get_num_threads()), "numba_threading_layer": threading_layer()}
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        out[var] = os.environ.get(var, "unset")
    if "torch" in sys.modules:  # never imported here just to ask
        out["torch_threads"] = str(sys.modules["torch"].get_num_threads())
    return out


def _git(*args: str) -> str:
    return subprocess.run(
        ["git", *args], capture_output=True, text=True, check=False, cwd=ROOT
    ).stdout.strip()


def git_commit(paths: Sequence[str] = ("benchmarks", "cavity_env")) -> str:
    """The short commit, marked when ``paths`` have uncommitted changes ("" outside a checkout)."""
    try:
        commit = _git("rev-parse", "--short", "HEAD")
        dirty = _git("status", "--porcelain", "--", *paths)
    except OSError:
        return ""
    return f"{commit} (with uncommitted changes)" if commit and dirty else commit


def machine_info(load_start: tuple[float, ...] | None = None) -> dict[str, str]:
    """Everything above, as strings: for a results header or a JSON record."""
    info = {"cpu": cpu_model(), "cores": str(cores())}
    info.update(thread_counts())
    if load_start is not None:
        info["load_average_at_start"] = " ".join(f"{x:.2f}" for x in load_start)
    info["load_average_now"] = " ".join(f"{x:.2f}" for x in load_average())
    info.update(python=platform.python_version(), numpy=np.__version__, numba=numba.__version__)
    if has_mujoco():
        import mujoco

        info["mujoco"] = mujoco.__version__
    info.update(platform=platform.platform(), git_commit=git_commit())
    return info


def describe_machine(load_start: tuple[float, ...]) -> str:
    """One sentence for a results header: CPUs, model, threads, versions, the load at start and now."""
    n = cores()
    start = ", ".join(f"{x:.1f}" for x in load_start)
    now = ", ".join(f"{x:.1f}" for x in load_average())
    return (
        f"{n} CPUs (nproc), {cpu_model()}; numba {numba.__version__} with {numba.get_num_threads()} threads"
        f" ({threading_layer()}); NumPy {np.__version__}; Python {platform.python_version()}. Load average"
        f" (1, 5, 15 min) at the start {start}, at the end {now} (a load above {n} means other jobs shared"
        " these cores: absolute rates are low, ratios hold)"
    )
