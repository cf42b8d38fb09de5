"""Another learner beside PPO: PPO's committed rows, seed statistics, table cells and curves.

What the learner benchmarks (:mod:`benchmarks.agents.sac_her`, :mod:`benchmarks.agents.shac`) share:
PPO's entry of ``benchmarks/results/agents.json`` for a scene, the mean and 95 % Student-t interval over
training seeds, the cells of a learner's summary row and its learning curves on two axes (env steps,
training wall-clock).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import RESULTS

AGENTS_JSON = RESULTS / "agents.json"
"""PPO's committed results: one entry per scene with its training seeds
(:mod:`benchmarks.agents.run_benchmark`)."""

TEST_KEYS = ("success_rate", "goal_error_mm", "effort")
"""Per-seed test figures summarised over the seeds."""


def ppo_entry(scenario: str, path: Path = AGENTS_JSON) -> dict[str, Any] | None:
    """PPO's entry for ``scenario`` in ``path`` (its ``ppo`` list holds one dict per seed), or None."""
    if not path.exists():
        return None
    return next((dict(e) for e in json.loads(path.read_text()) if e["scenario"] == scenario), None)


def mean_ci(values: Sequence[float]) -> tuple[float, float]:
    """Mean and the 95 % Student-t half-width over the seeds (:func:`agents.report.t_ci95`)."""
    from agents.report import t_ci95

    return float(np.mean(values)), t_ci95(values)


def seed_stats(
    tests: Sequence[Mapping[str, Any]], runs: Sequence[Mapping[str, Any]], run_keys: Sequence[str]
) -> dict[str, tuple[float, float]]:
    """Mean and interval of each :data:`TEST_KEYS` figure of the seeds' test evaluations ``tests`` and
    of each ``run_keys`` figure of their training records ``runs``."""
    stats = {key: mean_ci([t[key] for t in tests]) for key in TEST_KEYS}
    stats.update({key: mean_ci([r[key] for r in runs]) for key in run_keys})
    return stats


def ppo_stats(entry: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    """:func:`seed_stats` of PPO's seeds in an ``agents.json`` entry (test figures from their ``eval``)."""
    seeds = entry["ppo"]
    return seed_stats([s["eval"] for s in seeds], seeds, ("train_wall_s", "cpu_s", "env_steps_per_s"))


def fmt_pct(mean: float, half: float) -> str:
    """A success rate and its interval, in percent."""
    return f"{mean * 100:.0f} ± {half * 100:.0f} %"


def fmt_reached(walls: Sequence[float | None] | None) -> str:
    """Mean wall-clock over the seeds that reached a level, with how many did."""
    if walls is None:
        return "-"
    got = [w for w in walls if w is not None]
    if not got:
        return f"not reached (0/{len(walls)})"
    return f"{np.mean(got):.0f} s ({len(got)}/{len(walls)} seeds)"


def summary_cells(
    label: str, stats: Mapping[str, tuple[float, float]], env_steps: float, wall_s: float, cpu_s: float
) -> list[str]:
    """A summary row's first cells: label, test success, final goal error, effort (each mean ± interval
    over the seeds), env steps per seed, training wall-clock (CPU seconds) and env-steps/s."""
    return [
        label,
        fmt_pct(*stats["success_rate"]),
        "{:.3f} ± {:.3f}".format(*stats["goal_error_mm"]),
        "{:.3f} ± {:.3f}".format(*stats["effort"]),
        f"{env_steps:,.0f}",
        f"{wall_s:.0f} s ({cpu_s:.0f} CPU s)",
        f"{env_steps / wall_s:.0f}" if wall_s > 0 else "-",
    ]


def plot_curves(
    axes: Sequence[Any], curves: Sequence[Sequence[Mapping[str, float]]], label: str, **style: Any
) -> None:
    """Validation success (%) of each curve against env steps on ``axes[0]`` and training wall-clock on
    ``axes[1]``; ``label`` on the first curve of each axis."""
    for i, curve in enumerate(curves):
        success = [100 * row["success_rate"] for row in curve]
        for ax, key in zip(axes, ("timesteps", "wall_s"), strict=True):
            ax.plot([row[key] for row in curve], success, label=label if i == 0 else None, **style)
