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
from cavity_env.physics.torch_backend.geometry import cross, hinge_frame, over, safe_norm, take
from cavity_env.physics.torch_backend.model import TorchModel

Tensor = torch.Tensor


def _per_vertex(p: Tensor) -> Tensor:
    """A 0-d or per-vertex (N,) constant, broadcastable against (B, N, 3)."""
    return p[:, None] if p.ndim == 1 else p


def _unit_or_zero(d: Tensor, length: Tensor, defined: Tensor) -> Tensor:
    """d / length where ``defined``, else 0 (gradient-safe)."""
    return torch.where(defined[..., None], d / torch.where(defined, length, 1.0)[..., None], 0.0)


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


def bending_force(tm: TorchModel, x: Tensor, v: Tensor) -> Tensor:
    """The discrete-shells bending force (:func:`cavity_env.physics.forces.bending_force`); the rest
    angles are this function's own at the rest shape (:meth:`TorchModel.from_model`), so rest is an
    exact equilibrium in either precision."""
    assert tm.hinges is not None and tm.hinge_rest is not None
    i, j, k, l = tm.hinges  # noqa: E741
    rest_angle, weight = tm.hinge_rest
    angle, xi, xj, xk, xl, e, na, nb, length, inv = hinge_frame(tm.hinges, x)
    a = over(na, (na * na).sum(-1))
    b = over(nb, (nb * nb).sum(-1))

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
