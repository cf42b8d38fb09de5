"""The compiled shape-matching fit: the best rotation of a 3 x 3 matrix, in registers.

The NumPy reference (:func:`cavity_env.physics.forces.best_rotation`) takes the rotation from an SVD
of ``A = sum w (x - c) p^T`` (Kabsch). Calling LAPACK from numba allocates its work arrays on every
call, once per RK4 stage and environment; instead, on scalars: where det(A) > 0 (every shape that is
not turned inside out) the rotation is A's orthogonal polar factor, by Newton's iteration
``X <- (X + X^-T) / 2`` with Higham's scaling (a handful of 3 x 3 inversions); elsewhere, Horn's
(1987) equivalent problem: the best rotation is the unit quaternion that is the top eigenvector of a
symmetric 4 x 4 matrix built from ``A``, found by cyclic Jacobi sweeps. All give the proper rotation
that maximises ``trace(R^T A)``, so they agree to round-off wherever that maximiser is unique
(``tests/physics/test_anchor.py`` holds them against each other on random matrices, reflections
included). Measured on the stomach: the Jacobi path alone made the shape-matched substep ~23 % dearer
than the world-anchored one.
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


NEWTON_MAX = 40
"""Newton iterations of the polar decomposition at most (6-10 in practice)."""

SCALED_UNTIL = 1e-2
"""Newton steps are scaled (Higham 1986) while they change X by more than this (Frobenius): from there
on the plain iteration converges quadratically to round-off."""


@nb.njit(inline="always", **OPTIONS)  # type: ignore[misc]
def _polar(a, rot):  # type: ignore[no-untyped-def]
    """Orthogonal polar factor of ``a`` into ``rot`` by Newton's iteration ``X <- (X + X^-T) / 2``;
    False (``rot`` unset) where det(a) <= 0, whose polar factor is no rotation."""
    x00, x01, x02 = a[0, 0], a[0, 1], a[0, 2]
    x10, x11, x12 = a[1, 0], a[1, 1], a[1, 2]
    x20, x21, x22 = a[2, 0], a[2, 1], a[2, 2]
    det = x00 * (x11 * x22 - x12 * x21) - x01 * (x10 * x22 - x12 * x20) + x02 * (x10 * x21 - x11 * x20)
    if not det > 0.0:
        return False
    last = False
    scaled = True
    for _ in range(NEWTON_MAX):
        # X^-T = cofactor(X) / det
        c00, c01, c02 = x11 * x22 - x12 * x21, x12 * x20 - x10 * x22, x10 * x21 - x11 * x20
        c10, c11, c12 = x02 * x21 - x01 * x22, x00 * x22 - x02 * x20, x01 * x20 - x00 * x21
        c20, c21, c22 = x01 * x12 - x02 * x11, x02 * x10 - x00 * x12, x00 * x11 - x01 * x10
        det = x00 * c00 + x01 * c01 + x02 * c02
        nx = x00 * x00 + x01 * x01 + x02 * x02 + x10 * x10 + x11 * x11 + x12 * x12
        nx += x20 * x20 + x21 * x21 + x22 * x22
        nc = c00 * c00 + c01 * c01 + c02 * c02 + c10 * c10 + c11 * c11 + c12 * c12
        nc += c20 * c20 + c21 * c21 + c22 * c22
        # Higham's scaling: zeta = sqrt(|X^-1|_F / |X|_F)
        zeta = np.sqrt(np.sqrt(nc / (det * det)) / np.sqrt(nx)) if scaled else 1.0
        g, h = 0.5 * zeta, 0.5 / (zeta * det)
        y00, y01, y02 = g * x00 + h * c00, g * x01 + h * c01, g * x02 + h * c02
        y10, y11, y12 = g * x10 + h * c10, g * x11 + h * c11, g * x12 + h * c12
        y20, y21, y22 = g * x20 + h * c20, g * x21 + h * c21, g * x22 + h * c22
        d = (y00 - x00) ** 2 + (y01 - x01) ** 2 + (y02 - x02) ** 2 + (y10 - x10) ** 2 + (y11 - x11) ** 2
        d += (y12 - x12) ** 2 + (y20 - x20) ** 2 + (y21 - x21) ** 2 + (y22 - x22) ** 2
        x00, x01, x02, x10, x11, x12, x20, x21, x22 = y00, y01, y02, y10, y11, y12, y20, y21, y22
        if last:
            break
        # quadratic convergence: a step below 1e-8 leaves an error below 1e-16 after the next one
        if d < 1e-16:
            last = True
        if d < SCALED_UNTIL * SCALED_UNTIL:
            scaled = False
    rot[0, 0], rot[0, 1], rot[0, 2] = x00, x01, x02
    rot[1, 0], rot[1, 1], rot[1, 2] = x10, x11, x12
    rot[2, 0], rot[2, 1], rot[2, 2] = x20, x21, x22
    return True


@nb.njit(**OPTIONS)  # type: ignore[misc]
def fit_goal(x, offsets, weights, goal):  # type: ignore[no-untyped-def]
    """Shape-matched virtual nodes of every lane of ``x`` (N, 3, L) into ``goal`` (N, 3, L).

    ``offsets`` (N + 1, 3) float64: the rest offsets ``p = x0 - c0``, then their weighted sum ``s``;
    ``weights`` (N + 1,) float64: the weights, then their (positive) sum W. One pass gathers
    ``sum w x`` and ``sum w x p^T``, and ``A = sum w x p^T - c s^T`` (= ``sum w (x - c) p^T``, the
    reference's, to round-off). In float64 whatever the storage dtype, as the reference: ``g = R p + c``.
    R: Newton's polar iteration (a few 3 x 3 inversions), or Horn's quaternion where det(A) <= 0 (an
    inverted shape: there the polar factor is a reflection). One small allocation per call.
    """
    work = np.empty((14, 4))
    m4, v4, a, rot = work[0:4], work[4:8], work[8:11, :3], work[11:14, :3]
    n, nl = x.shape[0], x.shape[2]
    wsum = weights[n]
    s0, s1, s2 = offsets[n, 0], offsets[n, 1], offsets[n, 2]
    for lane in range(nl):
        c0 = c1 = c2 = 0.0
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        for i in range(n):
            w = weights[i]
            y0 = w * np.float64(x[i, 0, lane])
            y1 = w * np.float64(x[i, 1, lane])
            y2 = w * np.float64(x[i, 2, lane])
            p0, p1, p2 = offsets[i, 0], offsets[i, 1], offsets[i, 2]
            c0 += y0
            c1 += y1
            c2 += y2
            a00 += y0 * p0
            a01 += y0 * p1
            a02 += y0 * p2
            a10 += y1 * p0
            a11 += y1 * p1
            a12 += y1 * p2
            a20 += y2 * p0
            a21 += y2 * p1
            a22 += y2 * p2
        c0, c1, c2 = c0 / wsum, c1 / wsum, c2 / wsum
        a[0, 0], a[0, 1], a[0, 2] = a00 - c0 * s0, a01 - c0 * s1, a02 - c0 * s2
        a[1, 0], a[1, 1], a[1, 2] = a10 - c1 * s0, a11 - c1 * s1, a12 - c1 * s2
        a[2, 0], a[2, 1], a[2, 2] = a20 - c2 * s0, a21 - c2 * s1, a22 - c2 * s2
        if not _polar(a, rot):
            best_rotation(a, m4, v4, rot)
        for i in range(n):
            p0, p1, p2 = offsets[i, 0], offsets[i, 1], offsets[i, 2]
            goal[i, 0, lane] = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + c0
            goal[i, 1, lane] = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + c1
            goal[i, 2, lane] = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + c2
