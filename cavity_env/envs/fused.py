"""The reach task's per-step arithmetic in a few compiled loops: bit for bit its NumPy reference.

A single env's step is B = 1 of the batch core, and at B = 1 the arithmetic is a few hundred numbers:
the time went into ~200 small NumPy calls (each ~1 µs) around the physics, not into the numbers.
These loops do the same operations in the same order on the same dtypes, so their results equal the
reference's bit for bit (``tests/envs/test_fused.py`` holds them against it on random inputs):

* :func:`clip_unit`: :meth:`~cavity_env.envs.task.GoalTask.check_action`'s finiteness test and clip;
* :func:`rows_in_bounds`: :func:`~cavity_env.envs.task.in_bounds`;
* :func:`probe_step`: :func:`cavity_env.physics.probes.action_to_forces` then ``vertex_forces``;
* :func:`reach_observe`: :meth:`cavity_env.envs.task.Task.observe`;
* :func:`reach_evaluate`: :meth:`cavity_env.envs.task.Task.evaluate` (error, effort, success, the
  weighted terms, their sum in ``REWARD_TERMS`` order, hold and termination).

Sums follow NumPy's own order: a reduction starts from the identity (0.0) and adds the pairwise sum
of the reduced axis (:func:`pairwise_sum`, NumPy's ``pairwise_sum``: a plain loop below 8 values,
eight accumulators up to 128, halves above). Float32 models compute in float32 where NumPy does (a
Python scalar takes the array's dtype), because the scales arrive as arrays of the model dtype.
The NumPy functions stay the definitions (resets, goal sampling, HER's ``compute_reward`` and the
tool task use them); these are the step's fast twins, as :mod:`cavity_env.physics.kernels` is the
physics reference's.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy"}
"""numba options: cached on disk; ``error_model="numpy"``: no test-and-raise branch on divisions."""


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _block_sum(a, lo, n):  # type: ignore[no-untyped-def]
    """NumPy's pairwise sum of ``a[lo : lo + n]`` for ``n <= 128``: a loop below 8, else 8 accumulators."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@nb.njit(**OPTIONS)  # type: ignore[misc]
def pairwise_sum(a, lo, n):  # type: ignore[no-untyped-def]
    """NumPy's pairwise sum of ``a[lo : lo + n]`` (1-D float64), in its order of additions.

    Above 128 values NumPy adds the sums of two halves (the first a multiple of 8 long), recursively;
    here the same tree is walked with an explicit stack (a self-recursive function misbehaves in
    numba's disk cache)."""
    if n <= 128:
        return _block_sum(a, lo, n)
    los = np.empty(64, dtype=np.int64)
    ns = np.empty(64, dtype=np.int64)
    stage = np.zeros(64, dtype=np.int64)  # 0: to expand, 1: left half running, 2: right half running
    left = np.empty(64)
    top = 0
    los[0], ns[0] = lo, n
    while True:
        if ns[top] > 128 and stage[top] == 0:
            half = ns[top] // 2
            half -= half % 8
            stage[top] = 1
            los[top + 1], ns[top + 1], stage[top + 1] = los[top], half, 0
            top += 1
            continue
        val = _block_sum(a, los[top], ns[top])
        top -= 1
        while top >= 0 and stage[top] == 2:  # a right half done: its node's sum goes up
            val = left[top] + val
            top -= 1
        if top < 0:
            return val
        left[top] = val  # a left half done: now the right half
        half = ns[top] // 2
        half -= half % 8
        stage[top] = 2
        los[top + 1], ns[top + 1], stage[top + 1] = los[top] + half, ns[top] - half, 0
        top += 1


@nb.njit(**OPTIONS)  # type: ignore[misc]
def clip_unit(values):  # type: ignore[no-untyped-def]
    """``(clipped, flag, bad)`` of actions (B, A) float64: each clipped to [-1, 1] (``np.clip``: -0.0
    stays), whether a row changed, (B,), and the flat index of the first non-finite value (-1: none)."""
    b, a = values.shape
    clipped = np.empty((b, a))
    flag = np.zeros(b, dtype=np.bool_)
    for i in range(b):
        for j in range(a):
            x = values[i, j]
            if not np.isfinite(x):
                return clipped, flag, i * a + j
            c = x
            if x < -1.0:
                c = -1.0
            elif x > 1.0:
                c = 1.0
            clipped[i, j] = c
            if c != x:
                flag[i] = True
    return clipped, flag, -1


@nb.njit(**OPTIONS)  # type: ignore[misc]
def rows_in_bounds(values, limit):  # type: ignore[no-untyped-def]
    """Per row (B,): every value finite and ``|value| <= limit`` (a NaN fails the test)."""
    out = np.ones(values.shape[0], dtype=np.bool_)
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            if not abs(values[i, j]) <= limit:
                out[i] = False
                break
    return out


@nb.njit(**OPTIONS)  # type: ignore[misc]
def probe_step(frames, action, weights, push, max_force, mu):  # type: ignore[no-untyped-def]
    """``(forces (B, K, 3), f_ext (B, N, 3))`` of clipped actions (B, K * P), N: the probe force map of
    :func:`cavity_env.physics.probes.action_to_forces` and the patch spread of ``vertex_forces``."""
    b, k = frames.shape[0], frames.shape[1]
    p = action.shape[1] // k
    forces = np.empty((b, k, 3))
    grasp_limit = mu * max_force
    for e in range(b):
        for q in range(k):
            a0 = action[e, q * p]
            if push:
                f_n = max_force * (a0 if a0 > 0.0 else 0.0)  # np.clip(a0, 0, None): -0.0 -> 0.0
                limit = mu * f_n
            else:
                f_n = max_force * a0
                limit = grasp_limit
            for c in range(3):
                forces[e, q, c] = -f_n * frames[e, q, 0, c]
            if p == 3:
                t1, t2 = action[e, q * p + 1], action[e, q * p + 2]
                norm = np.sqrt(t1 * t1 + t2 * t2)
                scale = norm if norm > 1.0 else 1.0
                ft1 = limit * (t1 / scale)
                ft2 = limit * (t2 / scale)
                for c in range(3):
                    forces[e, q, c] = forces[e, q, c] + ft1 * frames[e, q, 1, c] + ft2 * frames[e, q, 2, c]
    n = weights.shape[2]
    f_ext = np.empty((b, n, 3))
    for e in range(b):
        for i in range(n):
            for c in range(3):
                total = weights[e, 0, i] * forces[e, 0, c]
                for q in range(1, k):
                    total = total + weights[e, q, i] * forces[e, q, c]
                f_ext[e, i, c] = total
    return forces, f_ext


@nb.njit(**OPTIONS)  # type: ignore[misc]
def reach_observe(x, v, markers, marker_rest, scales, site_positions, normals, sites, forces, max_force):  # type: ignore[no-untyped-def]
    """The reach task's observations (B, 6 M + 9 K), float64: marker displacements over the length
    scale and velocities times the velocity scale (in the model dtype, ``scales`` = (length, velocity
    scale) in it), probe sites, normals and forces over ``max_force``."""
    b = x.shape[0]
    m, k = markers.shape[0], sites.shape[1]
    out = np.empty((b, 6 * m + 9 * k))
    length, speed = scales[0], scales[1]
    for e in range(b):
        col = 0
        for j in range(m):
            for c in range(3):
                out[e, col] = (x[e, markers[j], c] - marker_rest[j, c]) / length
                col += 1
        for j in range(m):
            for c in range(3):
                out[e, col] = v[e, markers[j], c] * speed
                col += 1
        for q in range(k):
            for c in range(3):
                out[e, col] = site_positions[sites[e, q], c]
                col += 1
        for q in range(k):
            for c in range(3):
                out[e, col] = normals[sites[e, q], c]
                col += 1
        for q in range(k):
            for c in range(3):
                out[e, col] = forces[e, q, c] / max_force
                col += 1
    return out


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _goal_error(achieved, desired, e, length, per_marker):  # type: ignore[no-untyped-def]
    """Row ``e``'s RMS marker error, m (``GoalTask.goal_error_m``; ``desired`` None: zero goals)."""
    m = per_marker.shape[0]
    for j in range(m):
        s = 0.0
        for c in range(3):
            d = np.float64(achieved[e, 3 * j + c])
            if desired is not None:
                d = d - np.float64(desired[e, 3 * j + c])
            s += d * d
        per_marker[j] = s
    return np.sqrt((0.0 + pairwise_sum(per_marker, 0, m)) / m) * length


@nb.njit(**OPTIONS)  # type: ignore[misc]
def reach_evaluate(achieved, desired, forces, unstable, hold, par, hold_limit):  # type: ignore[no-untyped-def]
    """The reach task's step evaluation for B envs: ``(values (7, B) float64, success, held,
    terminated)``; the rows are the RMS marker error (m), the unweighted effort, the four weighted
    terms in ``REWARD_TERMS`` order and their sum (the reward).

    ``par``: length scale, success threshold, success fraction, ``-goal_distance_weight``,
    ``success_bonus``, ``-unstable_penalty``, ``-effort_weight``, ``max_force_n``, 1 where the goal
    distance is scaled by the goal's tolerance (else 0: by the threshold), ``min_goal_m``.
    """
    b = achieved.shape[0]
    m = achieved.shape[1] // 3
    k = forces.shape[1]
    length, threshold, fraction = par[0], par[1], par[2]
    neg_distance, bonus, neg_penalty, neg_effort, max_force = par[3], par[4], par[5], par[6], par[7]
    by_tolerance, min_goal = par[8] > 0.0, par[9]
    values = np.empty((7, b))
    success = np.empty(b, dtype=np.bool_)
    held = np.empty(b, dtype=np.int64)
    terminated = np.empty(b, dtype=np.bool_)
    per_marker = np.empty(m)
    per_probe = np.empty(k)
    for e in range(b):
        err = _goal_error(achieved, desired, e, length, per_marker)
        for q in range(k):
            s = 0.0
            for c in range(3):
                f = forces[e, q, c] / max_force
                s += f * f
            per_probe[q] = s
        effort = (0.0 + pairwise_sum(per_probe, 0, k)) / k
        ok = err < threshold
        scale = threshold
        if fraction > 0.0:
            size = _goal_error(desired, None, e, length, per_marker)
            ok = ok and err <= fraction * size
            if by_tolerance:
                scale = min(threshold, fraction * max(size, min_goal))
        ok = ok and not unstable[e]
        distance_term = neg_distance * err / scale
        effort_term = neg_effort * effort
        success_term = bonus * (1.0 if ok else 0.0)
        unstable_term = neg_penalty * (1.0 if unstable[e] else 0.0)
        values[0, e] = err
        values[1, e] = effort
        values[2, e] = distance_term
        values[3, e] = effort_term
        values[4, e] = success_term
        values[5, e] = unstable_term
        values[6, e] = ((distance_term + effort_term) + success_term) + unstable_term
        success[e] = ok
        held[e] = hold[e] + 1 if ok else 0
        terminated[e] = unstable[e] or (hold_limit > 0 and held[e] >= hold_limit)
    return values, success, held, terminated
