"""The divergence guard: which environments of a batch have left any physical regime.

It flags environments whose state is non-finite or blown up (edge strain or displacement past
:class:`GuardLimits`); it never clamps or repairs anything. A flagged step is an outcome for the
caller to report (the env ends that episode), not a state to continue from.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cavity_env.arrays import FloatArray
from cavity_env.physics.model import Model


@dataclass(frozen=True)
class GuardLimits:
    """Thresholds past which a state counts as diverged."""

    max_strain: float = 20.0
    """Largest allowed edge stretch ``|L / r - 1|``."""
    max_displacement: float = 100.0
    """Largest allowed vertex displacement from rest, in bounding radii."""


DEFAULT_LIMITS = GuardLimits()
"""The limits the envs and goal settling judge by."""


def guard_measures(model: Model, x: FloatArray, v: FloatArray) -> dict[str, FloatArray]:
    """What the guard judges, per environment (B,): the NumPy reference of the compiled summary.

    ``finite`` (1.0 if every value of ``x`` and ``v`` is finite, else 0.0), ``max_strain`` (largest
    edge stretch ``|L / r - 1|``) and ``max_displacement`` (largest vertex distance from rest over the
    bounding radius).
    """
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.isfinite(x).all(axis=(1, 2)) & np.isfinite(v).all(axis=(1, 2))
        d = x - model.rest_positions
        disp = np.sqrt(np.max(np.einsum("bnk,bnk->bn", d, d), axis=1)) / model.bounding_radius
        dx = x[:, model.edges[:, 0]] - x[:, model.edges[:, 1]]
        strain = np.max(np.abs(np.linalg.norm(dx, axis=2) / model.rest_length - 1.0), axis=1)
    return {
        "finite": finite.astype(np.float64),
        "max_strain": strain.astype(np.float64),
        "max_displacement": disp.astype(np.float64),
    }


def judge(measures: Mapping[str, FloatArray], limits: GuardLimits = DEFAULT_LIMITS) -> NDArray[np.bool_]:
    """Divergence flags (B,) from :func:`guard_measures` (or the compiled summary's same keys).

    A NaN measure counts as past its limit.
    """
    with np.errstate(invalid="ignore"):
        blown = ~(measures["max_displacement"] <= limits.max_displacement) | ~(
            measures["max_strain"] <= limits.max_strain
        )
    return np.asarray((measures["finite"] != 1.0) | blown)


def unstable_mask(
    model: Model, x: FloatArray, v: FloatArray, limits: GuardLimits = DEFAULT_LIMITS
) -> NDArray[np.bool_]:
    """Per-environment divergence flags (B,): non-finite state, blown-up strain or displacement."""
    return judge(guard_measures(model, x, v), limits)
