"""Summary figures of one press-release trace: dent, residual shape error, volume, recovery, stability."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.experiments.trace import PressSetup, Trace

RECOVERY_THRESHOLD = 0.01
"""Shape error (fraction of the bounding radius) under which a model counts as recovered."""

STEADY_WINDOW_S = 0.5
"""Window at the end of the press over which the dent's steadiness is measured, s."""


@dataclass(frozen=True)
class Summary:
    """The summary figures of one model (``None`` where a figure was not reached)."""

    dent_depth_end_of_press_m: float | None
    """Dent depth at release, m."""
    dent_change_last_0_5s: float | None
    """Relative change of the dent depth over the last 0.5 s of the press (steadiness)."""
    shape_error_end_of_press: float | None
    """Shape error at release."""
    residual_shape_error_1s: float | None
    """Shape error 1 s after release."""
    residual_shape_error_4s: float | None
    """Shape error 4 s after release (None if the run is shorter)."""
    final_shape_error: float | None
    """Shape error at the end of the run."""
    max_shape_error: float | None
    """Largest shape error of the run."""
    min_volume_ratio: float | None
    """Smallest enclosed volume over rest volume (negative: turned inside out)."""
    recovery_time_s: float | None
    """Seconds after release until the shape error falls, and stays, under 1 % (None if never)."""
    stable: bool
    """No divergence (finite, bounded strain and displacement) during the run."""
    unstable_at_s: float | None
    """Time of the divergence, s (None if stable)."""
    failure: str | None
    """What ended the run early (None if stable)."""
    wall_s: float
    """Wall-clock time of the run, s."""


def _at(trace: Trace, t: float) -> float | None:
    """The shape error at time ``t`` (linear between samples); None outside the run or after a divergence."""
    if t > trace.t_s[-1] + 1e-9:
        return None
    value = float(np.interp(t, trace.t_s, trace.shape_error))
    return value if math.isfinite(value) else None


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def recovery_time(t_s: FloatArray, error: FloatArray, release_s: float, threshold: float) -> float | None:
    """Seconds after ``release_s`` until ``error`` falls under ``threshold`` for good (None if never)."""
    after = t_s >= release_s - 1e-12
    t, e = t_s[after], error[after]
    if e.size == 0 or not np.all(np.isfinite(e)) or e[-1] >= threshold:
        return None
    above = np.flatnonzero(e >= threshold)
    if above.size == 0:
        return 0.0
    i = int(above[-1])
    # Linear crossing between the last sample above and the first below: the sampling is coarse.
    frac = (e[i] - threshold) / (e[i] - e[i + 1])
    return float(t[i] + frac * (t[i + 1] - t[i]) - release_s)


def summarize(trace: Trace, setup: PressSetup) -> Summary:
    """The summary figures of one trace."""
    release = setup.release_s
    t = trace.t_s
    dent_end = float(np.interp(release, t, trace.dent_depth_m))
    dent_before = float(np.interp(release - STEADY_WINDOW_S, t, trace.dent_depth_m))
    change = abs(dent_end - dent_before) / abs(dent_end) if dent_end != 0.0 else math.nan
    with np.errstate(invalid="ignore"):
        max_se = float(np.nanmax(trace.shape_error)) if np.any(np.isfinite(trace.shape_error)) else math.nan
        min_vr = float(np.nanmin(trace.volume_ratio)) if np.any(np.isfinite(trace.volume_ratio)) else math.nan
    return Summary(
        dent_depth_end_of_press_m=_finite(dent_end),
        dent_change_last_0_5s=_finite(change) if release >= STEADY_WINDOW_S else None,
        shape_error_end_of_press=_at(trace, release),
        residual_shape_error_1s=_at(trace, release + 1.0),
        residual_shape_error_4s=_at(trace, release + 4.0),
        final_shape_error=_finite(float(trace.shape_error[-1])),
        max_shape_error=_finite(max_se),
        min_volume_ratio=_finite(min_vr),
        recovery_time_s=recovery_time(t, trace.shape_error, release, RECOVERY_THRESHOLD),
        stable=trace.stable,
        unstable_at_s=trace.unstable_at_s,
        failure=trace.failure,
        wall_s=trace.wall_s,
    )


def summary_dict(summary: Summary) -> dict[str, Any]:
    """A JSON-ready dict of a summary (None stays None)."""
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in vars(summary).items()
    }
