"""Direction vectors as people give them: unit length, without overflow or underflow on the way."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def unit_vector(vec: ArrayLike) -> tuple[float, float, float]:
    """The unit vector along ``vec`` (3 finite numbers, not all zero), as a tuple of floats.

    The vector is divided by its largest absolute component before the norm is taken, so the norm
    is of a vector with components in [-1, 1] and one of them +-1: ``[0, 0, -1e200]`` (whose plain norm
    overflows to inf) gives ``(0, 0, -1)``, and ``[1e-300, 0, 0]`` (whose squared norm underflows to 0)
    gives ``(1, 0, 0)``. An axis-aligned unit vector comes back bit for bit. Raises ``ValueError`` for a
    zero or non-finite vector, or one that is not 3 numbers.
    """
    try:
        v = np.asarray(vec, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"must be 3 numbers, got {vec!r}") from None
    if v.shape != (3,):
        raise ValueError(f"must be 3 numbers, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("must be a finite vector")
    peak = float(np.max(np.abs(v)))
    if peak == 0.0:
        raise ValueError("must be a non-zero vector")
    scaled = v / peak
    unit = scaled / np.sqrt(scaled @ scaled)
    return (float(unit[0]), float(unit[1]), float(unit[2]))
