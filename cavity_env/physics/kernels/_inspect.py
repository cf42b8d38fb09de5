"""The compiled one-pass inspection of a batch's state: the guard's measures and the env's diagnostics.

One read of each environment's ``x`` and ``v`` (B, N, 3), one environment per iteration, gives what
:func:`cavity_env.physics.guard.unstable_mask`, :func:`~cavity_env.physics.diagnostics.shape_error`
and :func:`~cavity_env.physics.diagnostics.enclosed_volume` compute with several NumPy passes and
(B, E, 3) / (B, F, 3) gathers. Sums run in float64 whatever the model dtype, each environment in its own
iteration, so an environment's values do not depend on the batch it sits in; edge lengths are taken in
the model dtype, as the kernel takes them, so the rest shape has zero strain in float32 too.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from cavity_env.physics.kernels._core import OPTIONS

# Columns of the (B, 5) output.
FINITE, MAX_STRAIN, MAX_DISP2, SQ_DISP, VOLUME6 = range(5)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def inspect_one(x, v, ei, ej, rest_length, faces, rest, out):  # type: ignore[no-untyped-def]
    """Measures of one environment (N, 3) into ``out`` (5,), float64.

    ``out``: 1.0 if every value of ``x`` and ``v`` is finite else 0.0; the largest ``|L / r - 1|``
    over edges; the largest squared displacement from rest; the sum of squared displacements; six
    times the signed volume (sum of ``a . (b x c)`` over faces).
    """
    finite = 1.0
    disp2_max = 0.0
    disp2_sum = 0.0
    for i in range(x.shape[0]):
        d0 = np.float64(x[i, 0]) - rest[i, 0]
        d1 = np.float64(x[i, 1]) - rest[i, 1]
        d2 = np.float64(x[i, 2]) - rest[i, 2]
        d = d0 * d0 + d1 * d1 + d2 * d2
        disp2_sum += d
        if d > disp2_max or d != d:  # a NaN sticks, as in NumPy's max
            disp2_max = d
        for k in range(3):
            if not (np.isfinite(x[i, k]) and np.isfinite(v[i, k])):
                finite = 0.0
    strain_max = 0.0
    for e in range(ei.shape[0]):
        i = ei[e]
        j = ej[e]
        d0 = x[i, 0] - x[j, 0]  # the length in the model dtype, as the kernel computes it: 0 strain at rest
        d1 = x[i, 1] - x[j, 1]
        d2 = x[i, 2] - x[j, 2]
        strain = abs(np.float64(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)) / rest_length[e] - 1.0)
        if strain > strain_max or strain != strain:
            strain_max = strain
    volume6 = 0.0
    for t in range(faces.shape[0]):
        a = faces[t, 0]
        b = faces[t, 1]
        c = faces[t, 2]
        bx, by, bz = np.float64(x[b, 0]), np.float64(x[b, 1]), np.float64(x[b, 2])
        cx, cy, cz = np.float64(x[c, 0]), np.float64(x[c, 1]), np.float64(x[c, 2])
        volume6 += (
            x[a, 0] * (by * cz - bz * cy) + x[a, 1] * (bz * cx - bx * cz) + x[a, 2] * (bx * cy - by * cx)
        )
    out[FINITE] = finite
    out[MAX_STRAIN] = strain_max
    out[MAX_DISP2] = disp2_max
    out[SQ_DISP] = disp2_sum
    out[VOLUME6] = volume6


@nb.njit(**OPTIONS)  # type: ignore[misc]
def inspect_serial(x, v, ei, ej, rest_length, faces, rest, out):  # type: ignore[no-untyped-def]
    """:func:`inspect_one` of every environment of ``x`` (B, N, 3) into ``out`` (B, 5), on this thread."""
    for b in range(x.shape[0]):
        inspect_one(x[b], v[b], ei, ej, rest_length, faces, rest, out[b])


@nb.njit(parallel=True, **OPTIONS)  # type: ignore[misc]
def inspect_parallel(x, v, ei, ej, rest_length, faces, rest, out):  # type: ignore[no-untyped-def]
    """:func:`inspect_serial` with environments spread over numba's threads."""
    for b in nb.prange(x.shape[0]):
        inspect_one(x[b], v[b], ei, ej, rest_length, faces, rest, out[b])
