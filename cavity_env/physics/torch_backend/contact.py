"""Tool and plane contact on torch tensors: the twin of :mod:`cavity_env.physics.contact`.

The same law (Hunt & Crossley normal force, regularised Coulomb friction), the same Voronoi-region
queries over every face, edge and vertex (with the line pieces of a parallel shaft and their seams)
and the same barycentric sharing (Bridson, Fedkiw & Anderson 2002), read from the reference's
arithmetic so float64 agrees to round-off. What differs is only how the contacts are gathered: the
reference picks the contacts with ``np.nonzero`` and scatters them one by one; here the law is
evaluated at every candidate and masked, which keeps the shapes static (no host sync on a GPU) and
the graph the same from step to step. Which candidates count is a set of comparisons: piecewise
constant, so autograd differentiates the force inside each contact configuration, as the smooth law
allows. Every division and square root of a value that can be zero is guarded on both sides of its
``torch.where``, so a candidate that does not count passes back a zero gradient, never ``nan``.
All contact arithmetic runs in float64 (as the reference's does); results come back in the state's
dtype.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from cavity_env.physics.contact import DEGENERATE_TOL, PARALLEL_TOL, ContactLaw
from cavity_env.physics.torch_backend.geometry import cross
from cavity_env.physics.torch_backend.model import TorchContact

Tensor = torch.Tensor
F64 = torch.float64


class TorchToolContact(NamedTuple):
    """The result of :func:`tool_contact` (fields as :class:`~cavity_env.physics.contact.ToolContact`)."""

    vertex_force: Tensor
    """(B, N, 3), N."""
    tool_force: Tensor
    """(B, T, 3), N: the net contact force on each tool."""
    tool_torque: Tensor
    """(B, T, 3), N m, about the tip centre."""
    penetration: Tensor
    """(B, T), m: the deepest penetration of each tool (0 without contact)."""


# ------------------------------------------------------------------------------------- safe arithmetic


def _dot(a: Tensor, b: Tensor) -> Tensor:
    """Dot product over the last axis, summed left to right as the reference does."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _div(a: Tensor, b: Tensor) -> Tensor:
    """a / b, and 0 (with zero gradients) where b == 0."""
    nz = b != 0
    return torch.where(nz, a / torch.where(nz, b, 1.0), 0.0)


def _sqrt(a: Tensor) -> Tensor:
    """sqrt(a) for a >= 0, with a zero gradient (not inf) at 0."""
    pos = a > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, a, 1.0)), 0.0)


def _unit(a: Tensor) -> Tensor:
    """a / |a| over the last axis, and 0 where |a| == 0."""
    return a * _div(torch.ones_like(a[..., 0]), _sqrt(_dot(a, a)))[..., None]


def _clip(a: Tensor, hi: Tensor) -> Tensor:
    """min(max(a, 0), hi)."""
    return torch.minimum(torch.clamp(a, min=0.0), hi)


def _sign_or(first: Tensor, second: Tensor) -> Tensor:
    """sign(first) where nonzero, else sign(second) where nonzero, else +1."""
    one = torch.ones_like(first)
    return torch.where(first != 0, torch.sign(first), torch.where(second != 0, torch.sign(second), one))


# -------------------------------------------------------------------------------------------- the law


def hunt_crossley(law: ContactLaw, delta: Tensor, rate: Tensor) -> Tensor:
    """Normal force ``max(0, k delta^e (1 + c delta_dot))``, N; 0 for delta <= 0."""
    d = torch.clamp(delta, min=0.0)
    return torch.clamp(law.stiffness * d**law.exponent * (1.0 + law.damping * rate), min=0.0)


def friction_force(law: ContactLaw, fn: Tensor, vt: Tensor) -> Tensor:
    """Regularised Coulomb friction ``-mu f_n v_t / sqrt(|v_t|^2 + v_eps^2)``, (..., 3), N."""
    scale = law.friction * fn / torch.sqrt(_dot(vt, vt) + law.slip_velocity**2)
    return -scale[..., None] * vt


# ------------------------------------------------------------------------------------------- queries


class _Op(NamedTuple):
    x: Tensor  # (B, N, 3)
    p0: Tensor  # (B, T, 1, 3)
    pf: Tensor  # (B, T, 1, 3)
    a: Tensor  # (1, T, 1, 3)
    length: Tensor  # (1, T, 1)
    r: Tensor  # (1, T, 1)
    normal: Tensor  # (B, F, 3)
    w: Tensor  # (B, F, 3, 3)
    wsq: Tensor  # (B, F, 3)
    capsule: Tensor  # (1, T, 1) bool

    def at(self, sigma: Tensor) -> Tensor:
        return self.p0 + sigma[..., None] * self.a


class _Found(NamedTuple):
    mask: Tensor  # (B, T, K) bool
    vid: Tensor  # (K, 3) int64
    lam: Tensor  # (B, T, K, 3)
    point: Tensor  # (B, T, K, 3)
    normal: Tensor  # (B, T, K, 3)
    delta: Tensor  # (B, T, K)
    stretch: Tensor  # (B, T, K)


def _face_frames(x: Tensor, c: TorchContact) -> tuple[Tensor, Tensor, Tensor]:
    f = c.faces
    x0, x1, x2 = x[:, f[:, 0]], x[:, f[:, 1]], x[:, f[:, 2]]
    normal = _unit(cross(x1 - x0, x2 - x0))
    xl, xh, xo = x[:, c.slot_lo], x[:, c.slot_hi], x[:, f]
    d, e = xo - xl, xh - xl
    w = d - _div(_dot(d, e), _dot(e, e))[..., None] * e
    return normal, w, _dot(w, w)


def _face_weights(op: _Op, c: TorchContact, q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    s = _dot(q[..., None, :] - op.x[:, c.slot_lo][:, None], op.w[:, None])
    beta = _div(torch.clamp(s, min=0.0), op.wsq[:, None])
    lam = beta * _div(torch.ones_like(beta[..., 0]), beta[..., 0] + beta[..., 1] + beta[..., 2])[..., None]
    xf = op.x[:, c.faces][:, None]
    point = lam[..., 0:1] * xf[..., 0, :] + lam[..., 1:2] * xf[..., 1, :] + lam[..., 2:3] * xf[..., 2, :]
    return s, lam, point


def _faces(op: _Op, c: TorchContact) -> tuple[_Found, _Found]:
    nb = op.normal[:, None]
    c0 = _dot(op.p0 - op.x[:, c.faces[:, 0]][:, None], nb)
    c1 = _dot(op.a, nb)
    cf = c0 + op.length * c1
    par = op.capsule & (torch.abs(c1) <= PARALLEL_TOL)
    pierce = op.capsule & ~par & (c0 * cf <= 0)
    through = op.length * c0 / torch.where(pierce, c0 - cf, 1.0)
    end = torch.where(torch.abs(c0) <= torch.abs(cf), torch.zeros_like(c0), op.length.expand_as(c0))
    sigma = _clip(torch.where(pierce, through, end), op.length)
    s, lam, point = _face_weights(op, c, op.at(sigma))
    normal = _sign_or(cf, c0)[..., None] * nb
    delta = op.r - torch.abs(c0 + sigma * c1)
    zero = torch.zeros_like(delta)
    points = _Found(~par & torch.all(s > 0, dim=-1) & (delta > 0), c.faces, lam, point, normal, delta, zero)

    xl, wb = op.x[:, c.slot_lo][:, None], op.w[:, None]
    s0, g = _dot(op.p0[..., None, :] - xl, wb), _dot(op.a[..., None, :], wb)
    root = -s0 / torch.where(g != 0, g, 1.0)
    inf = torch.full_like(root, torch.inf)
    lo = _clip(torch.amax(torch.where(g > 0, root, torch.zeros_like(root)), dim=-1), op.length)
    hi = _clip(torch.amin(torch.where(g < 0, root, inf), dim=-1), op.length)
    empty = torch.any((g == 0) & (s0 <= 0), dim=-1)
    stretch = torch.where(par & ~empty & (hi > lo), hi - lo, zero)
    middle = 0.5 * (lo + hi)
    s_m, lam_m, point_m = _face_weights(op, c, op.at(torch.where(stretch > 0, middle, zero)))
    delta_m = op.r - torch.abs(c0 + middle * c1)
    mask = (stretch > 0) & (delta_m > 0) & torch.all(s_m > 0, dim=-1)
    return points, _Found(mask, c.faces, lam_m, point_m, normal, delta_m, stretch)


def _edges(op: _Op, c: TorchContact, face_piece: Tensor) -> tuple[_Found, _Found]:
    ei, ej = c.edges[:, 0], c.edges[:, 1]
    xi, xj = op.x[:, ei][:, None], op.x[:, ej][:, None]
    e = xj - xi
    ee = _dot(e, e)
    rel = op.p0 - xi
    bb, cc, ff = _dot(op.a, e), _dot(op.a, rel), _dot(e, rel)
    denom = ee - bb * bb
    par = op.capsule & (denom <= PARALLEL_TOL**2 * ee) & (ee > 0)
    length = op.length
    # Closest pair between the shaft and the edge segment (Ericson 2005, 5.1.9, with a unit axis).
    sig = _clip((bb * ff - cc * ee) / torch.where(denom != 0, denom, 1.0), length)
    t = (bb * sig + ff) / torch.where(ee != 0, ee, 1.0)
    sig = torch.where(t < 0, _clip(-cc, length), sig)
    sig = torch.where(t > 1, _clip(bb - cc, length), sig)
    zero = torch.zeros_like(sig)
    sig = torch.where(op.capsule & ~par & (ee > 0), sig, zero)
    bb_par = torch.where(par, bb, 1.0)
    r_lo, r_hi = -ff / bb_par, (ee - ff) / bb_par
    e_lo = _clip(torch.where(bb > 0, r_lo, r_hi), length)
    e_hi = _clip(torch.where(bb > 0, r_hi, r_lo), length)
    stretch = torch.where(par & (e_hi > e_lo), e_hi - e_lo, zero)
    sig = torch.where(stretch > 0, 0.5 * (e_lo + e_hi), sig)

    fa, fb0, has_b = c.edge_face_a, c.edge_face_b, c.has_b
    q = op.at(sig)
    ai, aj = _dot(q - xi, xj - xi), _dot(q - xj, xi - xj)
    sa = _dot(q - xi, op.w[:, fa, c.edge_slot_a][:, None])
    sb = _dot(q - xi, op.w[:, fb0, c.edge_slot_b][:, None])
    wedge = (ai > 0) & (aj > 0) & (sa <= 0) & (~has_b | (sb <= 0))
    lam_j, lam_i = _div(ai, ai + aj), _div(aj, ai + aj)
    point = lam_i[..., None] * xi + lam_j[..., None] * xj
    dvec = q - point
    dist = _sqrt(_dot(dvec, dvec))
    nfb = torch.where(has_b[:, None], op.normal[:, fb0], torch.zeros_like(op.normal[:, fb0]))
    fallback = _unit(op.normal[:, fa] + nfb)[:, None]
    fallback = _sign_or(_dot(op.pf - point, fallback), _dot(op.p0 - point, fallback))[..., None] * fallback
    normal = _direction(dvec, dist, op.r, fallback)
    delta = op.r - dist
    touching = wedge & (delta > 0)
    lam = torch.stack([lam_i, lam_j, torch.zeros_like(lam_i)], dim=-1)
    vid = torch.stack([ei, ej, ei], dim=-1)
    seam = face_piece[..., fa] | (has_b & face_piece[..., fb0])
    points = _Found(touching & ~par & ~seam, vid, lam, point, normal, delta, zero)
    return points, _Found(touching & (stretch > 0), vid, lam, point, normal, delta, stretch)


def _direction(dvec: Tensor, dist: Tensor, r: Tensor, fallback: Tensor) -> Tensor:
    """``dvec / dist`` where ``dist > DEGENERATE_TOL * r``, else ``fallback``."""
    unit = dvec * _div(torch.ones_like(dist), dist)[..., None]
    return torch.where((dist > DEGENERATE_TOL * r)[..., None], unit, fallback)


def _vertices(op: _Op, c: TorchContact, face_piece: Tensor, edge_piece: Tensor) -> _Found:
    xv = op.x[:, None]
    sv = _clip(_dot(xv - op.p0, op.a), op.length)
    qv = op.at(sv)
    # The cone test reads the numbers the reference reads; the pads (the vertex itself) give 0, not > 0.
    x_nbr = (op.x[:, c.nbr] - op.x[:, :, None])[:, None]  # (B, 1, N, D, 3)
    out = _dot((qv - xv)[..., None, :], x_nbr) > 0
    cone = ~torch.any(out & c.nbr_valid, dim=-1)
    seam = torch.any(face_piece[..., c.vface] & c.vface_valid, dim=-1)
    seam |= torch.any(edge_piece[..., c.nbr_edge] & c.nbr_valid, dim=-1)
    dvec = qv - xv
    dist = _sqrt(_dot(dvec, dvec))
    nf = op.normal[:, c.vface]
    fallback = _unit(torch.where(c.vface_valid[..., None], nf, torch.zeros_like(nf)).sum(dim=-2))[:, None]
    fallback = _sign_or(_dot(op.pf - xv, fallback), _dot(op.p0 - xv, fallback))[..., None] * fallback
    delta = op.r - dist
    lam = torch.zeros((*dist.shape, 3), dtype=F64, device=dist.device)
    lam[..., 0] = 1.0
    n = c.nbr.shape[0]
    vid = torch.arange(n, device=dist.device)[:, None].expand(n, 3)
    point = xv.expand_as(qv)
    zero = torch.zeros_like(delta)
    mask = cone & ~seam & (delta > 0)
    return _Found(mask, vid, lam, point, _direction(dvec, dist, op.r, fallback), delta, zero)


def tool_contact(c: TorchContact, x: Tensor, v: Tensor, tips: Tensor, tool_v: Tensor) -> TorchToolContact:
    """Contact between the surface and every tool (conventions of :mod:`cavity_env.physics.contact`).

    ``x``, ``v``: (B, N, 3), m and m/s. ``tips``: tip centres (B, T, 3), m; ``tool_v``: (B, T, 3), m/s.
    """
    assert c.tools is not None and c.radius is not None and c.length is not None and c.axis is not None
    b, n = x.shape[0], c.nbr.shape[0]
    n_tools = c.tools.n_tools
    for name, arr, shape in (
        ("x", x, (b, n, 3)),
        ("v", v, (b, n, 3)),
        ("tips", tips, (b, n_tools, 3)),
        ("tool_v", tool_v, (b, n_tools, 3)),
    ):
        if tuple(arr.shape) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {tuple(arr.shape)}")
    xs, p0 = x.to(F64), tips.to(F64)[:, :, None]
    a, length = c.axis[None, :, None], c.length[None, :, None]
    op = _Op(
        xs,
        p0,
        p0 + length[..., None] * a,
        a,
        length,
        c.radius[None, :, None],
        *_face_frames(xs, c),
        length > 0,
    )
    face_points, face_pieces = _faces(op, c)
    edge_points, edge_pieces = _edges(op, c, face_pieces.mask)
    face_points = face_points._replace(
        mask=face_points.mask & ~torch.any(edge_pieces.mask[..., c.face_edges], dim=-1)
    )
    vertex_points = _vertices(op, c, face_pieces.mask, edge_pieces.mask)
    total = torch.where(face_pieces.mask, face_pieces.stretch, 0.0).sum(-1) + torch.where(
        edge_pieces.mask, edge_pieces.stretch, 0.0
    ).sum(-1)
    one = torch.ones((), dtype=F64, device=x.device)
    found = (face_points, face_pieces, edge_points, edge_pieces, vertex_points)
    weights = (
        one,
        _div(face_pieces.stretch, total[..., None]),
        one,
        _div(edge_pieces.stretch, total[..., None]),
        one,
    )
    vs64, tv64 = v.to(F64), tool_v.to(F64)
    law = c.tools.law
    vertex_force = torch.zeros_like(xs)
    tool_force = torch.zeros((b, n_tools, 3), dtype=F64, device=x.device)
    tool_torque = torch.zeros_like(tool_force)
    penetration = torch.zeros((b, n_tools), dtype=F64, device=x.device)
    for f, weight in zip(found, weights, strict=True):
        vs = sum(f.lam[..., j : j + 1] * vs64[:, f.vid[:, j]][:, None] for j in range(3))
        v_rel = vs - tv64[:, :, None]
        rate = _dot(f.normal, v_rel)
        fn = hunt_crossley(law, f.delta, rate)  # Hunt & Crossley normal force
        ft = friction_force(law, fn, v_rel - rate[..., None] * f.normal)  # regularised Coulomb friction
        force = torch.where(f.mask[..., None], weight[..., None] * (ft - fn[..., None] * f.normal), 0.0)
        for j in range(3):  # barycentric sharing (Bridson, Fedkiw & Anderson 2002)
            vertex_force = vertex_force.index_add(1, f.vid[:, j], (f.lam[..., j : j + 1] * force).sum(1))
        tool_force = tool_force - force.sum(2)
        tool_torque = tool_torque - cross(f.point - p0, force).sum(2)
        penetration = torch.maximum(penetration, torch.where(f.mask, f.delta, 0.0).amax(-1))
    out = x.dtype
    return TorchToolContact(
        vertex_force.to(out), tool_force.to(out), tool_torque.to(out), penetration.to(out)
    )


def plane_contact(c: TorchContact, x: Tensor, v: Tensor) -> Tensor:
    """Vertex-plane contact forces, (B, N, 3), N, with ``delta = -(x - point) . normal`` per vertex."""
    assert c.planes is not None and c.plane_point is not None and c.plane_normal is not None
    xs, vs = x.to(F64)[:, None], v.to(F64)[:, None]
    point, normal = c.plane_point[None, :, None], c.plane_normal[None, :, None]
    delta = -_dot(xs - point, normal)
    rate = -_dot(vs, normal)
    fn = torch.where(delta > 0, hunt_crossley(c.planes.law, delta, rate), 0.0)
    vt = vs - _dot(vs, normal)[..., None] * normal
    force = fn[..., None] * normal + friction_force(c.planes.law, fn, vt)
    out = force[:, 0]
    for p in range(1, force.shape[1]):  # planes in order, as the reference adds them
        out = out + force[:, p]
    return out.to(x.dtype)
