"""Force terms of the cavity model on torch tensors: the twin of :mod:`cavity_env.physics.forces`.

Every term is ``term(tm, x, v) -> (B, N, 3)`` over positions and velocities (B, N, 3) in m and m/s,
returning N, with the reference's arithmetic (so float64 agrees to round-off) and gradients that
stay finite everywhere: where the reference divides by a length that can be zero it takes 0 (``dx /
|dx|`` of a collapsed edge, the eq. 3 damping inside its small ball), and here the zero branch also
feeds the division and the square root a harmless 1, since ``torch.where`` would otherwise pass back
``0 * inf = nan`` from the branch it did not take.
"""

from __future__ import annotations

import torch

from cavity_env.physics.torch_backend.contact import plane_contact, tool_contact
from cavity_env.physics.torch_backend.model import TorchModel

Tensor = torch.Tensor


def _per_vertex(p: Tensor) -> Tensor:
    """A 0-d or per-vertex (N,) constant, broadcastable against (B, N, 3)."""
    return p[:, None] if p.ndim == 1 else p


def rounded_sqrt(a: Tensor) -> Tensor:
    """sqrt(a), correctly rounded in float32 too.

    Why: torch's vectorised float32 sqrt on the CPU is not correctly rounded (measured: 1 ulp off on
    edge lengths of the 42-vertex sphere), so the float32 rest lengths - the edge lengths of the rounded
    rest shape, correctly rounded - would not be an exact equilibrium. The float64 root of a float32
    number rounded back to float32 is the correctly rounded float32 root.
    """
    if a.dtype == torch.float32 and a.device.type == "cpu":
        return torch.sqrt(a.double()).float()
    return torch.sqrt(a)


def safe_norm(d: Tensor) -> Tensor:
    """|d| over the last axis with a zero gradient (not nan) where d = 0."""
    sq = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]
    positive = sq > 0
    return torch.where(positive, rounded_sqrt(torch.where(positive, sq, 1.0)), 0.0)


def _unit_or_zero(d: Tensor, length: Tensor, defined: Tensor) -> Tensor:
    """d / length where ``defined``, else 0 (gradient-safe)."""
    return torch.where(defined[..., None], d / torch.where(defined, length, 1.0)[..., None], 0.0)


def take(x: Tensor, index: Tensor) -> Tensor:
    """``x[:, index]`` for a 1-D index: (B, N, 3) -> (B, K, 3).

    Why not ``x[:, index]``: torch's advanced indexing on a non-leading axis was 3x slower than
    ``index_select`` on the CPU at B = 256 (and 100x at B = 16 with two threads on a loaded machine).
    """
    return torch.index_select(x, 1, index)


def scatter_edges(tm: TorchModel, per_edge: Tensor) -> Tensor:
    """+f on each edge's first vertex, -f on its second: (B, E, 3) -> (B, N, 3)."""
    out = per_edge.new_zeros((per_edge.shape[0], tm.n_vertices, 3))
    out = out.index_add(1, tm.edge_i, per_edge)
    return out.index_add(1, tm.edge_j, -per_edge)


def surface_spring_force(tm: TorchModel, x: Tensor, v: Tensor) -> Tensor:
    """Damped edge springs, eq. 2: ``g1 = -[ks (|dx| - r) + kd (dv . dx/|dx|)] dx/|dx|``, ``g2 = -g1``."""
    i, j = tm.edge_i, tm.edge_j
    dx = take(x, i) - take(x, j)
    dv = take(v, i) - take(v, j)
    length = safe_norm(dx)
    u = _unit_or_zero(dx, length, length > 0)
    rate = (dv * u).sum(-1)
    magnitude = tm.ks * (length - tm.rest_length) + tm.kd * rate
    return scatter_edges(tm, -magnitude[..., None] * u)


def shape_spring_force(tm: TorchModel, x: Tensor, v: Tensor) -> Tensor:
    """Shape-preserving springs, eq. 3: ``g = -[k's |dx| + k'd (v . dx/|dx|)] dx/|dx|``, rest length 0.

    The damping is 0 where ``|dx| <= tm.shape_eps`` (the reference's small-|dx| branch).
    """
    dx = x - tm.rest_positions
    force = -_per_vertex(tm.ks_shape) * dx
    if tm.shape_damping:
        length = safe_norm(dx)
        u = _unit_or_zero(dx, length, length > tm.shape_eps)
        force = force - _per_vertex(tm.kd_shape) * (v * u).sum(-1, keepdim=True) * u
    return force


def node_damping_force(tm: TorchModel, x: Tensor, v: Tensor) -> Tensor:
    """Node damping of eq. 1: ``-gamma v``."""
    return -_per_vertex(tm.gamma) * v


def gravity_force(tm: TorchModel, x: Tensor, v: Tensor) -> Tensor:
    """Uniform gravity ``m g``."""
    return (tm.mass[:, None] * tm.gravity).expand_as(x)


def cross(a: Tensor, b: Tensor) -> Tensor:
    """Cross product over the last axis (written out, as the reference's kernels do)."""
    return torch.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        dim=-1,
    )


def enclosed_volume(tm: TorchModel, x: Tensor) -> Tensor:
    """Signed enclosed volume by the divergence theorem, (B,), m^3."""
    a, b, c = (take(x, tm.corners[k]) for k in range(3))
    return (a * cross(b, c)).sum(-1).sum(-1) / 6.0


def volume_gradient(tm: TorchModel, x: Tensor) -> Tensor:
    """dV/dx, (B, N, 3), m^2: each face adds ``x_b x x_c / 6`` to corner a (cyclic)."""
    a, b, c = (take(x, tm.corners[k]) for k in range(3))
    out = x.new_zeros(x.shape)
    for corner, (p, q) in enumerate(((b, c), (c, a), (a, b))):
        out = out.index_add(1, tm.corners[corner], cross(p, q) / 6.0)
    return out


def volume_force(tm: TorchModel, x: Tensor, v: Tensor) -> Tensor:
    """Volume penalty ``F = -dE/dx`` with ``E = K (V - V_t)^2 / (2 V_t)``."""
    target = tm.target_volume
    pressure = -tm.bulk_modulus_pa * (enclosed_volume(tm, x) - target) / target
    return pressure[:, None, None] * volume_gradient(tm, x)


def _over(d: Tensor, s: Tensor) -> Tensor:
    """``d / s`` (``s`` one axis shorter) where ``s > 0``, else 0 (gradient-safe)."""
    ok = s > 0
    return torch.where(ok[..., None], d / torch.where(ok, s, 1.0)[..., None], 0.0)


def hinge_frame(hinges: tuple[Tensor, ...], x: Tensor) -> tuple[Tensor, ...]:
    """Per hinge: the dihedral angle (B, H), the corners, the edge, the faces' normals, the edge's
    length and its inverse (0 for a collapsed edge)."""
    i, j, k, l = hinges  # noqa: E741
    xi, xj, xk, xl = take(x, i), take(x, j), take(x, k), take(x, l)
    e = xj - xi
    na, nb = cross(e, xk - xi), cross(xi - xj, xl - xj)
    length = safe_norm(e)
    ok = length > 0
    inv = torch.where(ok, 1.0 / torch.where(ok, length, 1.0), 0.0)
    sine = (cross(na, nb) * e).sum(-1) * inv
    return torch.atan2(sine, (na * nb).sum(-1)), xi, xj, xk, xl, e, na, nb, length, inv


def bending_force(tm: TorchModel, x: Tensor, v: Tensor) -> Tensor:
    """The discrete-shells bending force (:func:`cavity_env.physics.forces.bending_force`); the rest
    angles are this function's own at the rest shape (:meth:`TorchModel.from_model`), so rest is an
    exact equilibrium in either precision."""
    assert tm.hinges is not None and tm.hinge_rest is not None
    i, j, k, l = tm.hinges  # noqa: E741
    rest_angle, weight = tm.hinge_rest
    angle, xi, xj, xk, xl, e, na, nb, length, inv = hinge_frame(tm.hinges, x)
    a = _over(na, (na * na).sum(-1))
    b = _over(nb, (nb * nb).sum(-1))

    def along(p: Tensor) -> Tensor:
        return ((p * e).sum(-1) * inv)[..., None]

    torque = (-(tm.bending_rigidity * weight) * (angle - rest_angle))[..., None]
    force = torch.zeros_like(x)
    force = force.index_add(1, i, -(along(xk - xj) * a + along(xl - xj) * b) * torque)
    force = force.index_add(1, j, (along(xk - xi) * a + along(xl - xi) * b) * torque)
    force = force.index_add(1, k, -length[..., None] * a * torque)
    return force.index_add(1, l, -length[..., None] * b * torque)


TERMS = {
    "surface_springs": surface_spring_force,
    "shape_springs": shape_spring_force,
    "node_damping": node_damping_force,
    "gravity": gravity_force,
    "volume": volume_force,
    "bending": bending_force,
}
"""Force term functions by the name of their switch in :class:`~cavity_env.physics.model.Terms`."""


def contact_force(
    tm: TorchModel, x: Tensor, v: Tensor, tips: Tensor | None = None, tool_v: Tensor | None = None
) -> Tensor:
    """Contact on every vertex, (B, N, 3), N: the planes', then the tools' at ``tips`` (B, T, 3), m,
    moving at ``tool_v`` (B, T, 3), m/s. Zero for a model without contact."""
    force = torch.zeros_like(x)
    c = tm.contact
    if c is None:
        return force
    if c.planes is not None:
        force = force + plane_contact(c, x, v)
    if c.tools is not None:
        if tips is None:
            raise ValueError(f"the model has {c.tools.n_tools} tool(s): tips (B, T, 3), m, are required")
        tv = torch.zeros_like(tips) if tool_v is None else tool_v
        force = force + tool_contact(c, x, v, tips, tv).vertex_force
    return force


def total_force(
    tm: TorchModel,
    x: Tensor,
    v: Tensor,
    f_ext: Tensor | None = None,
    tips: Tensor | None = None,
    tool_v: Tensor | None = None,
) -> Tensor:
    """Sum of the active force terms, contact and external forces ``f_ext`` (B, N, 3) or (N, 3), N."""
    force = torch.zeros_like(x) if f_ext is None else f_ext.to(x.dtype).expand_as(x)
    for name in tm.model.terms.names():
        force = force + TERMS[name](tm, x, v)
    if tm.contact is not None:
        force = force + contact_force(tm, x, v, tips, tool_v)
    return force


def acceleration(
    tm: TorchModel,
    x: Tensor,
    v: Tensor,
    f_ext: Tensor | None = None,
    tips: Tensor | None = None,
    tool_v: Tensor | None = None,
) -> Tensor:
    """Node accelerations ``F / m`` (B, N, 3), m/s^2; zero at pinned vertices."""
    return total_force(tm, x, v, f_ext, tips, tool_v) * tm.inv_mass[:, None]
