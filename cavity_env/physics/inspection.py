"""One look at a batch's state: the divergence guard's verdict and the diagnostics an env reports.

An env needs, after every control step, whether each environment diverged
(:func:`~cavity_env.physics.guard.unstable_mask`) and its shape error and volume ratio
(:mod:`cavity_env.physics.diagnostics`). :func:`inspect_state` gives all of it as an
:class:`Inspection` from one pass over the state (:meth:`cavity_env.physics.Simulator.inspect` calls
it with the simulator's prepared kernel arrays): ``backend="numba"`` (and ``"auto"``) runs the
compiled pass of :mod:`cavity_env.physics.kernels`, ``"numpy"`` the reference functions. The two agree
to round-off (tests/physics/test_inspection.py); their flags agree except for a measure within
round-off of its limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cavity_env.arrays import FloatArray
from cavity_env.physics.diagnostics import shape_error, volume_ratio
from cavity_env.physics.model import Model

if TYPE_CHECKING:
    from cavity_env.physics.kernels import Prepared
from cavity_env.physics.guard import DEFAULT_LIMITS, GuardLimits, guard_measures, judge

BACKENDS = ("auto", "numpy", "numba")


@dataclass(frozen=True)
class Inspection:
    """Per-environment verdict and diagnostics of one batched state, each (B,)."""

    unstable: NDArray[np.bool_]
    """The guard's flag: non-finite state, or strain or displacement past :class:`GuardLimits`."""
    max_strain: FloatArray
    """Largest edge stretch ``|L / r - 1|``."""
    max_displacement: FloatArray
    """Largest vertex distance from rest, in bounding radii."""
    shape_error: FloatArray
    """RMS vertex displacement from rest over the bounding radius."""
    volume_ratio: FloatArray
    """Enclosed volume over rest volume (negative once the surface has turned inside out)."""


def inspect_state(
    model: Model,
    x: FloatArray,
    v: FloatArray,
    limits: GuardLimits = DEFAULT_LIMITS,
    backend: str = "auto",
    prepared: Prepared | None = None,
) -> Inspection:
    """The guard's verdict and the diagnostics of positions and velocities ``x``, ``v`` (B, N, 3).

    ``prepared``: the model's kernel arrays where the caller keeps them (else built for this call).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not one of {list(BACKENDS)}")
    shape: FloatArray
    volume: FloatArray
    if backend == "numpy":
        measures = guard_measures(model, x, v)
        with np.errstate(all="ignore"):  # a diverged state's diagnostics may overflow; it is flagged
            shape = shape_error(model, x).astype(np.float64)
            volume = volume_ratio(model, x).astype(np.float64)
    else:
        from cavity_env.physics import kernels

        dtype = model.float_dtype
        measures = kernels.inspect(
            model if prepared is None else prepared,
            np.ascontiguousarray(x, dtype=dtype),
            np.ascontiguousarray(v, dtype=dtype),
        )
        shape, volume = measures["shape_error"], measures["volume_ratio"]
    return Inspection(
        unstable=judge(measures, limits),
        max_strain=measures["max_strain"],
        max_displacement=measures["max_displacement"],
        shape_error=shape,
        volume_ratio=volume,
    )
