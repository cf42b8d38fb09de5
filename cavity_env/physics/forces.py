"""Force terms of the cavity model: the plain NumPy reference.

Every term is a pure function ``term(model, x, v) -> (B, N, 3)`` of positions and velocities
(B, N, 3) in m and m/s, returning forces in N. :func:`total_force` sums the terms that are on in
``model.terms`` (a term that is off is never evaluated), then the contact of the model's planes and
tools (:func:`contact_force`; only where the model has them), plus the external per-node forces;
:func:`acceleration` divides by the lumped masses and holds pinned vertices still.

Constants: each term reads the model's per-item constants (``model.edge_ks``, ``model.vertex_gamma``,
...), which are the paper's scalars themselves unless the model has per-edge or per-vertex factors,
so a model without them computes exactly what it computed before they existed.

The fast kernel in :mod:`cavity_env.physics.kernels` must agree with these functions to round-off.
"""

from __future__ import annotations

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics.contact import plane_contact, tool_contact
from cavity_env.physics.hinges import dihedral_gradients
from cavity_env.physics.model import Model, signed_volume

SHAPE_DAMPING_EPS = 1e-9
"""Below ``|dx| < SHAPE_DAMPING_EPS * bounding_radius`` the eq. 3 damping term is taken as zero.

Why: eq. 3 projects the velocity on ``dx / |dx|``, a direction that is undefined at ``dx = 0`` -
exactly the rest state - and whose limit depends on the approach direction. Its magnitude is bounded
by ``kd_shape |v|`` whatever the direction, so dropping it inside a ball of 1e-9 bounding radii
changes the force by at most that bound on a set of negligible size, keeps the rest state an exact
equilibrium, and stays finite where ``|dx|`` underflows (``dx = 1e-300`` squares to 0). The elastic
part ``-ks_shape dx`` is continuous and kept everywhere.
"""


def _scatter(matrix: object, values: FloatArray) -> FloatArray:
    """Sum per-item vectors (B, K, 3) into nodes with a sparse (N, K) matrix -> (B, N, 3)."""
    b, k, _ = values.shape
    flat = np.moveaxis(values, 1, 0).reshape(k, b * 3)
    out = matrix @ flat  # type: ignore[operator]
    return np.ascontiguousarray(np.moveaxis(np.asarray(out).reshape(-1, b, 3), 1, 0))


def _safe_unit(dx: FloatArray, length: FloatArray) -> FloatArray:
    """dx / |dx|, and 0 where |dx| == 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        u = dx / length[..., None]
    return np.where(length[..., None] > 0.0, u, 0.0)


def surface_spring_force(model: Model, x: FloatArray, v: FloatArray) -> FloatArray:
    """Damped edge springs, eq. 2: ``g1 = -[ks (|dx| - r) + kd (dv . dx/|dx|)] dx/|dx|``, ``g2 = -g1``.

    ``ks``, ``kd`` per edge where the model has factors on them (``model.edge_ks``, ``edge_kd``)."""
    i, j = model.edges[:, 0], model.edges[:, 1]
    dx = x[:, i] - x[:, j]
    dv = v[:, i] - v[:, j]
    # The arithmetic of the rest lengths (mesh topology) and spring_energy: rest is an exact equilibrium.
    length = np.linalg.norm(dx, axis=2)
    u = _safe_unit(dx, length)
    magnitude = model.edge_ks * (length - model.rest_length) + model.edge_kd * np.einsum("bek,bek->be", dv, u)
    return _scatter(model.edge_incidence, -magnitude[..., None] * u)


def best_rotation(a: FloatArray) -> FloatArray:
    """The rotation R (det +1) that maximises ``trace(R^T a)`` for each (3, 3) ``a`` of (B, 3, 3).

    The orthogonal polar factor of ``a`` by SVD, with the sign of its last singular direction flipped
    where that factor is a reflection (Kabsch): the best proper rotation even for an inverted shape.
    """
    u, _, vt = np.linalg.svd(a)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[:, :, 2] *= d[:, None]
    out: FloatArray = u @ vt
    return out


def anchor_positions(model: Model, x: FloatArray) -> FloatArray:
    """The virtual nodes of eq. 3 for positions ``x`` (B, N, 3): (B, N, 3), m, in ``x``'s dtype.

    ``model.anchor == "world"``: the rest positions (the paper). ``"shape_matched"`` (Mueller,
    Heidelberger, Teschner & Gross 2005): ``g_i = R p_i + c`` with ``p_i = x0_i - c0`` the rest
    offsets, ``c`` the current weighted centroid and R the rotation of the best rigid fit of the rest
    shape to the current one, from the polar decomposition of ``A = sum w_i (x_i - c) p_i^T``
    (:func:`best_rotation`); weights ``w_i`` = ``model.anchor_weights``, proportional to each vertex's
    shape-spring stiffness. Computed in float64.

    Energy, with moving anchors. The fit minimises ``E(x) = sum k_i |x_i - R p_i - c|^2 / 2`` over
    rotations and translations when ``w_i`` is proportional to ``k_i``, as here; so by the envelope
    theorem the derivative of R and c drops out, ``dE/dx_i = k_i (x_i - g_i)``, and the elastic force
    ``-k_i (x_i - g_i)`` is exactly ``-grad E``: the shape-matched springs are conservative, with the
    energy :func:`cavity_env.physics.diagnostics.shape_spring_energy` reports, which is zero for every
    rigid motion of the rest shape (tests/physics/test_anchor.py checks the gradient by finite
    differences and energy conservation in an undamped run). They also sum to zero (``sum w p = 0``)
    with zero torque about c (``A R^T`` is symmetric), so unlike the world anchors they are internal
    forces. The eq. 3 damping term is not: it acts on the absolute velocity along ``x_i - g_i``, like
    the node damping of eq. 1, and brakes an organ that moves while deformed.
    """
    if model.anchor == "world":
        return np.broadcast_to(model.rest_positions, x.shape)
    w = model.anchor_weights
    x64 = x.astype(np.float64, copy=False)
    c = np.einsum("n,bnk->bk", w, x64) / w.sum()
    p = model.rest_offsets
    a = np.einsum("n,bnk,nl->bkl", w, x64 - c[:, None], p)
    r = best_rotation(a)
    goal: FloatArray = (np.einsum("bkl,nl->bnk", r, p) + c[:, None]).astype(x.dtype, copy=False)
    return goal


def shape_spring_force(model: Model, x: FloatArray, v: FloatArray) -> FloatArray:
    """Shape-preserving springs, eq. 3: ``g = -[k's |dx| + k'd (v . dx/|dx|)] dx/|dx|``.

    ``dx = x - x_virtual`` with the virtual node at :func:`anchor_positions` (the rest position, or
    the shape-matched one; rest length 0), so the elastic part is ``-k's dx``. ``k's``, ``k'd`` per
    vertex where the model has factors on them. See :data:`SHAPE_DAMPING_EPS` for the limit ``dx -> 0``.
    """
    dx = x - (model.rest_positions if model.anchor == "world" else anchor_positions(model, x))
    ks = model.vertex_ks_shape
    force = -(ks if isinstance(ks, float) else ks[:, None]) * dx
    if model.kd_shape > 0.0:
        length = np.sqrt(np.einsum("bnk,bnk->bn", dx, dx))
        defined = length > SHAPE_DAMPING_EPS * model.bounding_radius
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(defined[..., None], dx / length[..., None], 0.0)
        force = force - (model.vertex_kd_shape * np.einsum("bnk,bnk->bn", v, u))[..., None] * u
    return force


def node_damping_force(model: Model, x: FloatArray, v: FloatArray) -> FloatArray:
    """Node damping of eq. 1: ``-gamma v`` (gamma per vertex where the model has factors on it)."""
    gamma = model.vertex_gamma
    return -(gamma if isinstance(gamma, float) else gamma[:, None]) * v


def gravity_force(model: Model, x: FloatArray, v: FloatArray) -> FloatArray:
    """Uniform gravity ``m g``."""
    g = np.asarray(model.gravity, dtype=x.dtype)
    return np.broadcast_to(model.mass[:, None] * g, x.shape).copy()


def enclosed_volume(model: Model, x: FloatArray) -> FloatArray:
    """Signed enclosed volume by the divergence theorem, (B,), m^3 (positive for outward winding)."""
    return signed_volume(x, model.faces)


def volume_gradient(model: Model, x: FloatArray) -> FloatArray:
    """dV/dx for every vertex, (B, N, 3), m^2: each face adds ``x_b x x_c / 6`` to corner a (cyclic)."""
    a, b, c = (x[:, model.faces[:, k]] for k in range(3))
    corners = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=2) / 6.0  # (B, F, 3, 3)
    return _scatter(model.corner_incidence, corners.reshape(x.shape[0], -1, 3))


def volume_force(model: Model, x: FloatArray, v: FloatArray) -> FloatArray:
    """Volume penalty ``F = -dE/dx`` with ``E = K (V - V_t)^2 / (2 V_t)``: a gas-like pressure."""
    target = model.target_volume
    pressure = -model.bulk_modulus_pa * (enclosed_volume(model, x) - target) / target  # (B,), Pa
    return pressure[:, None, None] * volume_gradient(model, x)


def bending_force(model: Model, x: FloatArray, v: FloatArray) -> FloatArray:
    """The discrete-shells bending force ``-dE/dx``, ``E = D/2 sum_h w_h (theta_h - rest theta_h)^2``
    (D ``Model.bending_rigidity``, the weights ``w_h`` of ``Model.hinge_rest``; Grinspun, Hirani,
    Desbrun and Schroeder 2003), through :func:`dihedral_gradients`. Elastic only (no damping): rigid
    motions and the rest shape cost nothing."""
    rest_angle, weight = model.hinge_rest
    angle, grad = dihedral_gradients(x, model.hinges)
    torque = -(model.bending_rigidity * weight) * (angle - rest_angle)
    corners = grad * np.tile(torque, 4)[..., None]
    return _scatter(model.hinge_incidence, corners.astype(x.dtype, copy=False))


TERMS = {
    "surface_springs": surface_spring_force,
    "shape_springs": shape_spring_force,
    "node_damping": node_damping_force,
    "gravity": gravity_force,
    "volume": volume_force,
    "bending": bending_force,
}
"""Force term functions by the name of their switch in :class:`~cavity_env.physics.model.Terms`."""


def tool_motion(
    model: Model, batch_size: int, tool_position: FloatArray | None, tool_velocity: FloatArray | None
) -> tuple[FloatArray, FloatArray] | tuple[None, None]:
    """The tools' tip centres and velocities as (B, T, 3) float64 arrays, checked against the model.

    ``tool_position`` (B, T, 3) or broadcastable, m; ``tool_velocity`` likewise, m/s (None: at rest).
    A model with tools needs a position; a model without tools takes none.
    """
    n_tools = model.n_tools
    if n_tools == 0:
        if tool_position is not None or tool_velocity is not None:
            raise ValueError("tool_position/tool_velocity given, but the model has no tools (Model.tools)")
        return None, None
    shape = (batch_size, n_tools, 3)
    if tool_position is None:
        raise ValueError(
            f"the model has {n_tools} tool(s): tool_position {shape} (m) is required (Control.tool_position)"
        )
    arrays = []
    for name, value in (("tool_position", tool_position), ("tool_velocity", tool_velocity)):
        if value is None:
            arrays.append(np.zeros(shape))
            continue
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != shape or not arr.flags.c_contiguous:
            try:
                arr = np.ascontiguousarray(np.broadcast_to(arr, shape))
            except ValueError as err:
                raise ValueError(f"{name}: shape {np.shape(value)} does not broadcast to {shape}") from err
        if not np.isfinite(arr).all():
            raise ValueError(f"{name}: must be finite")
        arrays.append(arr)
    return arrays[0], arrays[1]


def contact_force(
    model: Model,
    x: FloatArray,
    v: FloatArray,
    tool_position: FloatArray | None = None,
    tool_velocity: FloatArray | None = None,
) -> FloatArray:
    """Contact forces on every vertex, (B, N, 3), N: the planes' (static), then the tools' at the tips
    ``tool_position`` (B, T, 3), m, moving at ``tool_velocity`` (B, T, 3), m/s (None: at rest).

    Zero for a model without contact. The law and the queries: :mod:`cavity_env.physics.contact`.
    """
    tips, tool_v = tool_motion(model, x.shape[0], tool_position, tool_velocity)
    force = np.zeros_like(x)
    if model.planes is not None:
        force = force + plane_contact(model.planes, x, v)
    if model.tools is not None and tips is not None and tool_v is not None:
        force = force + tool_contact(model.contact_topology, model.tools, x, v, tips, tool_v).vertex_force
    return force


def total_force(
    model: Model,
    x: FloatArray,
    v: FloatArray,
    f_ext: FloatArray | None = None,
    tool_position: FloatArray | None = None,
    tool_velocity: FloatArray | None = None,
) -> FloatArray:
    """Sum of the active force terms, the contact forces and external forces ``f_ext`` (B, N, 3) or
    (N, 3), N. ``tool_position``, ``tool_velocity`` (B, T, 3): the tools' pose and velocity now (a
    model with tools needs the position; see :func:`contact_force`)."""
    force = np.zeros_like(x) if f_ext is None else np.broadcast_to(f_ext, x.shape).astype(x.dtype)
    for name in model.terms.names():
        force = force + TERMS[name](model, x, v)
    if model.has_contact or tool_position is not None or tool_velocity is not None:
        force = force + contact_force(model, x, v, tool_position, tool_velocity)
    return force


def acceleration(
    model: Model,
    x: FloatArray,
    v: FloatArray,
    f_ext: FloatArray | None = None,
    tool_position: FloatArray | None = None,
    tool_velocity: FloatArray | None = None,
) -> FloatArray:
    """Node accelerations ``F / m`` (B, N, 3), m/s^2; zero at pinned vertices (arguments of
    :func:`total_force`)."""
    return total_force(model, x, v, f_ext, tool_position, tool_velocity) * model.inv_mass[:, None]
