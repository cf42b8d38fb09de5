"""Contact of the cavity surface with rigid tools and static half-space planes: the NumPy reference.

What it owns: the static descriptions (:class:`ContactLaw`, :class:`Tools`, :class:`Planes`,
:class:`ContactTopology`), the contact law (Hunt & Crossley 1975 normal force, regularised Coulomb
friction), the tool-surface query with barycentric force sharing (Bridson, Fedkiw & Anderson 2002), the
vertex-plane query, and the contact's effective stiffness for the stable-step estimate. Pure functions of
arrays; the compiled twin :mod:`cavity_env.physics.kernels._contact` repeats the same arithmetic and must
agree to round-off. All contact arithmetic runs in float64 whatever the state dtype (the region tests
below are signs of small differences; float32 would widen their ambiguous slivers ~1e9 times); results
come back in the state's dtype.

Conventions (SI units throughout)
---------------------------------
- A tool is a rigid capsule: the segment from its tip centre ``p`` to ``p + length_m * axis`` swept by a
  ball of ``radius_m``; a sphere probe has ``length_m = 0``. Tools translate and never rotate.
- The contact normal ``n`` points from the surface point ``s`` to the tool-axis point ``q``; penetration
  ``delta = radius_m - |q - s|`` (> 0 is contact) and its rate ``delta_dot = n . (v_s - v_tool)``. The
  surface is pushed along ``-n`` (away from the tool), the tool gets minus the same force, applied at
  ``s`` for both (so force and moment balance exactly).
- Normal force (Hunt & Crossley): ``f_n = max(0, k delta^e (1 + c delta_dot))``, never pulling. With
  ``c = 0`` it is ``-grad`` of ``E = k delta^(e + 1) / (e + 1)``. Friction (regularised Coulomb):
  ``f_t = -mu f_n v_t / sqrt(|v_t|^2 + v_eps^2)``, ``v_t`` the sliding velocity of the surface point
  relative to the tool (or the plane). It is bounded by ``mu f_n`` and smooth, and so it cannot hold a
  point at rest: under a steady tangential load ``F < mu f_n`` the point creeps at
  ``v = v_eps F / sqrt((mu f_n)^2 - F^2)`` (about ``v_eps F / (mu f_n)`` for small loads).

Which contacts count (no double counting)
-----------------------------------------
Contacts are the local minima of the distance between the tool's axis and the surface. Each surface
feature - face interior, edge, vertex - is a candidate exactly once (edges from the unique edge list,
not once per adjacent face), at the closest pair between the axis and that feature, and it counts only
when the axis point ``q`` lies in the feature's Voronoi region: the open prism over the face
(``s_k > 0`` for its three edges, ``s_k`` the in-plane distance-like side value of :func:`_side`), the
closed wedge of an edge (``s <= 0`` for both adjacent faces and ``0 < t < 1`` along it) or the closed
cone of a vertex (``(q - x_v) . (x_u - x_v) <= 0`` for every neighbour ``u``). The prism, wedge and cone
tests read the same numbers computed by the same arithmetic (a face's prism and its edge's wedge, an
edge's ends and its vertices' cones), so at a boundary between a feature and its sub-feature exactly one
passes: over a flat patch a sphere gets one contact, the law's force once, over a face, an edge or a
vertex alike. Two faces read different numbers for their shared edge; on a flat patch both can pass
only within round-off (~1e-16 edge lengths) of it. Over a concave crease two face prisms truly overlap
and both faces push (both are local minima, as in a V-groove); over a convex ridge the edge's wedge
takes over between the faces. For a shaft each feature tests its own closest point, so the same holds
up to the round-off of those points.

Degenerate cases
----------------
- Shaft parallel to a face (``|axis . n_face| <= PARALLEL_TOL``) or to an edge (sine of the angle
  ``<= PARALLEL_TOL``): the local minima form a line, not points. Each face (edge) contributes a *piece*
  at the middle of the stretch of shaft over its prism (wedge), weighted by the stretch length over the
  tool's total length of pieces in contact, so a shaft lying flat on a patch gets the law's force once,
  acting at the middle of the line contact. Edges and vertices bordering a piece in contact (and faces
  bordering an edge piece) are the seams of that line contact and do not count again. The law is per
  contact, not per unit length: a shaft lying flat pushes as hard as its tip pressed to the same depth.
  As a shaft tilts through parallel, the force's magnitude is continuous but its point jumps between the
  lower end and the middle (a point law on a line contact cannot do better); all line pieces of one
  tool share one law's worth, so two separate line contacts of a shaft split it.
- Axis crossing a face (distance 0 or the segment piercing the plane inside the face): the normal is
  the face normal, on the side of the shaft's far end (the side the tool came from), else of the tip,
  else the outward side; a sphere centre exactly on a face is taken on the outward side. A tool that
  passes entirely through the surface ends up on the other side: the surface is a two-sided membrane.
- Edge or vertex contact at a distance ``<= DEGENERATE_TOL * radius``: the normal is the (normalised)
  sum of the adjacent faces' normals, on the side chosen as above; zero force where no normal exists.

The reference evaluates every tool-feature pair; the kernel adds a conservative broad phase (vertices
within radius + longest edge of the shaft) that never changes a result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cavity_env.arrays import FloatArray, IntArray

PARALLEL_TOL = 1e-6
"""Angle (rad) below which a shaft counts as parallel to a face or an edge (a line contact).

Within it the point-contact answer (the lower end of the shaft) and the line-contact answer differ in
penetration by at most ``PARALLEL_TOL * length``, 5e-8 m for a 5 cm shaft."""

DEGENERATE_TOL = 1e-9
"""Edge or vertex contacts closer than ``DEGENERATE_TOL * radius`` take the faces' normal (the
direction of ``q - s`` is round-off there)."""


@dataclass(frozen=True)
class ContactLaw:
    """Constants of the penalty contact law (Hunt & Crossley normal force, regularised Coulomb friction)."""

    stiffness: float
    """k in ``f_n = k delta^e (1 + c delta_dot)``, N / m^e."""
    exponent: float = 1.5
    """e >= 1; e > 1 makes the force and its derivative continuous at delta = 0."""
    damping: float = 0.0
    """c, s/m: the force grows by a factor ``1 + c delta_dot`` while penetrating."""
    friction: float = 0.0
    """Coulomb coefficient mu >= 0."""
    slip_velocity: float = 1e-3
    """v_eps > 0, m/s: regularisation of the friction's direction (see the module's creep formula)."""

    def __post_init__(self) -> None:
        checks = {
            "stiffness": self.stiffness > 0,
            "exponent": self.exponent >= 1,
            "damping": self.damping >= 0,
            "friction": self.friction >= 0,
            "slip_velocity": self.slip_velocity > 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (ok and math.isfinite(value)):
                raise ValueError(f"ContactLaw.{name} = {value!r} is out of range")

    def as_array(self) -> NDArray[np.float64]:
        """``[k, e, c, mu, v_eps]``, (5,), float64: the layout the kernel reads."""
        return np.array(
            [self.stiffness, self.exponent, self.damping, self.friction, self.slip_velocity], np.float64
        )


def _frozen(a: ArrayLike, dtype: Any) -> NDArray[Any]:
    out = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Tools:
    """Static description of T rigid capsule tools sharing one contact law."""

    radius_m: FloatArray
    """Ball radius of each tool, (T,), float64, m, > 0."""
    length_m: FloatArray
    """Shaft length from the tip centre along ``axis``, (T,), float64, m, >= 0 (0: a sphere)."""
    axis: FloatArray
    """Unit shaft direction from the tip, (T, 3), float64 (normalised on construction)."""
    law: ContactLaw

    def __post_init__(self) -> None:
        r = np.atleast_1d(np.asarray(self.radius_m, np.float64))
        t = r.shape[0]
        length = np.broadcast_to(np.asarray(self.length_m, np.float64), (t,))
        axis = np.broadcast_to(np.asarray(self.axis, np.float64), (t, 3))
        norm = np.linalg.norm(axis, axis=1)
        if r.ndim != 1 or not np.all(np.isfinite(r) & (r > 0)):
            raise ValueError(f"Tools.radius_m must be finite and > 0, got {r}")
        if not np.all(np.isfinite(length) & (length >= 0)):
            raise ValueError(f"Tools.length_m must be finite and >= 0, got {length}")
        if not np.all(np.isfinite(norm) & (norm > 0)):
            raise ValueError(f"Tools.axis must be finite non-zero vectors, got {axis}")
        object.__setattr__(self, "radius_m", _frozen(r, np.float64))
        object.__setattr__(self, "length_m", _frozen(length, np.float64))
        object.__setattr__(self, "axis", _frozen(axis / norm[:, None], np.float64))

    @classmethod
    def spheres(cls, radius_m: ArrayLike, law: ContactLaw) -> Tools:
        """Sphere-tipped probes: capsules of zero shaft length."""
        r = np.atleast_1d(np.asarray(radius_m, np.float64))
        return cls(r, np.zeros_like(r), np.tile([0.0, 0.0, 1.0], (r.shape[0], 1)), law)

    @property
    def n_tools(self) -> int:
        """Number of tools T."""
        return int(self.radius_m.shape[0])


@dataclass(frozen=True, eq=False)
class Planes:
    """Static half-space colliders: every vertex below a plane is pushed out along its normal."""

    point_m: FloatArray
    """A point on each plane, (P, 3), float64, m."""
    normal: FloatArray
    """Outward unit normal of each plane (towards the free side), (P, 3), float64 (normalised here)."""
    law: ContactLaw

    def __post_init__(self) -> None:
        point = np.atleast_2d(np.asarray(self.point_m, np.float64))
        normal = np.broadcast_to(np.asarray(self.normal, np.float64), point.shape)
        norm = np.linalg.norm(normal, axis=1)
        if point.shape[1:] != (3,) or not np.all(np.isfinite(point)):
            raise ValueError(f"Planes.point_m must be finite (P, 3), got {point.shape}")
        if not np.all(np.isfinite(norm) & (norm > 0)):
            raise ValueError("Planes.normal must be finite non-zero vectors")
        object.__setattr__(self, "point_m", _frozen(point, np.float64))
        object.__setattr__(self, "normal", _frozen(normal / norm[:, None], np.float64))


@dataclass(frozen=True, eq=False)
class ContactTopology:
    """Feature adjacency of a triangle surface, as the contact queries read it; all read-only, int64.

    Slot ``k`` of face ``f`` is its edge opposite vertex ``faces[f, k]``; its ends are ``slot_lo[f, k]``
    < ``slot_hi[f, k]``. CSR lists run ``ptr[v]:ptr[v + 1]``.
    """

    faces: IntArray
    """Triangles, (F, 3), outward counter-clockwise."""
    slot_lo: IntArray
    """Lower vertex index of each face slot's edge, (F, 3)."""
    slot_hi: IntArray
    """Higher vertex index of each face slot's edge, (F, 3)."""
    face_edges: IntArray
    """Edge index of each face slot, (F, 3)."""
    edges: IntArray
    """Unique edges, (E, 2), i < j."""
    edge_faces: IntArray
    """The one or two faces of each edge, (E, 2); -1 where the edge is on an open boundary."""
    edge_slots: IntArray
    """The edge's slot in each of those faces, (E, 2); -1 with a missing face."""
    vertex_edges_ptr: IntArray
    """CSR offsets into ``vertex_edges``, (N + 1,)."""
    vertex_edges: IntArray
    """Edges incident to each vertex, (2E,)."""
    vertex_nbrs: IntArray
    """The other end of each entry of ``vertex_edges``, (2E,)."""
    vertex_faces_ptr: IntArray
    """CSR offsets into ``vertex_faces``, (N + 1,)."""
    vertex_faces: IntArray
    """Faces incident to each vertex, (3F,)."""

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return int(self.vertex_edges_ptr.shape[0] - 1)


def contact_topology(faces: ArrayLike, n_vertices: int) -> ContactTopology:
    """Feature adjacency of a manifold triangle surface ``faces`` (F, 3) over ``n_vertices`` vertices."""
    f = np.asarray(faces, np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or f.size == 0 or f.min() < 0 or f.max() >= n_vertices:
        raise ValueError(f"faces must be (F, 3) indices below {n_vertices}, got shape {f.shape}")
    a, b = f[:, [1, 2, 0]], f[:, [2, 0, 1]]  # slot k: the edge opposite vertex k
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = (lo * n_vertices + hi).ravel()
    uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    if counts.max() > 2:
        raise ValueError("contact needs a manifold surface: an edge has more than two faces")
    if np.unique(f).shape[0] != n_vertices:
        raise ValueError("contact needs every vertex on a face")
    n_edges = uniq.shape[0]
    edges = np.stack([uniq // n_vertices, uniq % n_vertices], axis=1)
    edge_faces = np.full((n_edges, 2), -1, np.int64)
    edge_slots = np.full((n_edges, 2), -1, np.int64)
    for flat in np.argsort(inverse, kind="stable"):  # in face order: column 0 gets the lower face
        e = inverse[flat]
        col = 0 if edge_faces[e, 0] < 0 else 1
        edge_faces[e, col], edge_slots[e, col] = flat // 3, flat % 3
    ends = np.concatenate([edges[:, 0], edges[:, 1]])
    others = np.concatenate([edges[:, 1], edges[:, 0]])
    order = np.argsort(ends, kind="stable")
    f_order = np.argsort(f.ravel(), kind="stable")
    return ContactTopology(
        faces=_frozen(f, np.int64),
        slot_lo=_frozen(lo, np.int64),
        slot_hi=_frozen(hi, np.int64),
        face_edges=_frozen(inverse.reshape(-1, 3), np.int64),
        edges=_frozen(edges, np.int64),
        edge_faces=_frozen(edge_faces, np.int64),
        edge_slots=_frozen(edge_slots, np.int64),
        vertex_edges_ptr=_frozen(np.searchsorted(ends[order], np.arange(n_vertices + 1)), np.int64),
        vertex_edges=_frozen(np.concatenate([np.arange(n_edges)] * 2)[order], np.int64),
        vertex_nbrs=_frozen(others[order], np.int64),
        vertex_faces_ptr=_frozen(np.searchsorted(f.ravel()[f_order], np.arange(n_vertices + 1)), np.int64),
        vertex_faces=_frozen(f_order // 3, np.int64),
    )


# ----------------------------------------------------------------------------------------- contact law


def hunt_crossley(law: ContactLaw, penetration_m: ArrayLike, rate_m_s: ArrayLike) -> FloatArray:
    """Normal force ``max(0, k delta^e (1 + c delta_dot))`` (Hunt & Crossley 1975), N; 0 for delta <= 0."""
    d = np.maximum(np.asarray(penetration_m, np.float64), 0.0)
    f = law.stiffness * d**law.exponent * (1.0 + law.damping * np.asarray(rate_m_s, np.float64))
    return np.maximum(f, 0.0)


def friction_force(law: ContactLaw, normal_force: ArrayLike, slip_velocity: ArrayLike) -> FloatArray:
    """Regularised Coulomb friction ``-mu f_n v_t / sqrt(|v_t|^2 + v_eps^2)``, (..., 3), N.

    ``slip_velocity`` (..., 3) m/s is the tangential velocity of the surface point relative to the body
    it slides on; ``normal_force`` (...) N.
    """
    vt = np.asarray(slip_velocity, np.float64)
    scale = law.friction * np.asarray(normal_force, np.float64) / np.sqrt(_dot(vt, vt) + law.slip_velocity**2)
    return -scale[..., None] * vt


def contact_stiffness(law: ContactLaw, penetration_m: ArrayLike) -> FloatArray:
    """Effective linear stiffness ``d f_n / d delta = e k delta^(e - 1)`` at rest (delta_dot = 0), N/m.

    For the stable-step estimate a contact is one more spring: evaluate this at the deepest penetration
    the scene allows and add it to the stiffness of the lightest vertex that can take a whole contact
    (``omega^2 <= (k_springs + k_eff) / m``). It is 0 at delta = 0 for e > 1 and k for e = 1.
    """
    d = np.maximum(np.asarray(penetration_m, np.float64), 0.0)
    return law.exponent * law.stiffness * d ** (law.exponent - 1.0)


def contact_damping(law: ContactLaw, penetration_m: ArrayLike) -> FloatArray:
    """Effective damping coefficient ``d f_n / d delta_dot = c k delta^e``, N s/m, for the same estimate."""
    d = np.maximum(np.asarray(penetration_m, np.float64), 0.0)
    return law.damping * law.stiffness * d**law.exponent


# ----------------------------------------------------------------------------------------- geometry


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """Dot product over the last axis, summed left to right as the kernel does."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product over the last axis (component by component: cheaper than ``np.cross`` on batches)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _div(a: FloatArray, b: FloatArray) -> FloatArray:
    """a / b, and 0 where b == 0."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    return np.divide(a, b, out=np.zeros(a.shape), where=b != 0)


def _unit(a: FloatArray) -> FloatArray:
    """a / |a| over the last axis, and 0 where |a| == 0."""
    return a * _div(np.ones(a.shape[:-1]), np.sqrt(_dot(a, a)))[..., None]


def _side(q: FloatArray, x_lo: FloatArray, w: FloatArray) -> FloatArray:
    """Side value ``(q - x_lo) . w`` of an edge: > 0 on the face's side of its in-plane edge normal ``w``.

    The face prism, the edge wedge and the barycentric weights all read this one expression.
    """
    return _dot(q - x_lo, w)


def _face_frames(x: FloatArray, topo: ContactTopology) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Unit normals (B, F, 3), in-plane edge normals ``w`` (B, F, 3 slots, 3) and ``|w|^2`` (B, F, 3).

    ``w`` of a slot is the part of (opposite vertex - x_lo) perpendicular to the edge, so the side value
    of the opposite vertex is ``|w|^2`` and ``side / |w|^2`` is that vertex's barycentric weight.
    """
    f = topo.faces
    x0, x1, x2 = x[:, f[:, 0]], x[:, f[:, 1]], x[:, f[:, 2]]
    normal = _unit(cross(x1 - x0, x2 - x0))
    xl, xh, xo = x[:, topo.slot_lo], x[:, topo.slot_hi], x[:, f]
    d, e = xo - xl, xh - xl
    w = d - _div(_dot(d, e), _dot(e, e))[..., None] * e
    return normal, w, _dot(w, w)


def _direction_or(dvec: FloatArray, dist: FloatArray, r: FloatArray, fallback: FloatArray) -> FloatArray:
    """``dvec / dist`` where ``dist > DEGENERATE_TOL * r``, else ``fallback``."""
    unit = dvec * _div(np.ones(dist.shape), dist)[..., None]
    return np.where((dist > DEGENERATE_TOL * r)[..., None], unit, fallback)


def _side_sign(pf: FloatArray, p0: FloatArray, s: FloatArray, n: FloatArray) -> FloatArray:
    """+-1: the side of ``n`` the shaft's far end lies on, else the tip's, else +1."""
    far, tip = _dot(pf - s, n), _dot(p0 - s, n)
    return np.where(far != 0, np.sign(far), np.where(tip != 0, np.sign(tip), 1.0))


@dataclass(frozen=True)
class ToolContact:
    """Result of :func:`tool_contact`."""

    vertex_force: FloatArray
    """Contact force on each surface vertex, (B, N, 3), N."""
    tool_force: FloatArray
    """Net contact force on each tool, (B, T, 3), N (minus the sum of ``vertex_force``)."""
    tool_torque: FloatArray
    """Contact torque on each tool about its tip centre, (B, T, 3), N m."""
    penetration: FloatArray
    """Deepest penetration of each tool over its contacts, (B, T), m; 0 without contact."""


class _Operands(NamedTuple):
    """The query's arrays, broadcast as (B, T, K, ...) with K the feature axis; float64."""

    x: FloatArray  # surface positions (B, N, 3)
    p0: FloatArray  # tip centres (B, T, 1, 3)
    pf: FloatArray  # far ends of the shafts (B, T, 1, 3)
    a: FloatArray  # unit axes (1, T, 1, 3)
    length: FloatArray  # shaft lengths (1, T, 1)
    r: FloatArray  # radii (1, T, 1)
    normal: FloatArray  # unit face normals (B, F, 3)
    w: FloatArray  # in-plane edge normals of the face slots (B, F, 3, 3)
    wsq: FloatArray  # their squared lengths (B, F, 3)

    @property
    def capsule(self) -> NDArray[np.bool_]:
        """Tools with a shaft, (1, T, 1)."""
        return self.length > 0

    def at(self, sigma: FloatArray) -> FloatArray:
        """Points ``p0 + sigma a`` of the shafts, (..., 3)."""
        return self.p0 + sigma[..., None] * self.a


@dataclass
class _Found:
    """Candidate contacts of one feature kind, (B, T, K) each; ``mask`` says which count."""

    mask: NDArray[np.bool_]
    vid: IntArray  # (K, 3) vertices sharing the force
    lam: FloatArray  # (B, T, K, 3) their barycentric weights
    point: FloatArray  # (B, T, K, 3) surface point, m
    normal: FloatArray  # (B, T, K, 3) from the surface to the axis
    delta: FloatArray  # penetration, m
    stretch: FloatArray  # length of a line piece, m (0 for point contacts)


def _face_weights(op: _Operands, topo: ContactTopology, q: FloatArray) -> tuple[FloatArray, ...]:
    """Side values (B, T, F, 3), barycentric weights (B, T, F, 3) and surface points (B, T, F, 3) of the
    axis points ``q`` (B, T, F, 3) over each face."""
    s = _side(q[..., None, :], op.x[:, topo.slot_lo][:, None], op.w[:, None])
    beta = _div(np.maximum(s, 0.0), op.wsq[:, None])
    lam = beta * _div(np.ones(beta.shape[:-1]), beta[..., 0] + beta[..., 1] + beta[..., 2])[..., None]
    xf = op.x[:, topo.faces][:, None]
    point = lam[..., 0:1] * xf[..., 0, :] + lam[..., 1:2] * xf[..., 1, :] + lam[..., 2:3] * xf[..., 2, :]
    return s, lam, point


def _faces(op: _Operands, topo: ContactTopology) -> tuple[_Found, _Found]:
    """Face-interior contacts: point contacts and line pieces (shaft parallel to the face)."""
    nb = op.normal[:, None]
    # The plane distance along the shaft is |c0 + sigma c1|.
    c0 = _dot(op.p0 - op.x[:, topo.faces[:, 0]][:, None], nb)
    c1 = _dot(op.a, nb)
    cf = c0 + op.length * c1
    par = op.capsule & (np.abs(c1) <= PARALLEL_TOL)
    pierce = op.capsule & ~par & (c0 * cf <= 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = np.where(
            pierce, op.length * c0 / (c0 - cf), np.where(np.abs(c0) <= np.abs(cf), 0.0, op.length)
        )
    sigma = np.minimum(np.maximum(sigma, 0.0), op.length)
    s, lam, point = _face_weights(op, topo, op.at(sigma))
    side = np.where(cf != 0, np.sign(cf), np.where(c0 != 0, np.sign(c0), 1.0))
    normal = side[..., None] * nb
    delta = op.r - np.abs(c0 + sigma * c1)
    points = _Found(
        ~par & np.all(s > 0, axis=-1) & (delta > 0), topo.faces, lam, point, normal, delta, 0 * delta
    )

    # Pieces: the stretch of shaft over the open prism, s0_k + sigma g_k > 0 for each slot.
    xl, wb = op.x[:, topo.slot_lo][:, None], op.w[:, None]
    s0, g = _side(op.p0[..., None, :], xl, wb), _dot(op.a[..., None, :], wb)
    root = -s0 / np.where(g != 0, g, 1.0)
    lo = np.minimum(np.maximum(np.max(np.where(g > 0, root, 0.0), axis=-1), 0.0), op.length)
    hi = np.minimum(np.maximum(np.min(np.where(g < 0, root, np.inf), axis=-1), 0.0), op.length)
    empty = np.any((g == 0) & (s0 <= 0), axis=-1)
    stretch = np.where(par & ~empty & (hi > lo), hi - lo, 0.0)
    middle = 0.5 * (lo + hi)
    s_m, lam_m, point_m = _face_weights(op, topo, op.at(np.where(stretch > 0, middle, 0.0)))
    delta_m = op.r - np.abs(c0 + middle * c1)
    mask = (stretch > 0) & (delta_m > 0) & np.all(s_m > 0, axis=-1)
    return points, _Found(mask, topo.faces, lam_m, point_m, normal, delta_m, stretch)


def _edges(op: _Operands, topo: ContactTopology, face_piece: NDArray[np.bool_]) -> tuple[_Found, _Found]:
    """Edge contacts: point contacts off the seams of face pieces, and line pieces (shaft parallel)."""
    ei, ej = topo.edges[:, 0], topo.edges[:, 1]
    xi, xj = op.x[:, ei][:, None], op.x[:, ej][:, None]  # (B, 1, E, 3)
    e = xj - xi
    ee = _dot(e, e)
    rel = op.p0 - xi
    bb, cc, ff = _dot(op.a, e), _dot(op.a, rel), _dot(e, rel)
    denom = ee - bb * bb
    par = op.capsule & (denom <= PARALLEL_TOL**2 * ee) & (ee > 0)
    length = op.length
    # Closest pair between the shaft and the edge segment (Ericson 2005, 5.1.9, with a unit axis).
    with np.errstate(invalid="ignore", divide="ignore"):
        sig = np.minimum(np.maximum((bb * ff - cc * ee) / denom, 0.0), length)
        t = (bb * sig + ff) / ee
        sig = np.where(t < 0, np.minimum(np.maximum(-cc, 0.0), length), sig)
        sig = np.where(t > 1, np.minimum(np.maximum(bb - cc, 0.0), length), sig)
        sig = np.where(op.capsule & ~par & (ee > 0), sig, 0.0)
    # Pieces: the stretch with 0 < ff + sigma bb < ee (|bb| ~ |e| > 0 when parallel).
    bb_par = np.where(par, bb, 1.0)
    r_lo, r_hi = -ff / bb_par, (ee - ff) / bb_par
    e_lo = np.minimum(np.maximum(np.where(bb > 0, r_lo, r_hi), 0.0), length)
    e_hi = np.minimum(np.maximum(np.where(bb > 0, r_hi, r_lo), 0.0), length)
    stretch = np.where(par & (e_hi > e_lo), e_hi - e_lo, 0.0)
    sig = np.where(stretch > 0, 0.5 * (e_lo + e_hi), sig)

    fa, fb = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    has_b = fb >= 0
    fb0, kb0 = np.where(has_b, fb, 0), np.where(has_b, topo.edge_slots[:, 1], 0)
    q = op.at(sig)
    ai, aj = _dot(q - xi, xj - xi), _dot(q - xj, xi - xj)
    sa = _side(q, xi, op.w[:, fa, topo.edge_slots[:, 0]][:, None])
    sb = _side(q, xi, op.w[:, fb0, kb0][:, None])
    wedge = (ai > 0) & (aj > 0) & (sa <= 0) & (~has_b | (sb <= 0))
    lam_j, lam_i = _div(ai, ai + aj), _div(aj, ai + aj)
    point = lam_i[..., None] * xi + lam_j[..., None] * xj
    dvec = q - point
    dist = np.sqrt(_dot(dvec, dvec))
    fallback = _unit(op.normal[:, fa] + np.where(has_b[:, None], op.normal[:, fb0], 0.0))[:, None]
    fallback = _side_sign(op.pf, op.p0, point, fallback)[..., None] * fallback
    normal = _direction_or(dvec, dist, op.r, fallback)
    delta = op.r - dist
    touching = wedge & (delta > 0)
    lam = np.stack([lam_i, lam_j, np.zeros_like(lam_i)], axis=-1)
    vid = np.stack([ei, ej, ei], axis=-1)
    seam = face_piece[..., fa] | (has_b & face_piece[..., fb0])
    points = _Found(touching & ~par & ~seam, vid, lam, point, normal, delta, 0 * delta)
    return points, _Found(touching & (stretch > 0), vid, lam, point, normal, delta, stretch)


def _vertices(
    op: _Operands, topo: ContactTopology, face_piece: NDArray[np.bool_], edge_piece: NDArray[np.bool_]
) -> _Found:
    """Vertex contacts: the shaft's closest point to each vertex, inside the vertex's cone, off seams."""
    xv = op.x[:, None]  # (B, 1, N, 3)
    sv = np.minimum(np.maximum(_dot(xv - op.p0, op.a), 0.0), op.length)
    qv = op.at(sv)
    ptr, nbr, fptr = topo.vertex_edges_ptr, topo.vertex_nbrs, topo.vertex_faces_ptr
    owner = np.repeat(np.arange(topo.n_vertices), np.diff(ptr))
    x_own = op.x[:, owner][:, None]
    out = _dot(qv[:, :, owner] - x_own, op.x[:, nbr][:, None] - x_own) > 0
    cone = np.bitwise_or.reduceat(out.astype(np.int8), ptr[:-1], axis=-1) == 0
    seam = np.bitwise_or.reduceat(face_piece[..., topo.vertex_faces].astype(np.int8), fptr[:-1], axis=-1)
    seam |= np.bitwise_or.reduceat(edge_piece[..., topo.vertex_edges].astype(np.int8), ptr[:-1], axis=-1)
    dvec = qv - xv
    dist = np.sqrt(_dot(dvec, dvec))
    fallback = _unit(np.add.reduceat(op.normal[:, topo.vertex_faces], fptr[:-1], axis=1))[:, None]
    fallback = _side_sign(op.pf, op.p0, xv, fallback)[..., None] * fallback
    delta = op.r - dist
    lam = np.zeros((*dist.shape, 3))
    lam[..., 0] = 1.0
    vid = np.repeat(np.arange(topo.n_vertices)[:, None], 3, axis=1)
    point = np.broadcast_to(xv, qv.shape)
    return _Found(
        cone & (seam == 0) & (delta > 0),
        vid,
        lam,
        point,
        _direction_or(dvec, dist, op.r, fallback),
        delta,
        0 * delta,
    )


def _check_tool_args(
    topo: ContactTopology,
    tools: Tools,
    x: FloatArray,
    v: FloatArray,
    tip_m: FloatArray,
    tool_velocity: FloatArray,
) -> None:
    b, n = x.shape[0], topo.n_vertices
    want = {
        "x": (x, (b, n, 3)),
        "v": (v, (b, n, 3)),
        "tip_m": (tip_m, (b, tools.n_tools, 3)),
        "tool_velocity": (tool_velocity, (b, tools.n_tools, 3)),
    }
    for name, (arr, shape) in want.items():
        if np.shape(arr) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {np.shape(arr)}")


def tool_contact(
    topo: ContactTopology,
    tools: Tools,
    x: FloatArray,
    v: FloatArray,
    tip_m: FloatArray,
    tool_velocity: FloatArray,
) -> ToolContact:
    """Contact forces between the surface and every tool (conventions in the module docstring).

    ``x``, ``v``: surface positions and velocities, (B, N, 3), m and m/s. ``tip_m``: tip centres,
    (B, T, 3), m. ``tool_velocity``: tool translation velocities, (B, T, 3), m/s.
    """
    _check_tool_args(topo, tools, x, v, tip_m, tool_velocity)
    xs, p0 = np.asarray(x, np.float64), np.asarray(tip_m, np.float64)[:, :, None]
    a, length = tools.axis[None, :, None], tools.length_m[None, :, None]
    op = _Operands(
        xs, p0, p0 + length[..., None] * a, a, length, tools.radius_m[None, :, None], *_face_frames(xs, topo)
    )
    face_points, face_pieces = _faces(op, topo)
    edge_points, edge_pieces = _edges(op, topo, face_pieces.mask)
    face_points.mask &= ~np.any(edge_pieces.mask[..., topo.face_edges], axis=-1)  # seams of edge pieces
    vertex_points = _vertices(op, topo, face_pieces.mask, edge_pieces.mask)
    # Line contacts share one law's worth between their pieces, by stretch length.
    face_total, edge_total = (
        np.sum(np.where(p.mask, p.stretch, 0.0), axis=-1) for p in (face_pieces, edge_pieces)
    )
    total = face_total + edge_total
    found = (face_points, face_pieces, edge_points, edge_pieces, vertex_points)
    weights = [
        np.ones(()),
        _div(face_pieces.stretch, total[..., None]),
        np.ones(()),
        _div(edge_pieces.stretch, total[..., None]),
        np.ones(()),
    ]
    return _apply(
        tools,
        found,
        weights,
        np.asarray(v, np.float64),
        p0[:, :, 0],
        np.asarray(tool_velocity, np.float64),
        np.result_type(x.dtype, np.float32),
    )


def _apply(
    tools: Tools,
    found: tuple[_Found, ...],
    weights: list[FloatArray],
    v: FloatArray,
    p0: FloatArray,
    tool_v: FloatArray,
    dtype: Any,
) -> ToolContact:
    """The law at every contact, scattered to vertices (barycentric) and tools (minus the sum)."""
    parts: list[tuple[Any, ...]] = []
    for c, weight in zip(found, weights, strict=True):
        b, t, k = np.nonzero(c.mask)
        vid = np.broadcast_to(c.vid, (*c.mask.shape, 3))[b, t, k]
        w = np.broadcast_to(weight, c.mask.shape)[b, t, k]
        parts.append((b, t, vid, c.lam[b, t, k], c.point[b, t, k], c.normal[b, t, k], c.delta[b, t, k], w))
    b, t, vid, lam, point, n, delta, weight = (np.concatenate(col) for col in zip(*parts, strict=True))
    shape = (v.shape[0], tools.n_tools)
    vs = lam[:, 0:1] * v[b, vid[:, 0]] + lam[:, 1:2] * v[b, vid[:, 1]] + lam[:, 2:3] * v[b, vid[:, 2]]
    v_rel = vs - tool_v[b, t]
    rate = _dot(n, v_rel)
    fn = hunt_crossley(tools.law, delta, rate)  # Hunt & Crossley normal force
    ft = friction_force(tools.law, fn, v_rel - rate[:, None] * n)  # regularised Coulomb friction
    force = weight[:, None] * (ft - fn[:, None] * n)  # on the surface: pushed along -n
    vertex_force = np.zeros(v.shape)
    for j in range(3):  # barycentric sharing (Bridson, Fedkiw & Anderson 2002)
        np.add.at(vertex_force, (b, vid[:, j]), lam[:, j : j + 1] * force)
    tool_force = np.zeros((*shape, 3))
    tool_torque = np.zeros_like(tool_force)
    penetration = np.zeros(shape)
    np.subtract.at(tool_force, (b, t), force)
    np.subtract.at(tool_torque, (b, t), cross(point - p0[b, t], force))
    np.maximum.at(penetration, (b, t), delta)
    return ToolContact(
        *(arr.astype(dtype, copy=False) for arr in (vertex_force, tool_force, tool_torque, penetration))
    )


def plane_contact(planes: Planes, x: FloatArray, v: FloatArray) -> FloatArray:
    """Vertex-plane contact forces, (B, N, 3), N: ``delta = -(x - point) . normal`` at every vertex.

    ``x``, ``v``: (B, N, 3), m and m/s. Normal force by Hunt & Crossley along the plane's normal,
    friction (regularised Coulomb) against the vertex's tangential velocity (the plane is static).
    """
    xs, vs = np.asarray(x, np.float64)[:, None], np.asarray(v, np.float64)[:, None]  # (B, 1, N, 3)
    point, normal = planes.point_m[None, :, None], planes.normal[None, :, None]  # (1, P, 1, 3)
    delta = -_dot(xs - point, normal)
    rate = -_dot(vs, normal)
    fn = np.where(delta > 0, hunt_crossley(planes.law, delta, rate), 0.0)  # Hunt & Crossley
    vt = vs - _dot(vs, normal)[..., None] * normal
    force = fn[..., None] * normal + friction_force(planes.law, fn, vt)
    out = force[:, 0]
    for p in range(1, force.shape[1]):  # planes in order, as the kernel adds them
        out = out + force[:, p]
    return out.astype(np.result_type(x.dtype, np.float32), copy=False)
