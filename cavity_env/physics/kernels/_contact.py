"""The compiled contact queries: per-environment loops, a batched wrapper and a Python front end.

The same arithmetic as the NumPy reference :mod:`cavity_env.physics.contact` (conventions, the
feature-ownership rule and the degenerate cases are documented there), written as scalar loops over one
environment's ``(N, 3)`` rows so that other compiled code - the fused RK4 kernel's force evaluation - can
call :func:`tool_contact_env` and :func:`plane_contact_env` directly. Vectors are tuples of three floats
(registers, no allocation). Everything is computed in float64 whatever the storage dtype; the per-env
functions *add* vertex forces into the caller's buffer.

Per tool: a broad phase, then faces (line-contact pieces and point candidates), edges (pieces and point
contacts), faces again (point contacts, unless on the seam of an edge piece), vertices, and the pieces
with their shares. Face frames (normal, in-plane edge normals) are computed on demand, once per state.

Broad phase, in two levels, both conservative (a feature within ``r`` of the shaft always passes), so
the result is the reference's, summed in another order:

- *A cached list per tool* (rebuilt rarely). At a reference state ``x_ref`` with the tip at ``p_ref``
  it keeps the faces whose exact distance to the shaft (:func:`_shaft_triangle2`) is within
  ``r + margin``, the edges of those faces within ``r + margin`` themselves, and every vertex of those
  faces. While every vertex is within ``D`` of ``x_ref`` and the tip within ``d`` of ``p_ref`` with
  ``D + d <= margin``, a feature within ``r`` of the shaft now was within ``r + D + d`` of it then
  (move each point of the feature and of the shaft back: a point of a face or an edge moves at most as
  far as its farthest vertex), so it is on the list. A bounding-sphere test (centroid ``c_f``, radius
  ``rho_f`` = farthest vertex) spares the exact distance for faces far away. One pass over the
  vertices per call measures ``D`` (shared by the tools); a call that finds a tool's bound broken
  rebuilds every tool's list from the current state (passes over all faces, edges and vertices).
  Margin: :data:`CACHE_MARGIN` of the tool radius plus the mean face radius. The rebuild also keeps
  the tool's *clearance*, the least face distance minus ``r`` (at most the margin): every edge and
  vertex lies on a face, so while ``D + d`` is below it nothing can be within ``r``, and the tool is
  skipped outright. Inside the fused kernel's stages a list lasts for many stages; a fresh scratch or
  another environment's state simply rebuilds.
- *Cheap tests per listed feature* on the current state: a face passes when its current centroid is
  within ``r + rho_f + 2 D`` of the shaft (``rho_f`` from the reference state grows by at most ``2 D``)
  and the shaft comes within ``r`` of its plane (unnormalised normal: no root, no division) and, for a
  ball, its centre projects into the face (three cross-product signs: a face point contact needs the
  centre in the face's open prism); an edge
  when it is within ``r`` of a ball tool (point-segment distance) or its midpoint within
  ``r + L_ref / 2 + 2 D`` of a shaft; a vertex when it is within ``r``. The vertices go first: their
  distances screen the faces and edges before any of that (a feature within ``r`` has every vertex
  within ``r`` plus its longest edge, which grows by at most ``2 D``). Each test is implied by the
  feature being within ``r``, with a relative slack of :data:`SLACK` for round-off.

The lists are in ascending feature index and filtering keeps that order, so the contacts are applied in
an order that depends only on which features touch: whatever the cache held, the same contacts sum to
the same bits (batched equals single, cached equals fresh).
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from cavity_env.physics.contact import (
    DEGENERATE_TOL,
    PARALLEL_TOL,
    ContactTopology,
    Planes,
    ToolContact,
    Tools,
)
from cavity_env.physics.model import FloatArray

OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy"}
"""No ``fastmath``: contraction into FMA would change the sign tests that decide feature ownership.
The per-feature helpers are also ``inline="always"`` and take arrays, not the topology tuple: a call
that passes arrays across a function boundary pays their reference counts (~100 ns with the tuple),
more than the arithmetic."""
BORROWED: dict[str, Any] = {**OPTIONS, "_nrt": False}
"""Options of the per-stage entry points (:func:`plane_contact_env`, ``_coupled.add_contact``, which
inlines :func:`tool_contact_env`): numba's runtime (NRT) off, so no reference counting. They allocate
nothing and only read and write arrays their caller holds for the whole call, so there is nothing for
it to manage; with it on, each array taken out of the contact tuple, reshaped or passed to a call was
incref'd and decref'd, atomically: ~50 pairs per call, 0.8 us of the 1.4 us a stage with two clear
tools cost (measured on the stomach). A function that needed the runtime (an allocation) would not
compile under these options."""

PARALLEL_TOL2 = PARALLEL_TOL**2
# Columns of the per-face frame scratch (F, 16): unit normal, in-plane edge normals w of the 3 slots,
# |w|^2, and the stamp of the state they were computed for.
NRM, W, WSQ, READY = 0, 3, 12, 15
N_FRAME = 16
# Scratch tuple (see make_scratch). Stamp columns hold the counter value of the tool query that set them,
# so nothing is cleared between tools or states.
FRAME, FSIG, PIECES, VSTAMP, FSTAMP, ESTAMP, CAND_V, CAND_F, CAND_E, CAND_P, COUNTER = range(11)
# The broad phase's cache (see the module docstring): reference positions, face radii and edge half
# lengths there, per tool (valid, p_ref, margin) and its lists of faces, edges and vertices with counts.
X_REF, F_RADIUS, E_HALF, T_CACHE, LIST_F, LIST_E, LIST_V, LIST_N, F_LONG, V_DIST2 = range(11, 21)
SEEN, PIECE = 0, 1
VALID, P_REF, MARGIN, CLEAR = 0, 1, 4, 5
CACHE_MARGIN = 0.25
"""Margin of the cached lists, in (tool radius + mean face radius): larger lists, rarer rebuilds."""
SLACK = 1e-6
"""Relative slack on every broad-phase radius, far above the round-off of the distances it compares."""
DEFAULT_TOOLS = 8
"""Tools a :func:`make_scratch` scratch caches lists for unless told otherwise."""
PLANE_BLOCK = 32
"""Vertices per block of :func:`plane_contact_env`'s first pass (measured: 16 to 64 cost alike)."""
# Topology tuple (see pack_topology).
FACES, SLOT_LO, SLOT_HI, FACE_EDGES, EDGES, EDGE_FACES, EDGE_SLOTS, VE_PTR, VE, VNBR, VF_PTR, VF = range(12)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _row(a, i):  # type: ignore[no-untyped-def]
    """Row i of an (N, 3) array as a float64 tuple."""
    return (np.float64(a[i, 0]), np.float64(a[i, 1]), np.float64(a[i, 2]))


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _sub(a, b):  # type: ignore[no-untyped-def]
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _add(a, b):  # type: ignore[no-untyped-def]
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _scale(s, a):  # type: ignore[no-untyped-def]
    return (s * a[0], s * a[1], s * a[2])


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _dot(a, b):  # type: ignore[no-untyped-def]
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _cross(a, b):  # type: ignore[no-untyped-def]
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _unit(a):  # type: ignore[no-untyped-def]
    """a / |a|, and 0 where |a| == 0 (the reference's _unit)."""
    length = np.sqrt(_dot(a, a))
    inv = 1.0 / length if length != 0.0 else 0.0
    return _scale(inv, a)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _frame_w(frame, f, k):  # type: ignore[no-untyped-def]
    c = W + 3 * k
    return (frame[f, c], frame[f, c + 1], frame[f, c + 2])


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _frame_n(frame, f):  # type: ignore[no-untyped-def]
    return (frame[f, NRM], frame[f, NRM + 1], frame[f, NRM + 2])


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _sign_side(pf, p0, s, n):  # type: ignore[no-untyped-def]
    """+-1: the side of n the shaft's far end lies on, else the tip's, else +1."""
    far = _dot(_sub(pf, s), n)
    if far != 0.0:
        return 1.0 if far > 0.0 else -1.0
    tip = _dot(_sub(p0, s), n)
    if tip != 0.0:
        return 1.0 if tip > 0.0 else -1.0
    return 1.0


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def face_frame(x, faces, slot_lo, slot_hi, frame, f, stamp):  # type: ignore[no-untyped-def]
    """Unit normal, in-plane edge normals w and |w|^2 of face f into ``frame``, once per state (stamp).

    On demand, only for faces the broad phase lets through: computing all of them cost more than the
    rest of the query on a 162-vertex sphere.
    """
    if frame[f, READY] != stamp:  # one exit: an early return in a function of arrays cost ~20 ns a call
        x0, x1, x2 = _row(x, faces[f, 0]), _row(x, faces[f, 1]), _row(x, faces[f, 2])
        n = _unit(_cross(_sub(x1, x0), _sub(x2, x0)))
        frame[f, NRM], frame[f, NRM + 1], frame[f, NRM + 2] = n[0], n[1], n[2]
        for k in range(3):
            xl = _row(x, slot_lo[f, k])
            d = _sub(_row(x, faces[f, k]), xl)
            e = _sub(_row(x, slot_hi[f, k]), xl)
            ee = _dot(e, e)
            t = _dot(d, e) / ee if ee != 0.0 else 0.0
            w = _sub(d, _scale(t, e))
            c = W + 3 * k
            frame[f, c], frame[f, c + 1], frame[f, c + 2] = w[0], w[1], w[2]
            frame[f, WSQ + k] = _dot(w, w)
        frame[f, READY] = stamp


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def hunt_crossley(law, delta, rate):  # type: ignore[no-untyped-def]
    """Normal force ``max(0, k delta^e (1 + c delta_dot))``, N (Hunt & Crossley 1975)."""
    d = max(delta, 0.0)
    f = law[0] * d ** law[1] * (1.0 + law[2] * rate)
    return max(f, 0.0)


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _face_at(x, faces, slot_lo, frame, f, p0, a, c0, c1, sigma):  # type: ignore[no-untyped-def]
    """Side values, barycentric weights, surface point and plane distance of q = p0 + sigma a over face f."""
    q = _add(p0, _scale(sigma, a))
    s0 = _dot(_sub(q, _row(x, slot_lo[f, 0])), _frame_w(frame, f, 0))
    s1 = _dot(_sub(q, _row(x, slot_lo[f, 1])), _frame_w(frame, f, 1))
    s2 = _dot(_sub(q, _row(x, slot_lo[f, 2])), _frame_w(frame, f, 2))
    wq0, wq1, wq2 = frame[f, WSQ], frame[f, WSQ + 1], frame[f, WSQ + 2]
    b0 = max(s0, 0.0) / wq0 if wq0 != 0.0 else 0.0
    b1 = max(s1, 0.0) / wq1 if wq1 != 0.0 else 0.0
    b2 = max(s2, 0.0) / wq2 if wq2 != 0.0 else 0.0
    tot = b0 + b1 + b2
    inv = 1.0 / tot if tot != 0.0 else 0.0
    l0, l1, l2 = b0 * inv, b1 * inv, b2 * inv
    point = _add(
        _add(_scale(l0, _row(x, faces[f, 0])), _scale(l1, _row(x, faces[f, 1]))),
        _scale(l2, _row(x, faces[f, 2])),
    )
    inside = s0 > 0.0 and s1 > 0.0 and s2 > 0.0
    return inside, (l0, l1, l2), point, abs(c0 + sigma * c1)


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _edge_at(x, edges, edge_faces, edge_slots, frame, e, p0, a, pf, r, sigma):  # type: ignore[no-untyped-def]
    """Wedge test, weights (i, j), surface point, normal and distance of q = p0 + sigma a against edge e."""
    i, j = edges[e, 0], edges[e, 1]
    fa, fb = edge_faces[e, 0], edge_faces[e, 1]
    xi, xj = _row(x, i), _row(x, j)
    q = _add(p0, _scale(sigma, a))
    ai = _dot(_sub(q, xi), _sub(xj, xi))
    aj = _dot(_sub(q, xj), _sub(xi, xj))
    wedge = ai > 0.0 and aj > 0.0 and _dot(_sub(q, xi), _frame_w(frame, fa, edge_slots[e, 0])) <= 0.0
    if wedge and fb >= 0:
        wedge = _dot(_sub(q, xi), _frame_w(frame, fb, edge_slots[e, 1])) <= 0.0
    tot = ai + aj
    lj = ai / tot if tot != 0.0 else 0.0
    li = aj / tot if tot != 0.0 else 0.0
    point = _add(_scale(li, xi), _scale(lj, xj))
    dvec = _sub(q, point)
    dist = np.sqrt(_dot(dvec, dvec))
    if dist > DEGENERATE_TOL * r:
        n = _scale(1.0 / dist, dvec)
    else:
        nb_ = _frame_n(frame, fb) if fb >= 0 else (0.0, 0.0, 0.0)
        n = _unit(_add(_frame_n(frame, fa), nb_))
        n = _scale(_sign_side(pf, p0, point, n), n)
    return wedge, li, lj, point, n, dist


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _apply(v, i0, i1, i2, lam, point, n, delta, weight, law, tool, outs):  # type: ignore[no-untyped-def]
    """The law at one contact: barycentric shares to vertices i0..i2, minus the sum to the tool.

    ``tool`` = (tip centre, tool velocity, tool index); ``outs`` = (vertex forces, tool forces, tool
    torques, penetrations).
    """
    p0, tv, t = tool
    out_f, out_tf, out_tt, out_pen = outs
    vs = _add(_add(_scale(lam[0], _row(v, i0)), _scale(lam[1], _row(v, i1))), _scale(lam[2], _row(v, i2)))
    v_rel = _sub(vs, tv)
    rate = _dot(n, v_rel)
    fn = hunt_crossley(law, delta, rate)  # Hunt & Crossley normal force
    vt = _sub(v_rel, _scale(rate, n))
    scale = law[3] * fn / np.sqrt(_dot(vt, vt) + law[4] * law[4])  # regularised Coulomb friction
    force = _scale(weight, _sub(_scale(-scale, vt), _scale(fn, n)))
    for k in range(3):
        out_f[i0, k] += lam[0] * force[k]
        out_f[i1, k] += lam[1] * force[k]
        out_f[i2, k] += lam[2] * force[k]
    tau = _cross(_sub(point, p0), force)
    for k in range(3):
        out_tf[t, k] -= force[k]
        out_tt[t, k] -= tau[k]
    out_pen[t] = max(out_pen[t], delta)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _face_side(c0, cf):  # type: ignore[no-untyped-def]
    """+-1: the side of the plane the far end (distance cf) lies on, else the tip's, else +1."""
    if cf != 0.0:
        return 1.0 if cf > 0.0 else -1.0
    if c0 != 0.0:
        return 1.0 if c0 > 0.0 else -1.0
    return 1.0


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _face_piece(x, slot_lo, frame, f, p0, a, length):  # type: ignore[no-untyped-def]
    """Stretch of the shaft over face f's open prism: (start, end), empty when end <= start."""
    lo, hi = 0.0, np.inf
    empty = False
    for k in range(3):
        w = _frame_w(frame, f, k)
        s0 = _dot(_sub(p0, _row(x, slot_lo[f, k])), w)
        g = _dot(a, w)
        if g > 0.0:
            lo = max(lo, -s0 / g)
        elif g < 0.0:
            hi = min(hi, -s0 / g)
        elif s0 <= 0.0:
            empty = True
    lo = min(max(lo, 0.0), length)
    hi = min(max(hi, 0.0), length)
    if empty:
        hi = lo
    return lo, hi


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _face_plane(x, faces, frame, f, p0, a, length):  # type: ignore[no-untyped-def]
    """Unit normal of face f, and the signed plane distances c0 of the tip and cf of the far end."""
    n = _frame_n(frame, f)
    c0 = _dot(_sub(p0, _row(x, faces[f, 0])), n)
    c1 = _dot(a, n)
    return n, c0, c1, c0 + length * c1


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _edge_sigma(x, edges, e, p0, a, length):  # type: ignore[no-untyped-def]
    """Shaft parameter of edge e's closest pair (Ericson 2005, 5.1.9, unit axis), or of its line piece.

    Returns (parallel, sigma, piece length); a parallel edge with no stretch has piece length 0.
    """
    xi = _row(x, edges[e, 0])
    ed = _sub(_row(x, edges[e, 1]), xi)
    ee = _dot(ed, ed)
    rel = _sub(p0, xi)
    bb, cc, ff = _dot(a, ed), _dot(a, rel), _dot(ed, rel)
    denom = ee - bb * bb
    capsule = length > 0.0
    par = capsule and denom <= PARALLEL_TOL2 * ee and ee > 0.0
    sig, stretch = 0.0, 0.0
    if par:
        r_lo, r_hi = -ff / bb, (ee - ff) / bb
        e_lo = min(max(r_lo if bb > 0.0 else r_hi, 0.0), length)
        e_hi = min(max(r_hi if bb > 0.0 else r_lo, 0.0), length)
        if e_hi > e_lo:
            sig, stretch = 0.5 * (e_lo + e_hi), e_hi - e_lo
    elif capsule and ee > 0.0:
        sig = min(max((bb * ff - cc * ee) / denom, 0.0), length)
        tt = (bb * sig + ff) / ee
        if tt < 0.0:
            sig = min(max(-cc, 0.0), length)
        elif tt > 1.0:
            sig = min(max(bb - cc, 0.0), length)
    return par, sig, stretch


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _to_shaft2(pt, p0, a, length):  # type: ignore[no-untyped-def]
    """Squared distance from the point ``pt`` to the shaft segment ``p0 + [0, length] a``."""
    d = _sub(pt, _add(p0, _scale(min(max(_dot(_sub(pt, p0), a), 0.0), length), a)))
    return _dot(d, d)


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _outside(xa, xb, nrm, nn, q):  # type: ignore[no-untyped-def]
    """Whether ``q`` projects clearly outside the edge ``xa -> xb`` of a counter-clockwise face with
    unnormalised normal ``nrm`` (``nn = |nrm|^2``): beyond a relative slack of :data:`SLACK`."""
    e, d = _sub(xb, xa), _sub(q, xa)
    side = _dot(nrm, _cross(e, d))
    return side < 0.0 and side * side > SLACK * SLACK * nn * _dot(e, e) * _dot(d, d)


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _over(x0, x1, x2, nrm, nn, q):  # type: ignore[no-untyped-def]
    """Whether a ball's centre ``q`` may lie over the face (in its open prism, up to the slack)."""
    return not (_outside(x0, x1, nrm, nn, q) or _outside(x1, x2, nrm, nn, q) or _outside(x2, x0, nrm, nn, q))


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _point_segment2(q, xa, xb):  # type: ignore[no-untyped-def]
    """Squared distance from the point ``q`` to the segment ``xa -> xb``."""
    ed = _sub(xb, xa)
    ee = _dot(ed, ed)
    u = min(max(_dot(_sub(q, xa), ed) / ee, 0.0), 1.0) if ee > 0.0 else 0.0
    d = _sub(q, _add(xa, _scale(u, ed)))
    return _dot(d, d)


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _shaft_segment2(p0, a, length, xa, xb):  # type: ignore[no-untyped-def]
    """Squared distance between the shaft ``p0 + [0, length] a`` (unit ``a``) and the segment
    ``xa -> xb``: the closest pair of Ericson (2005, 5.1.9), and never more than the four end-to-segment
    distances (the closest pair's formula is ill-conditioned for near-parallel segments, where an end
    attains the minimum to within the sine of their angle)."""
    pf = _add(p0, _scale(length, a))
    best = min(
        _point_segment2(p0, xa, xb),
        _point_segment2(pf, xa, xb),
        _to_shaft2(xa, p0, a, length),
        _to_shaft2(xb, p0, a, length),
    )
    ed = _sub(xb, xa)
    ee = _dot(ed, ed)
    if length > 0.0 and ee > 0.0:
        rel = _sub(p0, xa)
        bb, cc, ff = _dot(a, ed), _dot(a, rel), _dot(ed, rel)
        denom = ee - bb * bb  # |a|^2 |ed|^2 - (a . ed)^2 with |a| = 1
        if denom > 0.0:
            sig = min(max((bb * ff - cc * ee) / denom, 0.0), length)
            u = (bb * sig + ff) / ee
            if u < 0.0:
                sig, u = min(max(-cc, 0.0), length), 0.0
            elif u > 1.0:
                sig, u = min(max(bb - cc, 0.0), length), 1.0
            d = _sub(_add(p0, _scale(sig, a)), _add(xa, _scale(u, ed)))
            best = min(best, _dot(d, d))
    return best


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _in_prism(x0, x1, x2, nrm, q):  # type: ignore[no-untyped-def]
    """Whether ``q`` projects into the closed triangle ``x0 x1 x2`` (unnormalised normal ``nrm``)."""
    return (
        _dot(nrm, _cross(_sub(x1, x0), _sub(q, x0))) >= 0.0
        and _dot(nrm, _cross(_sub(x2, x1), _sub(q, x1))) >= 0.0
        and _dot(nrm, _cross(_sub(x0, x2), _sub(q, x2))) >= 0.0
    )


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _shaft_triangle2(p0, a, length, x0, x1, x2):  # type: ignore[no-untyped-def]
    """Squared distance between the shaft ``p0 + [0, length] a`` and the triangle ``x0 x1 x2``.

    Zero if the shaft pierces it; else the least of its edges' distances to the shaft and each shaft
    end's distance to its plane where the end projects into it (a closest pair not on an edge has a
    shaft end over the face). Round-off in the prism test can only pick a plane distance within
    round-off of the edge distance it replaces.
    """
    best = min(
        _shaft_segment2(p0, a, length, x0, x1),
        _shaft_segment2(p0, a, length, x1, x2),
        _shaft_segment2(p0, a, length, x2, x0),
    )
    nrm = _cross(_sub(x1, x0), _sub(x2, x0))
    nn = _dot(nrm, nrm)
    if nn > 0.0:
        c0 = _dot(_sub(p0, x0), nrm)
        if _in_prism(x0, x1, x2, nrm, p0):
            best = min(best, c0 * c0 / nn)
        if length > 0.0:
            pf = _add(p0, _scale(length, a))
            cf = _dot(_sub(pf, x0), nrm)
            if _in_prism(x0, x1, x2, nrm, pf):
                best = min(best, cf * cf / nn)
            if (
                c0 * cf <= 0.0
                and c0 != cf
                and _in_prism(x0, x1, x2, nrm, _add(p0, _scale(length * c0 / (c0 - cf), a)))
            ):
                best = 0.0
    return best


@nb.njit(**OPTIONS)  # type: ignore[misc]
def _rebuild(x, tip, topo, tools, scratch):  # type: ignore[no-untyped-def]
    """Every tool's cached lists from the current state ``x`` and tips (see the module docstring)."""
    radius, length_t, axis = tools
    faces, face_edges, edges = topo[FACES], topo[FACE_EDGES], topo[EDGES]
    x_ref, f_radius, e_half, cache = scratch[X_REF], scratch[F_RADIUS], scratch[E_HALF], scratch[T_CACHE]
    list_f, list_e, list_v, list_n = scratch[LIST_F], scratch[LIST_E], scratch[LIST_V], scratch[LIST_N]
    vstamp, fstamp, estamp, counter = scratch[VSTAMP], scratch[FSTAMP], scratch[ESTAMP], scratch[COUNTER]
    for i in range(x.shape[0]):
        for k in range(3):
            x_ref[i, k] = x[i, k]
    f_long = scratch[F_LONG]
    mean_radius = 0.0
    for f in range(faces.shape[0]):
        x0, x1, x2 = _row(x, faces[f, 0]), _row(x, faces[f, 1]), _row(x, faces[f, 2])
        c = _scale(1.0 / 3.0, _add(_add(x0, x1), x2))
        d0, d1, d2 = _sub(x0, c), _sub(x1, c), _sub(x2, c)
        f_radius[f] = np.sqrt(max(_dot(d0, d0), _dot(d1, d1), _dot(d2, d2)))
        e0, e1, e2 = _sub(x1, x0), _sub(x2, x1), _sub(x0, x2)
        f_long[f] = np.sqrt(max(_dot(e0, e0), _dot(e1, e1), _dot(e2, e2)))
        mean_radius += f_radius[f]
    mean_radius /= max(faces.shape[0], 1)
    for e in range(edges.shape[0]):
        d = _sub(_row(x, edges[e, 1]), _row(x, edges[e, 0]))
        e_half[e] = 0.5 * np.sqrt(_dot(d, d))
    for t in range(radius.shape[0]):
        counter[0] += 1
        stamp = counter[0]
        r, length = np.float64(radius[t]), np.float64(length_t[t])
        p0, a = _row(tip, t), _row(axis, t)
        margin = CACHE_MARGIN * (r + mean_radius)
        reach = (r + margin) * (1.0 + SLACK)
        clear = margin
        n_f = 0
        for f in range(faces.shape[0]):
            x0, x1, x2 = _row(x, faces[f, 0]), _row(x, faces[f, 1]), _row(x, faces[f, 2])
            c = _scale(1.0 / 3.0, _add(_add(x0, x1), x2))
            sphere = (r + f_radius[f] + margin) * (1.0 + SLACK)
            if _to_shaft2(c, p0, a, length) > sphere * sphere:  # its bounding sphere is out of reach
                continue
            dist2 = _shaft_triangle2(p0, a, length, x0, x1, x2)
            if dist2 <= reach * reach:
                clear = min(clear, (np.sqrt(dist2) - r) * (1.0 - SLACK) - SLACK * reach)
                list_f[t, n_f] = f
                n_f += 1
                fstamp[f, SEEN] = stamp
                for k in range(3):
                    vstamp[faces[f, k]] = stamp
                    estamp[face_edges[f, k], SEEN] = stamp
        # The edges of listed faces that are themselves within reach, and every vertex of a listed face
        # (the per-stage screens of faces and edges read their vertices' distances).
        n_e = n_v = 0
        for e in range(edges.shape[0]):
            if estamp[e, SEEN] == stamp:
                xi, xj = _row(x, edges[e, 0]), _row(x, edges[e, 1])
                if _shaft_segment2(p0, a, length, xi, xj) <= reach * reach:
                    list_e[t, n_e] = e
                    n_e += 1
        for i in range(x.shape[0]):
            if vstamp[i] == stamp:
                list_v[t, n_v] = i
                n_v += 1
        list_n[t, 0], list_n[t, 1], list_n[t, 2] = n_f, n_e, n_v
        cache[t, VALID] = 1.0
        cache[t, P_REF], cache[t, P_REF + 1], cache[t, P_REF + 2] = p0[0], p0[1], p0[2]
        cache[t, MARGIN] = margin
        cache[t, CLEAR] = clear


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _disp2(x, x_ref, i):  # type: ignore[no-untyped-def]
    """Squared displacement of vertex i from the reference state."""
    d = _sub(_row(x, i), _row(x_ref, i))
    return _dot(d, d)


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _refresh(x, tip, topo, tools, scratch, measured):  # type: ignore[no-untyped-def]
    """The largest vertex displacement ``D`` from the cache's reference state (0 after a rebuild), with
    the lists rebuilt first wherever a tool's bound ``D + d <= margin`` is broken or was never set.

    ``measured``: ``D`` where the caller has measured it (:func:`lanes_displacement`), else negative."""
    n_tools = tools[0].shape[0]
    if n_tools > scratch[T_CACHE].shape[0]:
        raise ValueError("tool_contact_env: more tools than the scratch caches (make_scratch n_tools)")
    x_ref, cache = scratch[X_REF], scratch[T_CACHE]
    if measured >= 0.0:
        disp = measured
    else:
        # Four running maxima: one chain would wait on each max's latency (~3x slower, measured).
        n = x.shape[0]
        m0 = m1 = m2 = m3 = 0.0
        for i in range(0, n - 3, 4):
            m0 = max(m0, _disp2(x, x_ref, i))
            m1 = max(m1, _disp2(x, x_ref, i + 1))
            m2 = max(m2, _disp2(x, x_ref, i + 2))
            m3 = max(m3, _disp2(x, x_ref, i + 3))
        for i in range(n - n % 4, n):
            m0 = max(m0, _disp2(x, x_ref, i))
        disp = np.sqrt(max(max(m0, m1), max(m2, m3)))
    ok = True
    for t in range(n_tools):
        dt = _sub(_row(tip, t), (cache[t, P_REF], cache[t, P_REF + 1], cache[t, P_REF + 2]))
        if not (cache[t, VALID] == 1.0 and disp + np.sqrt(_dot(dt, dt)) <= cache[t, MARGIN]):
            ok = False
    if ok:
        return disp
    _rebuild(x, tip, topo, tools, scratch)
    return 0.0


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _candidates(x, topo, scratch, t, p0, a, length, r, disp):  # type: ignore[no-untyped-def]
    """Tool ``t``'s cached features that pass the sphere tests on the current state (see the module
    docstring), in ascending index. Returns their counts (lists in scratch)."""
    faces, edges = topo[FACES], topo[EDGES]
    f_radius, e_half, f_long, vd2 = scratch[F_RADIUS], scratch[E_HALF], scratch[F_LONG], scratch[V_DIST2]
    list_f, list_e, list_v, list_n = scratch[LIST_F], scratch[LIST_E], scratch[LIST_V], scratch[LIST_N]
    cand_v, cand_f, cand_e = scratch[CAND_V], scratch[CAND_F], scratch[CAND_E]
    grow = 2.0 * disp
    r2 = r * r * (1.0 + SLACK) ** 2
    capsule = length > 0.0
    n_f = n_e = n_v = 0
    cache = scratch[T_CACHE]
    moved = _sub(p0, (cache[t, P_REF], cache[t, P_REF + 1], cache[t, P_REF + 2]))
    if disp + np.sqrt(_dot(moved, moved)) < cache[t, CLEAR]:  # no face can be within r: none touches
        return n_v, n_f, n_e
    # Vertices first: their distances also screen the faces and edges (a feature within r has every
    # vertex within r + its longest edge, which grows by at most 2 D).
    for m in range(list_n[t, 2]):
        i = list_v[t, m]
        vd2[i] = _to_shaft2(_row(x, i), p0, a, length)
        if vd2[i] <= r2:
            cand_v[n_v] = i
            n_v += 1
    for m in range(list_n[t, 0]):
        f = list_f[t, m]
        reach = (r + f_long[f] + grow) * (1.0 + SLACK)
        if max(vd2[faces[f, 0]], vd2[faces[f, 1]], vd2[faces[f, 2]]) > reach * reach:
            continue
        x0, x1, x2 = _row(x, faces[f, 0]), _row(x, faces[f, 1]), _row(x, faces[f, 2])
        c = _scale(1.0 / 3.0, _add(_add(x0, x1), x2))
        reach = (r + f_radius[f] + grow) * (1.0 + SLACK)
        if _to_shaft2(c, p0, a, length) <= reach * reach:
            # and the shaft within r of the face's plane (unnormalised normal: no root, no division)
            nrm = _cross(_sub(x1, x0), _sub(x2, x0))
            c0 = _dot(_sub(p0, x0), nrm)
            cf = c0 + length * _dot(a, nrm) if capsule else c0
            near = min(abs(c0), abs(cf))
            nn = _dot(nrm, nrm)
            if (c0 * cf <= 0.0 or near * near <= r2 * nn) and (capsule or _over(x0, x1, x2, nrm, nn, p0)):
                cand_f[n_f] = f
                n_f += 1
    for m in range(list_n[t, 1]):
        e = list_e[t, m]
        reach = (r + 2.0 * e_half[e] + grow) * (1.0 + SLACK)
        if max(vd2[edges[e, 0]], vd2[edges[e, 1]]) > reach * reach:
            continue
        xi, xj = _row(x, edges[e, 0]), _row(x, edges[e, 1])
        if capsule:  # the midpoint's sphere
            mid = _scale(0.5, _add(xi, xj))
            reach = (r + e_half[e] + grow) * (1.0 + SLACK)
            passes = _to_shaft2(mid, p0, a, length) <= reach * reach
        else:  # a ball: its exact distance to the segment
            ed = _sub(xj, xi)
            ee = _dot(ed, ed)
            u = min(max(_dot(_sub(p0, xi), ed) / ee, 0.0), 1.0) if ee > 0.0 else 0.0
            d = _sub(p0, _add(xi, _scale(u, ed)))
            passes = _dot(d, d) <= r2
        if passes:
            cand_e[n_e] = e
            n_e += 1
    return n_v, n_f, n_e


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def tool_contact_env(  # type: ignore[no-untyped-def]
    x, v, tip, tool_v, topo, tools, law, scratch, out_f, out_tf, out_tt, out_pen, measured
):
    """One environment: add the tools' contact forces into ``out_f`` (N, 3); write ``out_tf``, ``out_tt``
    (T, 3) (force and torque about the tip on each tool) and ``out_pen`` (T,) (deepest penetration).

    ``x``, ``v`` (N, 3) m, m/s; ``tip``, ``tool_v`` (T, 3) m, m/s; ``topo`` from :func:`pack_topology`,
    ``tools`` from :func:`pack_tools`, ``law`` (5,) from ``ContactLaw.as_array``, ``scratch`` from
    :func:`make_scratch`. Any float dtype; arithmetic in float64.

    Broad phase: the cached lists and sphere tests of the module docstring; ``scratch`` carries the
    cache from call to call (any state may follow any other: a broken bound rebuilds). ``measured``:
    the largest vertex displacement from the cache's reference state where the caller measured it
    (negative: measured here).
    """
    radius, length_t, axis = tools
    frame, fsig, pieces, fstamp, estamp = (
        scratch[FRAME],
        scratch[FSIG],
        scratch[PIECES],
        scratch[FSTAMP],
        scratch[ESTAMP],
    )
    cand_v, cand_f, cand_e, cand_p, counter = (
        scratch[CAND_V],
        scratch[CAND_F],
        scratch[CAND_E],
        scratch[CAND_P],
        scratch[COUNTER],
    )
    faces, slot_lo, slot_hi, face_edges = topo[FACES], topo[SLOT_LO], topo[SLOT_HI], topo[FACE_EDGES]
    edges, edge_faces, edge_slots = topo[EDGES], topo[EDGE_FACES], topo[EDGE_SLOTS]
    ve_ptr, ve, vnbr, vf_ptr, vf = topo[VE_PTR], topo[VE], topo[VNBR], topo[VF_PTR], topo[VF]
    outs = (out_f, out_tf, out_tt, out_pen)
    counter[0] += 1
    frame_stamp = np.float64(counter[0])  # frames computed for this state carry it
    disp = _refresh(x, tip, topo, tools, scratch, measured)
    for t in range(radius.shape[0]):
        counter[0] += 1
        stamp = counter[0]
        r, length = np.float64(radius[t]), np.float64(length_t[t])
        p0, a, tv = _row(tip, t), _row(axis, t), _row(tool_v, t)
        pf = _add(p0, _scale(length, a))
        capsule = length > 0.0
        tool = (p0, tv, t)
        out_pen[t] = 0.0
        for k in range(3):
            out_tf[t, k] = 0.0
            out_tt[t, k] = 0.0
        n_v, n_f, n_e = _candidates(x, topo, scratch, t, p0, a, length, r, disp)
        for m in range(n_f):
            face_frame(x, faces, slot_lo, slot_hi, frame, cand_f[m], frame_stamp)
        n_pieces = n_points = 0
        # Faces: line-contact pieces, and point candidates (applied after the edges, for the seams).
        for m in range(n_f):
            f = cand_f[m]
            n, c0, c1, cf = _face_plane(x, faces, frame, f, p0, a, length)
            if capsule and abs(c1) <= PARALLEL_TOL:
                lo, hi = _face_piece(x, slot_lo, frame, f, p0, a, length)
                if hi > lo:
                    sig = 0.5 * (lo + hi)
                    inside, lam, point, dist = _face_at(x, faces, slot_lo, frame, f, p0, a, c0, c1, sig)
                    if inside and r - dist > 0.0:
                        fstamp[f, PIECE] = stamp
                        pieces[n_pieces, 0], pieces[n_pieces, 1] = 0.0, f
                        pieces[n_pieces, 2], pieces[n_pieces, 3] = sig, hi - lo
                        n_pieces += 1
                continue
            if capsule and c0 * cf <= 0.0:
                sig = length * c0 / (c0 - cf)
            elif abs(c0) <= abs(cf):
                sig = 0.0
            else:
                sig = length
            sig = min(max(sig, 0.0), length)
            inside, lam, point, dist = _face_at(x, faces, slot_lo, frame, f, p0, a, c0, c1, sig)
            if inside and r - dist > 0.0:
                cand_p[n_points] = f
                fsig[f] = sig
                n_points += 1
        # Edges: pieces, and point contacts off the seams of face pieces.
        for m in range(n_e):
            e = cand_e[m]
            fa, fb = edge_faces[e, 0], edge_faces[e, 1]
            par, sig, stretch = _edge_sigma(x, edges, e, p0, a, length)
            if par and not stretch > 0.0:
                continue
            # its faces need not be candidates (a vertex out of reach): their frames on demand
            face_frame(x, faces, slot_lo, slot_hi, frame, fa, frame_stamp)
            if fb >= 0:
                face_frame(x, faces, slot_lo, slot_hi, frame, fb, frame_stamp)
            wedge, li, lj, point, n, dist = _edge_at(
                x, edges, edge_faces, edge_slots, frame, e, p0, a, pf, r, sig
            )
            if not (wedge and r - dist > 0.0):
                continue
            if par:
                estamp[e, PIECE] = stamp
                pieces[n_pieces, 0], pieces[n_pieces, 1] = 1.0, e
                pieces[n_pieces, 2], pieces[n_pieces, 3] = sig, stretch
                n_pieces += 1
            elif fstamp[fa, PIECE] != stamp and not (fb >= 0 and fstamp[fb, PIECE] == stamp):
                i, j = edges[e, 0], edges[e, 1]
                _apply(v, i, j, i, (li, lj, 0.0), point, n, r - dist, 1.0, law, tool, outs)
        # Faces: point contacts, unless they border an edge piece.
        for m in range(n_points):
            f = cand_p[m]
            if (
                estamp[face_edges[f, 0], PIECE] == stamp
                or estamp[face_edges[f, 1], PIECE] == stamp
                or estamp[face_edges[f, 2], PIECE] == stamp
            ):
                continue
            n, c0, c1, cf = _face_plane(x, faces, frame, f, p0, a, length)
            inside, lam, point, dist = _face_at(x, faces, slot_lo, frame, f, p0, a, c0, c1, fsig[f])
            side = _face_side(c0, cf)
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            _apply(v, i0, i1, i2, lam, point, _scale(side, n), r - dist, 1.0, law, tool, outs)
        # Vertices: inside the cone of every incident edge, off the seams.
        for m in range(n_v):
            vi = cand_v[m]
            xv = _row(x, vi)
            sig = min(max(_dot(_sub(xv, p0), a), 0.0), length)
            q = _add(p0, _scale(sig, a))
            dvec = _sub(q, xv)
            dist = np.sqrt(_dot(dvec, dvec))
            if not r - dist > 0.0:
                continue
            ok = True
            for k in range(ve_ptr[vi], ve_ptr[vi + 1]):
                if _dot(_sub(q, xv), _sub(_row(x, vnbr[k]), xv)) > 0.0 or estamp[ve[k], PIECE] == stamp:
                    ok = False
                    break
            for k in range(vf_ptr[vi], vf_ptr[vi + 1]):
                if fstamp[vf[k], PIECE] == stamp:
                    ok = False
            if not ok:
                continue
            if dist > DEGENERATE_TOL * r:
                n = _scale(1.0 / dist, dvec)
            else:
                acc = (0.0, 0.0, 0.0)
                for k in range(vf_ptr[vi], vf_ptr[vi + 1]):
                    face_frame(x, faces, slot_lo, slot_hi, frame, vf[k], frame_stamp)
                    acc = _add(acc, _frame_n(frame, vf[k]))
                n = _unit(acc)
                n = _scale(_sign_side(pf, p0, xv, n), n)
            _apply(v, vi, vi, vi, (1.0, 0.0, 0.0), xv, n, r - dist, 1.0, law, tool, outs)
        # Line contacts: one law's worth shared by stretch length.
        total = 0.0
        for m in range(n_pieces):
            total += pieces[m, 3]
        for m in range(n_pieces):
            feature, sig, share = int(pieces[m, 1]), pieces[m, 2], pieces[m, 3] / total
            if pieces[m, 0] == 0.0:
                n, c0, c1, cf = _face_plane(x, faces, frame, feature, p0, a, length)
                inside, lam, point, dist = _face_at(x, faces, slot_lo, frame, feature, p0, a, c0, c1, sig)
                i0, i1, i2 = faces[feature, 0], faces[feature, 1], faces[feature, 2]
                n = _scale(_face_side(c0, cf), n)
            else:
                wedge, li, lj, point, n, dist = _edge_at(
                    x, edges, edge_faces, edge_slots, frame, feature, p0, a, pf, r, sig
                )
                i0, i1, i2 = edges[feature, 0], edges[feature, 1], edges[feature, 0]
                lam = (li, lj, 0.0)
            _apply(v, i0, i1, i2, lam, point, n, r - dist, share, law, tool, outs)


@nb.njit(**OPTIONS)  # type: ignore[misc]
def tool_contact_batch(x, v, tip, tool_v, topo, tools, law, scratch, out_f, out_tf, out_tt, out_pen):  # type: ignore[no-untyped-def]
    """Every environment of a batch in turn: ``out_f`` (B, N, 3) is zeroed and filled, tools as above."""
    for b in range(x.shape[0]):
        out_f[b] = 0.0
        tool_contact_env(
            x[b],
            v[b],
            tip[b],
            tool_v[b],
            topo,
            tools,
            law,
            scratch,
            out_f[b],
            out_tf[b],
            out_tt[b],
            out_pen[b],
            -1.0,
        )


@nb.njit(**OPTIONS, inline="always")  # type: ignore[misc]
def _plane_vertex(x, v, point, normal, law, out_f, i):  # type: ignore[no-untyped-def]
    """Add the planes' contact force on vertex i into ``out_f``: each touching plane's in turn."""
    xi = _row(x, i)
    acc = (0.0, 0.0, 0.0)
    touched = False
    for p in range(point.shape[0]):
        n = _row(normal, p)
        delta = -_dot(_sub(xi, _row(point, p)), n)
        if delta > 0.0:  # a plane clear of the vertex adds exactly zero: skipped
            vi = _row(v, i)
            rate = -_dot(vi, n)
            fn = hunt_crossley(law, delta, rate)
            vt = _sub(vi, _scale(_dot(vi, n), n))
            scale = law[3] * fn / np.sqrt(_dot(vt, vt) + law[4] * law[4])
            acc = _add(acc, _add(_scale(fn, n), _scale(-scale, vt)))
            touched = True
    if touched:
        for k in range(3):
            out_f[i, k] += acc[k]


@nb.njit(**BORROWED)  # type: ignore[misc]
def plane_contact_env(x, v, point, normal, law, out_f):  # type: ignore[no-untyped-def]
    """One environment: add vertex-plane contact forces of planes (P, 3) into ``out_f`` (N, 3).

    Two passes per block of :data:`PLANE_BLOCK` vertices: a branch-free count of the (vertex, plane)
    pairs in contact, by the same expression as the force's, then the force on each vertex of a block
    that has any. Most blocks touch nothing, and the count costs a third of the branchy loop (measured);
    a skipped vertex is one the force loop would have added nothing to, so the result is the same bits.
    """
    n_vertices = x.shape[0]
    for lo in range(0, n_vertices, PLANE_BLOCK):
        hi = min(lo + PLANE_BLOCK, n_vertices)
        touching = 0
        for p in range(point.shape[0]):
            n, pt = _row(normal, p), _row(point, p)
            for i in range(lo, hi):
                touching += 1 if -_dot(_sub(_row(x, i), pt), n) > 0.0 else 0
        if touching > 0:
            for i in range(lo, hi):
                _plane_vertex(x, v, point, normal, law, out_f, i)


@nb.njit(**BORROWED)  # type: ignore[misc]
def plane_contact_lanes(x, v, point, normal, law, count, out_f, touch):  # type: ignore[no-untyped-def]
    """:func:`plane_contact_env` for lanes ``0 .. count - 1`` of a lanes chunk (N, 3, L) at once, into
    ``out_f`` (N, 3, L); ``touch`` (L,) (any float dtype) is scratch.

    The first pass of each block counts every lane's touching pairs in one loop across lanes (the
    same expression as :func:`plane_contact_env`'s, in float64, so the same verdicts); a lane that has
    any then takes the block's vertices through :func:`_plane_vertex` on its strided rows, as
    :func:`plane_contact_env` would: the same bits.
    """
    n_vertices = x.shape[0]
    for lo in range(0, n_vertices, PLANE_BLOCK):
        hi = min(lo + PLANE_BLOCK, n_vertices)
        for lane in range(count):
            touch[lane] = 0.0
        for p in range(point.shape[0]):
            n0, n1, n2 = np.float64(normal[p, 0]), np.float64(normal[p, 1]), np.float64(normal[p, 2])
            p0, p1, p2 = np.float64(point[p, 0]), np.float64(point[p, 1]), np.float64(point[p, 2])
            for i in range(lo, hi):
                for lane in range(count):
                    d = (
                        (np.float64(x[i, 0, lane]) - p0) * n0
                        + (np.float64(x[i, 1, lane]) - p1) * n1
                        + (np.float64(x[i, 2, lane]) - p2) * n2
                    )
                    touch[lane] += 1.0 if -d > 0.0 else 0.0
        for lane in range(count):
            if touch[lane] > 0.0:
                xl, vl, fl = x[:, :, lane], v[:, :, lane], out_f[:, :, lane]
                for i in range(lo, hi):
                    _plane_vertex(xl, vl, point, normal, law, fl, i)


@nb.njit(**BORROWED)  # type: ignore[misc]
def lanes_displacement(x, x_ref, first, count, out):  # type: ignore[no-untyped-def]
    """Into ``out`` (L,): each lane's largest vertex displacement from its environment's reference state,
    for lanes ``0 .. count - 1`` of a chunk (N, 3, L) of environments ``first, ...``, with ``x_ref``
    (N, 3, B) (environment innermost, so the loop across lanes reads both contiguously).

    The same squared distances as :func:`_refresh`'s (``_disp2``: components subtracted, then summed
    in order) and the same maximum of them (a maximum does not depend on the order), so the same value.
    """
    for lane in range(count):
        out[lane] = 0.0
    for i in range(x.shape[0]):
        for lane in range(count):
            b = first + lane
            d0 = np.float64(x[i, 0, lane]) - np.float64(x_ref[i, 0, b])
            d1 = np.float64(x[i, 1, lane]) - np.float64(x_ref[i, 1, b])
            d2 = np.float64(x[i, 2, lane]) - np.float64(x_ref[i, 2, b])
            out[lane] = max(out[lane], d0 * d0 + d1 * d1 + d2 * d2)
    for lane in range(count):
        out[lane] = np.sqrt(out[lane])


@nb.njit(**OPTIONS)  # type: ignore[misc]
def plane_contact_batch(x, v, point, normal, law, out_f):  # type: ignore[no-untyped-def]
    """Every environment of a batch in turn into ``out_f`` (B, N, 3), zeroed first."""
    for b in range(x.shape[0]):
        out_f[b] = 0.0
        plane_contact_env(x[b], v[b], point, normal, law, out_f[b])


def pack_topology(topo: ContactTopology) -> tuple[Any, ...]:
    """The topology as the kernels read it: a tuple of contiguous int64 arrays, indexed by FACES.. VF."""
    fields = (
        topo.faces,
        topo.slot_lo,
        topo.slot_hi,
        topo.face_edges,
        topo.edges,
        topo.edge_faces,
        topo.edge_slots,
        topo.vertex_edges_ptr,
        topo.vertex_edges,
        topo.vertex_nbrs,
        topo.vertex_faces_ptr,
        topo.vertex_faces,
    )
    return tuple(np.ascontiguousarray(a, np.int64) for a in fields)


def pack_tools(tools: Tools) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(radius (T,), length (T,), axis (T, 3))``, float64, as the kernels read them."""
    return (
        np.ascontiguousarray(tools.radius_m),
        np.ascontiguousarray(tools.length_m),
        np.ascontiguousarray(tools.axis),
    )


def make_scratch(topo: ContactTopology, n_tools: int = DEFAULT_TOOLS) -> tuple[Any, ...]:
    """Work arrays of :func:`tool_contact_env` for one topology and up to ``n_tools`` tools: reusable
    across calls and states (stamps, nothing to clear; the broad phase's cache checks itself), one per
    thread."""
    n_faces, n_edges, n_vertices = topo.faces.shape[0], topo.edges.shape[0], topo.n_vertices
    n_tools = max(int(n_tools), 1)
    return (
        np.zeros((n_faces, N_FRAME)),  # FRAME
        np.zeros(n_faces),  # FSIG: shaft parameter of each face's point candidate
        np.zeros((n_faces + n_edges, 4)),  # PIECES: kind (0 face, 1 edge), feature, sigma, stretch
        np.zeros(n_vertices, np.int64),  # VSTAMP: within reach of the current tool
        np.zeros((n_faces, 2), np.int64),  # FSTAMP: SEEN, PIECE
        np.zeros((n_edges, 2), np.int64),  # ESTAMP: SEEN, PIECE
        np.zeros(n_vertices, np.int64),  # CAND_V
        np.zeros(n_faces, np.int64),  # CAND_F
        np.zeros(n_edges, np.int64),  # CAND_E
        np.zeros(n_faces, np.int64),  # CAND_P: faces with a point contact
        np.zeros(16, np.int64),  # COUNTER (in [0]; a cache line of its own when scratches are stacked)
        np.zeros((n_vertices, 3)),  # X_REF: the broad phase's reference state
        np.zeros(n_faces),  # F_RADIUS: bounding radius of each face there
        np.zeros(n_edges),  # E_HALF: half length of each edge there
        np.zeros((n_tools, 6)),  # T_CACHE: valid, tip there, margin, clearance
        np.zeros((n_tools, n_faces), np.int64),  # LIST_F
        np.zeros((n_tools, n_edges), np.int64),  # LIST_E
        np.zeros((n_tools, n_vertices), np.int64),  # LIST_V
        np.zeros((n_tools, 3), np.int64),  # LIST_N: counts
        np.zeros(n_faces),  # F_LONG: longest edge of each face at the reference state
        np.zeros(n_vertices),  # V_DIST2: squared distance of each listed vertex to the current shaft
    )


def tool_contact(
    topo: ContactTopology,
    tools: Tools,
    x: FloatArray,
    v: FloatArray,
    tip_m: FloatArray,
    tool_velocity: FloatArray,
) -> ToolContact:
    """Compiled twin of :func:`cavity_env.physics.contact.tool_contact` (same arguments and result)."""
    b, t = x.shape[0], tools.n_tools
    out_f, out_tf = np.zeros(x.shape), np.zeros((b, t, 3))
    out_tt, out_pen = np.zeros((b, t, 3)), np.zeros((b, t))
    tool_contact_batch(
        x,
        v,
        np.ascontiguousarray(tip_m),
        np.ascontiguousarray(tool_velocity),
        pack_topology(topo),
        pack_tools(tools),
        tools.law.as_array(),
        make_scratch(topo, tools.n_tools),
        out_f,
        out_tf,
        out_tt,
        out_pen,
    )
    dtype = np.result_type(x.dtype, np.float32)
    return ToolContact(*(a.astype(dtype, copy=False) for a in (out_f, out_tf, out_tt, out_pen)))


def plane_contact(planes: Planes, x: FloatArray, v: FloatArray) -> FloatArray:
    """Compiled twin of :func:`cavity_env.physics.contact.plane_contact`, (B, N, 3), N."""
    out = np.zeros(x.shape)
    plane_contact_batch(x, v, planes.point_m, planes.normal, planes.law.as_array(), out)
    return out.astype(np.result_type(x.dtype, np.float32), copy=False)
