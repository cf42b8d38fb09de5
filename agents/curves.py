"""The learning curve of a run: ``eval_curve.csv``, one row per periodic evaluation.

Written by :class:`agents.callbacks.FixedSeedEval`, read by the report and by ``agents.evaluate``
(which quotes a run's episodes to success). No SB3 import here: evaluation starts fast.
"""

from __future__ import annotations

import csv
from pathlib import Path

SUCCESS_TARGET = 0.8
"""Success rate whose first periodic evaluation counts as "episodes to success"."""

CURVE_FIELDS = (
    "timesteps",
    "episodes",
    "wall_s",
    "success_rate",
    "goal_error_mm",
    "effort",
    "steps_to_success",
    "eval_wall_s",
)
"""Columns of ``eval_curve.csv``: env steps and training episodes so far, training wall-clock time
(evaluations excluded), then the evaluation's summary."""


def read_curve(path: Path) -> list[dict[str, float]]:
    """Rows of an ``eval_curve.csv`` as floats (``steps_to_success`` NaN where no episode succeeded)."""
    with open(path, newline="") as f:
        return [
            {k: float(v) if v not in ("", "None") else float("nan") for k, v in row.items()}
            for row in csv.DictReader(f)
        ]


def episodes_to_success(curve: list[dict[str, float]], target: float = SUCCESS_TARGET) -> float | None:
    """Training episodes at the first periodic evaluation with success >= ``target`` (None if never)."""
    for row in curve:
        if row["success_rate"] >= target:
            return row["episodes"]
    return None


def wall_to_success(curve: list[dict[str, float]], target: float = SUCCESS_TARGET) -> float | None:
    """Training wall-clock seconds (evaluations excluded) at the first periodic evaluation with success
    >= ``target`` (None if never)."""
    for row in curve:
        if row["success_rate"] >= target:
            return row["wall_s"]
    return None
