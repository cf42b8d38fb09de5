"""The compiled loops of the fast kernel, for two lane layouts.

Every per-vertex array of a chunk is ``(N, 3, L)``: vertex, component, lane, where a lane is one
environment. The last argument ``lanes`` of every function selects the layout by its type, at compile
time: an integer (pass 1) compiles the one-environment kernel, where ``L = 1`` is a constant, the lane
loops vanish and the caller's ``(N, 3)`` rows are used in place; ``None`` reads ``L`` from the arrays,
and with environments innermost the edge loop's loads are contiguous across lanes, so LLVM vectorises
it (it will not vectorise across edges: the loads there are gathers, which LLVM declines on this CPU).
A type rather than a closure constant, because numba cannot cache closures that call jitted closures.

Per stage, the edge, volume and eq. 3 damping loops add into ``force``; one flat loop over all
``3 N L`` values then adds the per-vertex terms, applies the update and zeroes ``force`` for the next
stage. Those flat loops are bound by L2 bandwidth, not arithmetic, hence few passes. Contact (a model
with tools or planes) is added after the internal forces of every stage by
:func:`cavity_env.physics.kernels._coupled.add_contact` at the stage's time (RK4: t0, t0 + h/2,
t0 + h/2, t0 + h with t0 = k h for step k; the Euler schemes at t0), one environment at a time (in a
lanes chunk, lane by lane); ``contact`` is ``None`` for a model without contact, and numba prunes
every contact branch from that specialisation, so it compiles to the code it compiled to before
contact existed.
The same arithmetic runs in the same order in both layouts, without fast-math, so every environment
gets bit-identical results whichever path and lane it runs in. Formulas: :mod:`cavity_env.physics.forces` and
:mod:`cavity_env.physics.integrators`.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from cavity_env.physics.kernels._anchor import fit_goal
from cavity_env.physics.kernels._coupled import B_TSTEP, env_stage, lanes_contact
from cavity_env.physics.kernels._fpenv import FTZ_DAZ, get_mxcsr, set_mxcsr

OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy"}
"""numba options of every kernel. ``error_model="numpy"``: division by zero gives inf/NaN as in NumPy
instead of raising, so there is no test-and-raise branch in the loops (that branch alone stopped LLVM
from vectorising them). No ``fastmath``: it gained < 5 % here, and its FMA contraction and
reassociation would break bit-identity between the scalar and the vectorised layouts."""

# Scratch rows of a chunk, each (N, 3, L). _X, _V, _F0 are the lane copies (lanes layout only).
FORCE, GRAD, XS, VS, ACC_X, ACC_V, F0, X, V = range(9)
N_BUFFERS = 9

# Model tuple: edge ends (E,) uint32, rest lengths (E,), faces (F, 3) uint32, constants, switches,
# gravity m g (N, 3), rest positions and 1/m broadcast to (N, 3, L), per-edge (ks, kd) (E, 2),
# per-vertex (-k's, k'd, -gamma) (N, 3), the shape-matching rest offsets (N, 3) and weights (N,) in
# float64.
EI, EJ, REST_LENGTH, FACES, PAR, FLAGS, MG, REST, INV_MASS, EDGE_K, VERT_K, OFFSETS, WEIGHTS = range(13)
# PAR: ks, kd, -k's, k'd, -gamma, -K, V_t, eps length, 1/6, 1, 0. FLAGS: surface, shape, shape damping,
# node damping, volume, constant force (external or gravity), then the vertex pass of add_internal
# (per-vertex constants): its shape springs, its node damping; shape-matched anchors (the fit, into
# GRAD); the vertex pass's shape damping. A term taken by the vertex pass has its flag above off.


@nb.njit(**OPTIONS)  # type: ignore[misc]
def edges_one(x, v, ei, ej, rest_length, ek, par, force):  # type: ignore[no-untyped-def]
    """Eq. 2 for one environment, flat (3N,) arrays: each edge once, scattered to both ends.

    Its own function, on flat arrays: inside the larger loop nest LLVM ran out of registers and
    reloaded pointers and strides on every edge (~15 % slower). ``ek`` (E, 2): each edge's ks, kd
    (the model's one ks and kd, as rounded to the dtype, where it has no per-edge factors).
    """
    one, zero = par[9], par[10]
    for e in range(ei.shape[0]):
        ks = ek[e, 0]
        kd = ek[e, 1]
        i = 3 * ei[e]
        j = 3 * ej[e]
        dx0 = x[i] - x[j]
        dx1 = x[i + 1] - x[j + 1]
        dx2 = x[i + 2] - x[j + 2]
        length = np.sqrt(dx0 * dx0 + dx1 * dx1 + dx2 * dx2)
        inv = one / length if length > zero else zero  # the reference's _safe_unit
        u0 = dx0 * inv
        u1 = dx1 * inv
        u2 = dx2 * inv
        dvu = (v[i] - v[j]) * u0 + (v[i + 1] - v[j + 1]) * u1
        m = ks * (length - rest_length[e]) + kd * (dvu + (v[i + 2] - v[j + 2]) * u2)
        force[i] -= m * u0
        force[i + 1] -= m * u1
        force[i + 2] -= m * u2
        force[j] += m * u0
        force[j + 1] += m * u1
        force[j + 2] += m * u2


@nb.njit(**OPTIONS)  # type: ignore[misc]
def edges_lanes(x, v, ei, ej, rest_length, ek, par, force, small):  # type: ignore[no-untyped-def]
    """Eq. 2 for a chunk of lanes (N, 3, L), vectorised across lanes; ``small`` (5, L) is scratch.

    The same operations in the same order as :func:`edges_one`, lane by lane. The forces go through
    ``small`` and a second loop: stores to ``force`` inside the first would stop LLVM vectorising it.
    """
    one, zero = par[9], par[10]
    nl = x.shape[2]
    for e in range(ei.shape[0]):
        i = ei[e]
        j = ej[e]
        r = rest_length[e]
        ks = ek[e, 0]
        kd = ek[e, 1]
        for lane in range(nl):
            dx0 = x[i, 0, lane] - x[j, 0, lane]
            dx1 = x[i, 1, lane] - x[j, 1, lane]
            dx2 = x[i, 2, lane] - x[j, 2, lane]
            length = np.sqrt(dx0 * dx0 + dx1 * dx1 + dx2 * dx2)
            inv = one / length if length > zero else zero
            u0 = dx0 * inv
            u1 = dx1 * inv
            u2 = dx2 * inv
            dvu = (v[i, 0, lane] - v[j, 0, lane]) * u0 + (v[i, 1, lane] - v[j, 1, lane]) * u1
            m = ks * (length - r) + kd * (dvu + (v[i, 2, lane] - v[j, 2, lane]) * u2)
            small[0, lane] = m * u0
            small[1, lane] = m * u1
            small[2, lane] = m * u2
        for k in range(3):
            for lane in range(nl):
                force[i, k, lane] -= small[k, lane]
                force[j, k, lane] += small[k, lane]


@nb.njit(**OPTIONS)  # type: ignore[misc]
def add_internal(x, v, mdl, force, grad, small, lanes):  # type: ignore[no-untyped-def]
    """Add the edge, volume and eq. 3 damping forces of one chunk to ``force``; ``small`` (5, L)."""
    par, flags, rest = mdl[PAR], mdl[FLAGS], mdl[REST]
    kd_shape, neg_bulk, target_volume = par[3], par[5], par[6]
    eps_length, sixth, one, zero = par[7], par[8], par[9], par[10]
    n = x.shape[0]
    nl = x.shape[2] if lanes is None else 1
    if flags[0]:  # surface springs, eq. 2
        if lanes is None:
            edges_lanes(x, v, mdl[EI], mdl[EJ], mdl[REST_LENGTH], mdl[EDGE_K], par, force, small)
        else:
            edges_one(
                x.reshape(3 * n),
                v.reshape(3 * n),
                mdl[EI],
                mdl[EJ],
                mdl[REST_LENGTH],
                mdl[EDGE_K],
                par,
                force.reshape(3 * n),
            )
    if flags[4]:  # volume penalty: F = -K (V - V_t) / V_t * dV/dx, dV/dx = sum of x_b x x_c / 6
        faces = mdl[FACES]
        grad[:] = zero
        small[3, :] = zero
        for t in range(faces.shape[0]):
            a = faces[t, 0]
            b = faces[t, 1]
            c = faces[t, 2]
            for lane in range(nl):
                ax, ay, az = x[a, 0, lane], x[a, 1, lane], x[a, 2, lane]
                bx, by, bz = x[b, 0, lane], x[b, 1, lane], x[b, 2, lane]
                cx, cy, cz = x[c, 0, lane], x[c, 1, lane], x[c, 2, lane]
                g0, g1, g2 = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx  # b x c
                small[3, lane] += ax * g0 + ay * g1 + az * g2
                grad[a, 0, lane] += g0
                grad[a, 1, lane] += g1
                grad[a, 2, lane] += g2
                grad[b, 0, lane] += cy * az - cz * ay  # c x a
                grad[b, 1, lane] += cz * ax - cx * az
                grad[b, 2, lane] += cx * ay - cy * ax
                grad[c, 0, lane] += ay * bz - az * by  # a x b
                grad[c, 1, lane] += az * bx - ax * bz
                grad[c, 2, lane] += ax * by - ay * bx
        for lane in range(nl):
            pressure = neg_bulk * (small[3, lane] * sixth - target_volume) / target_volume
            small[4, lane] = pressure * sixth
        for i in range(n):
            for k in range(3):
                for lane in range(nl):
                    force[i, k, lane] += small[4, lane] * grad[i, k, lane]
    anchor = rest
    if flags[8]:  # shape-matched virtual nodes into the (now free) volume-gradient buffer; the flat
        # loops then read them there for the elastic part (advance's ``rf``)
        fit_goal(x, mdl[OFFSETS], mdl[WEIGHTS], grad)
        anchor = grad
    if flags[2]:  # eq. 3 damping along dx/|dx|, zero inside the SHAPE_DAMPING_EPS ball (branch-free)
        for i in range(n):
            for lane in range(nl):
                d0 = x[i, 0, lane] - anchor[i, 0, lane]
                d1 = x[i, 1, lane] - anchor[i, 1, lane]
                d2 = x[i, 2, lane] - anchor[i, 2, lane]
                length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                inv = one / length if length > eps_length else zero
                u0 = d0 * inv
                u1 = d1 * inv
                u2 = d2 * inv
                m = kd_shape * (v[i, 0, lane] * u0 + v[i, 1, lane] * u1 + v[i, 2, lane] * u2)
                force[i, 0, lane] -= m * u0
                force[i, 1, lane] -= m * u1
                force[i, 2, lane] -= m * u2
    if flags[6] or flags[7]:  # the vertex pass: eq. 3 and eq. 1 with per-vertex constants
        vert = mdl[VERT_K]
        for i in range(n):
            neg_ks, kd_i, neg_gamma = vert[i, 0], vert[i, 1], vert[i, 2]
            for lane in range(nl):
                if flags[6]:
                    d0 = x[i, 0, lane] - anchor[i, 0, lane]
                    d1 = x[i, 1, lane] - anchor[i, 1, lane]
                    d2 = x[i, 2, lane] - anchor[i, 2, lane]
                    force[i, 0, lane] += neg_ks * d0
                    force[i, 1, lane] += neg_ks * d1
                    force[i, 2, lane] += neg_ks * d2
                    if flags[9]:
                        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                        inv = one / length if length > eps_length else zero
                        u0 = d0 * inv
                        u1 = d1 * inv
                        u2 = d2 * inv
                        m = kd_i * (v[i, 0, lane] * u0 + v[i, 1, lane] * u1 + v[i, 2, lane] * u2)
                        force[i, 0, lane] -= m * u0
                        force[i, 1, lane] -= m * u1
                        force[i, 2, lane] -= m * u2
                if flags[7]:
                    force[i, 0, lane] += neg_gamma * v[i, 0, lane]
                    force[i, 1, lane] += neg_gamma * v[i, 1, lane]
                    force[i, 2, lane] += neg_gamma * v[i, 2, lane]


@nb.njit(inline="always", **OPTIONS)  # type: ignore[misc]
def total(f, f0, x, v, rest, on, par):  # type: ignore[no-untyped-def]
    """One value of the total force: internal sum ``f`` + constant force + per-vertex terms.

    Scalars only, inlined by numba: array arguments would cost reference counting per value, and a
    call per value more than the value (LLVM does not inline across numba's separately compiled
    functions). ``on`` = (constant force, shape springs, node damping); ``par`` = (-k's, -gamma).
    """
    if on[0]:
        f += f0
    if on[1]:  # eq. 3 elastic part, -k's dx
        f += par[0] * (x - rest)
    if on[2]:  # eq. 1 node damping, -gamma v
        f += par[1] * v
    return f


@nb.njit(**OPTIONS)  # type: ignore[misc]
def advance(x, v, f0, mdl, scheme, steps, nsub, bufs, small, lanes, contact, first, count, slot):  # type: ignore[no-untyped-def]
    """``nsub`` steps of one chunk in place, with the update formulas of integrators.py.

    ``contact``: the batch's contact tuple (``_coupled``), or None; the chunk holds environments
    ``first .. first + count - 1`` and runs on thread slot ``slot``.
    """
    h, half_h, h_sixth, two = steps[0], steps[1], steps[2], steps[3]
    par, flags = mdl[PAR], mdl[FLAGS]
    force, grad, xs, vs = bufs[FORCE], bufs[GRAD], bufs[XS], bufs[VS]
    size = x.size
    xf, vf, of, f0f = x.reshape(size), v.reshape(size), force.reshape(size), f0.reshape(size)
    # the elastic part of eq. 3 pulls towards the virtual nodes: the rest positions, or the
    # shape-matched ones that add_internal writes into the GRAD buffer for each stage's state
    rf = bufs[GRAD].reshape(size) if flags[8] else mdl[REST].reshape(size)
    im = mdl[INV_MASS].reshape(size)
    xsf, vsf = xs.reshape(size), vs.reshape(size)
    axf, avf = bufs[ACC_X].reshape(size), bufs[ACC_V].reshape(size)
    zero = par[10]
    on = (flags[5], flags[1], flags[3])
    vpar = (par[2], par[4])
    of[:] = zero
    if contact is not None:
        tstep = contact[B_TSTEP]
        if lanes is not None:  # the queries take (N, 3) rows: the views once, not per stage (~60 ns)
            n = x.shape[0]
            x2, v2, xs2, vs2 = x.reshape((n, 3)), v.reshape((n, 3)), xs.reshape((n, 3)), vs.reshape((n, 3))
            force2 = force.reshape((n, 3))
    for it in range(nsub):
        add_internal(x, v, mdl, force, grad, small, lanes)
        if contact is not None:
            if lanes is None:
                lanes_contact(x, v, contact, first, count, slot, it * tstep[0], force)
            else:
                env_stage(x2, v2, contact, first, slot, it * tstep[0], force2)
        if scheme == 0:  # explicit Euler: both updates from the old state
            for q in range(size):
                a = total(of[q], f0f[q], xf[q], vf[q], rf[q], on, vpar) * im[q]
                of[q] = zero
                xf[q] = xf[q] + h * vf[q]
                vf[q] = vf[q] + h * a
        elif scheme == 1:  # semi-implicit Euler: velocity first, position from the new velocity
            for q in range(size):
                vf[q] = vf[q] + h * (total(of[q], f0f[q], xf[q], vf[q], rf[q], on, vpar) * im[q])
                of[q] = zero
                xf[q] = xf[q] + h * vf[q]
        else:  # RK4; acc_x, acc_v hold v1 + 2 v2 + 2 v3 and a1 + 2 a2 + 2 a3, in the reference's order
            for q in range(size):
                a = total(of[q], f0f[q], xf[q], vf[q], rf[q], on, vpar) * im[q]
                of[q] = zero
                axf[q] = vf[q]
                avf[q] = a
                xsf[q] = xf[q] + half_h * vf[q]
                vsf[q] = vf[q] + half_h * a
            for stage in range(2):
                c = half_h if stage == 0 else h
                add_internal(xs, vs, mdl, force, grad, small, lanes)
                if contact is not None:
                    if lanes is None:
                        lanes_contact(xs, vs, contact, first, count, slot, it * tstep[0] + tstep[1], force)
                    else:
                        env_stage(xs2, vs2, contact, first, slot, it * tstep[0] + tstep[1], force2)
                for q in range(size):
                    a = total(of[q], f0f[q], xsf[q], vsf[q], rf[q], on, vpar) * im[q]
                    of[q] = zero
                    axf[q] = axf[q] + two * vsf[q]
                    avf[q] = avf[q] + two * a
                    xsf[q] = xf[q] + c * vsf[q]
                    vsf[q] = vf[q] + c * a
            add_internal(xs, vs, mdl, force, grad, small, lanes)
            if contact is not None:
                if lanes is None:
                    lanes_contact(xs, vs, contact, first, count, slot, it * tstep[0] + tstep[0], force)
                else:
                    env_stage(xs2, vs2, contact, first, slot, it * tstep[0] + tstep[0], force2)
            for q in range(size):
                a = total(of[q], f0f[q], xsf[q], vsf[q], rf[q], on, vpar) * im[q]
                of[q] = zero
                xf[q] = xf[q] + h_sixth * (axf[q] + vsf[q])
                vf[q] = vf[q] + h_sixth * (avf[q] + a)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def constant_force(f, has_f, b, mg, out, lane):  # type: ignore[no-untyped-def]
    """External force of environment ``b`` (if any) plus gravity into lane ``lane`` of ``out``."""
    for i in range(mg.shape[0]):
        for k in range(3):
            out[i, k, lane] = f[b, i, k] + mg[i, k] if has_f else mg[i, k]


@nb.njit(**OPTIONS)  # type: ignore[misc]
def run_chunk(x, v, f, has_f, mdl, scheme, steps, nsub, bufs, small, first, lanes, contact, slot):  # type: ignore[no-untyped-def]
    """Advance environments ``first, ...`` of the batch (B, N, 3) through one chunk of buffers.

    ``contact``: the batch's contact tuple or None; only the one-lane layout takes one (``slot``: the
    thread's work arrays in it).
    """
    n = x.shape[1]
    if lanes is None:  # copy the lanes in; spare lanes idle at rest under gravity
        xl, vl, f0 = bufs[X], bufs[V], bufs[F0]
        nl = xl.shape[2]
        rest = mdl[REST]
        for lane in range(nl):
            b = first + lane
            constant_force(f, has_f and b < x.shape[0], b, mdl[MG], f0, lane)
            for i in range(n):
                for k in range(3):
                    xl[i, k, lane] = x[b, i, k] if b < x.shape[0] else rest[i, k, lane]
                    vl[i, k, lane] = v[b, i, k] if b < x.shape[0] else 0.0
        count = min(nl, x.shape[0] - first)
        advance(xl, vl, f0, mdl, scheme, steps, nsub, bufs, small, lanes, contact, first, count, slot)
        for lane in range(count):
            for i in range(n):
                for k in range(3):
                    x[first + lane, i, k] = xl[i, k, lane]
                    v[first + lane, i, k] = vl[i, k, lane]
    else:  # in place on the caller's rows
        constant_force(f, has_f, first, mdl[MG], bufs[F0], 0)
        xb = x[first].reshape((n, 3, 1))
        vb = v[first].reshape((n, 3, 1))
        advance(xb, vb, bufs[F0], mdl, scheme, steps, nsub, bufs, small, lanes, contact, first, 1, slot)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def run_serial(x, v, f, has_f, mdl, scheme, steps, nsub, ftz, bufs, small, lanes, contact):  # type: ignore[no-untyped-def]
    """Every chunk on the calling thread."""
    old = get_mxcsr()
    if ftz:
        set_mxcsr(old | FTZ_DAZ)
    per = 1 if lanes is not None else bufs.shape[4]
    for first in range(0, x.shape[0], per):
        run_chunk(x, v, f, has_f, mdl, scheme, steps, nsub, bufs[0], small[0], first, lanes, contact, 0)
    set_mxcsr(old)


@nb.njit(parallel=True, **OPTIONS)  # type: ignore[misc]
def run_parallel(x, v, f, has_f, mdl, scheme, steps, nsub, ftz, bufs, small, lanes, contact):  # type: ignore[no-untyped-def]
    """Work split over ``bufs.shape[0]`` slots, one per thread with its own buffers, statically.

    One-lane layout: slot s runs a contiguous run of environments. Lanes: slot s runs chunks s,
    s + slots, ... of ``L`` environments each. No two threads ever touch one environment.
    """
    slots = bufs.shape[0]
    nenv = x.shape[0]
    for s in nb.prange(slots):
        old = get_mxcsr()  # MXCSR is per-thread state
        if ftz:
            set_mxcsr(old | FTZ_DAZ)
        if lanes is None:
            nl = bufs.shape[4]
            for c in range(s, (nenv + nl - 1) // nl, slots):
                bs, ss = bufs[s], small[s]
                run_chunk(x, v, f, has_f, mdl, scheme, steps, nsub, bs, ss, c * nl, lanes, contact, s)
        else:
            for b in range(s * nenv // slots, (s + 1) * nenv // slots):
                run_chunk(x, v, f, has_f, mdl, scheme, steps, nsub, bufs[s], small[s], b, lanes, contact, s)
        set_mxcsr(old)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def forces(x, v, f, has_f, mdl, bufs, small, out, contact):  # type: ignore[no-untyped-def]
    """Total force of every environment (one-lane layout) into ``out`` (B, N, 3); ``contact``: the
    batch's contact tuple (tools at their start poses) or None."""
    n = x.shape[1]
    size = 3 * n
    force, f0 = bufs[FORCE], bufs[F0]
    par, flags = mdl[PAR], mdl[FLAGS]
    rf = bufs[GRAD].reshape(size) if flags[8] else mdl[REST].reshape(size)
    on = (flags[5], flags[1], flags[3])
    vpar = (par[2], par[4])
    for b in range(x.shape[0]):
        constant_force(f, has_f, b, mdl[MG], f0, 0)
        force[:] = par[10]
        xb = x[b].reshape((n, 3, 1))
        vb = v[b].reshape((n, 3, 1))
        add_internal(xb, vb, mdl, force, bufs[GRAD], small, 1)
        if contact is not None:
            env_stage(x[b], v[b], contact, b, 0, 0.0, force.reshape((n, 3)))
        xf, vf, of, f0f, ob = (
            xb.reshape(size),
            vb.reshape(size),
            force.reshape(size),
            f0.reshape(size),
            out[b],
        )
        obf = ob.reshape(size)
        for q in range(size):
            obf[q] = total(of[q], f0f[q], xf[q], vf[q], rf[q], on, vpar)
