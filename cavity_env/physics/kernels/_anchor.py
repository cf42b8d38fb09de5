"""The compiled shape-matching fit: the best rotation of a 3 x 3 matrix, in registers.

The NumPy reference (:func:`cavity_env.physics.forces.best_rotation`) takes the rotation from an SVD
of ``A = sum w (x - c) p^T`` (Kabsch). Calling LAPACK from numba allocates its work arrays on every
call, once per RK4 stage and environment; instead this solves Horn's (1987) equivalent problem: the
best rotation is the unit quaternion that is the top eigenvector of a symmetric 4 x 4 matrix built
from ``A``, found here by cyclic Jacobi sweeps on scalars (no allocation). Both give the proper
rotation that maximises ``trace(R^T A)``, so they agree to round-off wherever that maximiser is
unique (``tests/physics/test_anchor.py`` holds them against each other on random matrices, reflections
included).
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy"}
"""As the other kernels: no fastmath (see :data:`cavity_env.physics.kernels._core.OPTIONS`)."""

MAX_SWEEPS = 30
"""Cyclic Jacobi sweeps at most (a 4 x 4 matrix converges quadratically: 4-6 in practice)."""


@nb.njit(inline="always", **OPTIONS)  # type: ignore[misc]
def _rotate(m, p, q):  # type: ignore[no-untyped-def]
    """One Jacobi rotation of the symmetric 4 x 4 ``m`` zeroing ``m[p, q]``; returns (cos, sin)."""
    apq = m[p, q]
    if apq == 0.0:
        return 1.0, 0.0
    theta = (m[q, q] - m[p, p]) / (2.0 * apq)
    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
    if theta < 0.0:
        t = -t
    c = 1.0 / np.sqrt(t * t + 1.0)
    s = t * c
    for k in range(4):
        mkp, mkq = m[k, p], m[k, q]
        m[k, p] = c * mkp - s * mkq
        m[k, q] = s * mkp + c * mkq
    for k in range(4):
        mpk, mqk = m[p, k], m[q, k]
        m[p, k] = c * mpk - s * mqk
        m[q, k] = s * mpk + c * mqk
    return c, s


@nb.njit(**OPTIONS)  # type: ignore[misc]
def best_rotation(a, m, vecs, out):  # type: ignore[no-untyped-def]
    """The rotation (det +1) maximising ``trace(R^T a)`` for the 3 x 3 ``a`` into ``out`` (3, 3).

    ``m``, ``vecs``: (4, 4) float64 scratch. Horn's matrix of ``S = a^T``, its eigenvectors by Jacobi,
    the quaternion of the largest eigenvalue, then R.
    """
    sxx, sxy, sxz = a[0, 0], a[1, 0], a[2, 0]
    syx, syy, syz = a[0, 1], a[1, 1], a[2, 1]
    szx, szy, szz = a[0, 2], a[1, 2], a[2, 2]
    m[0, 0] = sxx + syy + szz
    m[0, 1] = m[1, 0] = syz - szy
    m[0, 2] = m[2, 0] = szx - sxz
    m[0, 3] = m[3, 0] = sxy - syx
    m[1, 1] = sxx - syy - szz
    m[1, 2] = m[2, 1] = sxy + syx
    m[1, 3] = m[3, 1] = szx + sxz
    m[2, 2] = -sxx + syy - szz
    m[2, 3] = m[3, 2] = syz + szy
    m[3, 3] = -sxx - syy + szz
    scale = 0.0
    for i in range(4):
        for j in range(4):
            scale += m[i, j] * m[i, j]
            vecs[i, j] = 1.0 if i == j else 0.0
    tiny = 1e-36 * scale
    for _ in range(MAX_SWEEPS):
        off = 0.0
        for i in range(3):
            for j in range(i + 1, 4):
                off += m[i, j] * m[i, j]
        if off <= tiny:
            break
        for p in range(3):
            for q in range(p + 1, 4):
                c, s = _rotate(m, p, q)
                if s != 0.0:
                    for k in range(4):
                        vkp, vkq = vecs[k, p], vecs[k, q]
                        vecs[k, p] = c * vkp - s * vkq
                        vecs[k, q] = s * vkp + c * vkq
    top = 0
    for i in range(1, 4):
        if m[i, i] > m[top, top]:
            top = i
    q0, q1, q2, q3 = vecs[0, top], vecs[1, top], vecs[2, top], vecs[3, top]
    norm = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q0, q1, q2, q3 = q0 / norm, q1 / norm, q2 / norm, q3 / norm
    out[0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    out[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    out[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    out[1, 0] = 2.0 * (q2 * q1 + q0 * q3)
    out[1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    out[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    out[2, 0] = 2.0 * (q3 * q1 - q0 * q2)
    out[2, 1] = 2.0 * (q3 * q2 + q0 * q1)
    out[2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3


@nb.njit(**OPTIONS)  # type: ignore[misc]
def fit_goal(x, offsets, weights, goal):  # type: ignore[no-untyped-def]
    """Shape-matched virtual nodes of every lane of ``x`` (N, 3, L) into ``goal`` (N, 3, L).

    ``offsets`` (N, 3) float64 rest offsets ``p = x0 - c0``, ``weights`` (N,) float64 (positive sum).
    In float64 whatever the storage dtype, as the reference: ``g = R p + c``. One small allocation per
    call (the 4 x 4 scratch), next to the O(N) passes.
    """
    work = np.empty((14, 4))
    m4, v4, a, rot = work[0:4], work[4:8], work[8:11, :3], work[11:14, :3]
    n, nl = x.shape[0], x.shape[2]
    wsum = 0.0
    for i in range(n):
        wsum += weights[i]
    for lane in range(nl):
        c0 = c1 = c2 = 0.0
        for i in range(n):
            w = weights[i]
            c0 += w * np.float64(x[i, 0, lane])
            c1 += w * np.float64(x[i, 1, lane])
            c2 += w * np.float64(x[i, 2, lane])
        c0, c1, c2 = c0 / wsum, c1 / wsum, c2 / wsum
        for k in range(3):
            for j in range(3):
                a[k, j] = 0.0
        for i in range(n):
            w = weights[i]
            d0 = w * (np.float64(x[i, 0, lane]) - c0)
            d1 = w * (np.float64(x[i, 1, lane]) - c1)
            d2 = w * (np.float64(x[i, 2, lane]) - c2)
            p0, p1, p2 = offsets[i, 0], offsets[i, 1], offsets[i, 2]
            a[0, 0] += d0 * p0
            a[0, 1] += d0 * p1
            a[0, 2] += d0 * p2
            a[1, 0] += d1 * p0
            a[1, 1] += d1 * p1
            a[1, 2] += d1 * p2
            a[2, 0] += d2 * p0
            a[2, 1] += d2 * p1
            a[2, 2] += d2 * p2
        best_rotation(a, m4, v4, rot)
        for i in range(n):
            p0, p1, p2 = offsets[i, 0], offsets[i, 1], offsets[i, 2]
            goal[i, 0, lane] = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + c0
            goal[i, 1, lane] = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + c1
            goal[i, 2, lane] = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + c2
