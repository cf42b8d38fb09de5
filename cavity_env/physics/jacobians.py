"""Exact force Jacobians of the cavity model, assembled as sparse matrices (for implicit Euler).

:func:`force_jacobians` differentiates :func:`cavity_env.physics.forces.total_force` of ONE
environment (positions and velocities (N, 3)) with respect to positions and velocities. Matrices are
(3N, 3N) with row/column index ``3 i + k`` (vertex i, axis k). Every term is a sum of 3x3 blocks on
the diagonal and on the mesh edges, so all of them share one block sparsity pattern, built once per
model and cached; assembly is then a handful of vectorised array operations.

The volume term adds a dense rank-1 stiffness ``-(K / V_t) g g^T`` (g = dV/dx couples every vertex
to every other). It is kept apart as ``low_rank = (u, w)`` with ``dfdx_full = dfdx + u w^T`` so the
matrices stay sparse; :meth:`Jacobians.matvec_x` applies the full operator.

:func:`linear_static_response` solves ``-dfdx u = f`` at rest: the displacement under a small static
load, the limit that a held press approaches as its force goes to zero (what mesh-independence of the
material is checked against, without the geometric non-linearity of a finite press).

Units: ``dfdx`` in N/m, ``dfdv`` in N s/m. Rows of pinned vertices are computed like any other
(``total_force`` does not zero them); the integrator drops them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.physics.forces import SHAPE_DAMPING_EPS, anchor_positions, enclosed_volume, volume_gradient
from cavity_env.physics.model import Model

__all__ = ["Jacobians", "bending_stiffness", "block_pattern", "force_jacobians", "linear_static_response"]


@dataclass(frozen=True, eq=False)
class _Pattern:
    """Block sparsity of one model: slots ``[0, N)`` node diagonals, then edges (i, j), then (j, i)."""

    n: int
    block_rows: IntArray
    """Block row (vertex) of each slot, (slots,)."""
    block_cols: IntArray
    """Block column (vertex) of each slot, (slots,)."""
    indptr: IntArray
    indices: IntArray
    perm: IntArray
    """CSR data position -> flat index into the (slots, 3, 3) block array."""
    node_sum: sp.csr_matrix
    """(N, E) |edge incidence|: adds each edge block to the diagonal blocks of both its ends."""
    face_scatter: sp.csr_matrix
    """(2E, 6F) 0/1: adds each face's six ordered-pair Hessian blocks to their off-diagonal slots."""

    def csr(self, blocks: FloatArray) -> sp.csr_matrix:
        """The (3N, 3N) CSR matrix with these (slots, 3, 3) blocks."""
        data = blocks.reshape(-1)[self.perm]
        n3 = 3 * self.n
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(n3, n3))


def block_pattern(model: Model) -> _Pattern:
    """The block sparsity pattern of ``model``'s force Jacobians (its owner keeps it across calls)."""
    n, e = model.n_vertices, model.n_edges
    i, j = model.edges[:, 0], model.edges[:, 1]
    brow = np.concatenate([np.arange(n), i, j])
    bcol = np.concatenate([np.arange(n), j, i])
    # Let scipy sort the entries into CSR order, carrying each entry's flat block index (+1: no zeros).
    kk, ll = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    rows = (3 * brow[:, None, None] + kk).reshape(-1)
    cols = (3 * bcol[:, None, None] + ll).reshape(-1)
    tag = np.arange(1, rows.size + 1, dtype=np.int64)
    order = sp.csr_matrix((tag, (rows, cols)), shape=(3 * n, 3 * n))
    order.sort_indices()
    if order.nnz != rows.size:
        raise ValueError("force_jacobians: model.edges has duplicate or self edges")
    node_sum = abs(model.edge_incidence).tocsr()
    # Off-diagonal slot of each ordered face pair, found by searching the sorted directed-edge keys.
    keys = np.concatenate([i * n + j, j * n + i])
    sorter = np.argsort(keys)
    f = model.faces
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    pairs = [(a, b), (a, c), (b, c), (b, a), (c, a), (c, b)]
    want = np.stack([p * n + q for p, q in pairs], axis=1).reshape(-1)  # (6F,)
    pos = np.searchsorted(keys, want, sorter=sorter)
    slot = sorter[np.minimum(pos, keys.size - 1)]
    if not np.array_equal(keys[slot], want):
        raise ValueError("force_jacobians: a face side is missing from model.edges")
    face_scatter = sp.csr_matrix((np.ones(want.size), (slot, np.arange(want.size))), shape=(2 * e, want.size))
    pattern = _Pattern(n, brow, bcol, order.indptr, order.indices, order.data - 1, node_sum, face_scatter)
    return pattern


@dataclass(frozen=True, eq=False)
class Jacobians:
    """Force Jacobians of one environment: sparse parts plus an optional rank-1 volume part.

    Full position Jacobian: ``dfdx + u w^T`` with ``(u, w) = low_rank`` (both (3N,)); velocity
    Jacobian: ``dfdv``. ``definite_dfdx`` is the Baraff-Witkin approximation used with conjugate
    gradient: symmetric negative semi-definite (so ``M - h dfdv - h^2 dfdx`` is SPD for every h).
    Matrices are built on first access.
    """

    pattern: _Pattern
    x_blocks: FloatArray
    """Exact d f / d x blocks, (slots, 3, 3), N/m."""
    definite_x_blocks: FloatArray
    """Blocks of the definite approximation, (slots, 3, 3), N/m."""
    v_blocks: FloatArray
    """d f / d v blocks, (slots, 3, 3), N s/m (symmetric negative semi-definite)."""
    low_rank: tuple[FloatArray, FloatArray] | None
    """``(u, w)``, each (3N,): the dense part ``u w^T`` of d f / d x, or None without a volume term."""

    @cached_property
    def dfdx(self) -> sp.csr_matrix:
        """Sparse part of d f / d x (exact), (3N, 3N), N/m."""
        return self.pattern.csr(self.x_blocks)

    @cached_property
    def definite_dfdx(self) -> sp.csr_matrix:
        """Symmetric negative semi-definite sparse approximation of d f / d x, (3N, 3N), N/m.

        Drops the derivative of the damping forces w.r.t. x (non-symmetric; Baraff & Witkin 1998),
        the transverse stiffness of compressed springs (Choi & Ko 2002) and the volume term's
        pressure Hessian (indefinite); keeps every spring's axial stiffness and, through
        ``low_rank``, the volume term's rank-1 part ``-(K / V_t) g g^T``.
        """
        return self.pattern.csr(self.definite_x_blocks)

    @cached_property
    def dfdv(self) -> sp.csr_matrix:
        """d f / d v, (3N, 3N), N s/m."""
        return self.pattern.csr(self.v_blocks)

    def matvec_x(self, y: FloatArray) -> FloatArray:
        """``(dfdx + u w^T) y`` for y (3N,), N."""
        out = np.asarray(self.dfdx @ y)
        if self.low_rank is not None:
            u, w = self.low_rank
            out = out + u * float(w @ y)
        return out

    def matvec_v(self, y: FloatArray) -> FloatArray:
        """``dfdv y`` for y (3N,), N."""
        return np.asarray(self.dfdv @ y)

    def system_matrix(
        self, h: float, mass: FloatArray, fixed: NDArray[np.bool_], definite: bool
    ) -> sp.csr_matrix:
        """Sparse part of ``M - h dfdv - h^2 dfdx`` (backward Euler), (3N, 3N), kg.

        ``mass`` (N,) kg; ``definite`` picks :attr:`definite_dfdx` over the exact ``dfdx``. The rows
        and columns of ``fixed`` vertices (N,) are decoupled (only their mass block is kept), so a
        zero right-hand side there gives ``dv = 0`` exactly.
        """
        blocks = (-h) * self.v_blocks - (h * h) * (self.definite_x_blocks if definite else self.x_blocks)
        n = self.pattern.n
        blocks[:n] += np.asarray(mass, dtype=np.float64)[:, None, None] * np.eye(3)
        if np.any(fixed):
            p = self.pattern
            blocks[fixed[p.block_rows] | fixed[p.block_cols]] = 0.0
            blocks[:n][fixed] = np.asarray(mass, dtype=np.float64)[fixed][:, None, None] * np.eye(3)
        return self.pattern.csr(blocks)

    def dense_dfdx(self) -> FloatArray:
        """The full d f / d x as a dense (3N, 3N) array (tests and small meshes only)."""
        out = self.dfdx.toarray()
        if self.low_rank is not None:
            out += np.outer(*self.low_rank)
        return out


def _outer(a: FloatArray, b: FloatArray) -> FloatArray:
    """Outer products ``a b^T`` of stacked vectors (..., 3) -> (..., 3, 3)."""
    return a[..., :, None] * b[..., None, :]


def _skew(w: FloatArray) -> FloatArray:
    """Cross-product matrices ``[w]_x`` with ``[w]_x y = w x y``, (..., 3, 3)."""
    z = np.zeros_like(w[..., 0])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], axis=-1),
            np.stack([w[..., 2], z, -w[..., 0]], axis=-1),
            np.stack([-w[..., 1], w[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def _add_edge_blocks(model: Model, pattern: _Pattern, outs: list[FloatArray], blocks: FloatArray) -> None:
    """Add ``K_e = d f_i / d(x_i - x_j)`` of every edge: +K_e on both diagonals, -K_e off them.

    ``blocks`` (E, len(outs), 3, 3) holds one K_e per edge for each output block array.
    """
    n, e = model.n_vertices, model.n_edges
    diag = np.asarray(pattern.node_sum @ blocks.reshape(e, -1)).reshape(n, len(outs), 3, 3)
    for k, out in enumerate(outs):
        out[:n] += diag[:, k]
        out[n : n + e] -= blocks[:, k]
        out[n + e :] -= blocks[:, k]


def _blocks_of(value: float | FloatArray) -> float | FloatArray:
    """A per-item constant broadcast against (K, 3, 3) blocks: a float as it is, (K,) as (K, 1, 1)."""
    return value if isinstance(value, float) else np.asarray(value, dtype=np.float64)[:, None, None]


def _surface_springs(
    model: Model,
    pattern: _Pattern,
    x: FloatArray,
    v: FloatArray,
    jx: FloatArray,
    jd: FloatArray,
    jv: FloatArray,
) -> None:
    """Eq. 2: ``f_i = -[ks (L - r) + kd (dv . u)] u``; derivatives w.r.t. dx = x_i - x_j and dv."""
    i, j = model.edges[:, 0], model.edges[:, 1]
    dx, dv = x[i] - x[j], v[i] - v[j]
    length = np.sqrt(np.sum(dx * dx, axis=1))
    # A zero-length spring has no direction: forces.py gives it u = 0, hence zero force and blocks.
    ok = length > 0.0
    inv_len = np.where(ok, 1.0 / np.where(ok, length, 1.0), 0.0)
    u = dx * inv_len[:, None]
    uu = _outer(u, u)
    proj = np.eye(3) - uu  # du/d(dx) = proj / L
    ks, kd = _blocks_of(model.edge_ks), _blocks_of(model.edge_kd)
    stretch = (model.edge_ks * (length - model.rest_length) * inv_len)[:, None, None]
    rate = np.sum(dv * u, axis=1)
    # d/d(dx) of kd (dv . u) u = kd [u (proj dv)^T + (dv . u) proj] / L: not symmetric.
    pdv = dv - u * rate[:, None]
    damp_x = (model.edge_kd * inv_len)[:, None, None] * (_outer(u, pdv) + rate[:, None, None] * proj)
    axial = ks * uu
    blocks = np.stack(
        [
            -(axial + stretch * proj + damp_x),
            -(axial + np.maximum(stretch, 0.0) * proj),
            -kd * uu,
        ],
        axis=1,
    )
    _add_edge_blocks(model, pattern, [jx, jd, jv], blocks)


def _shape_springs(
    model: Model, x: FloatArray, v: FloatArray, jx: FloatArray, jd: FloatArray, jv: FloatArray
) -> None:
    """Eq. 3: elastic ``-k's dx`` everywhere; the damping part outside the SHAPE_DAMPING_EPS ball.

    Shape-matched anchors: ``dx = x - g(x)`` with the blocks of fixed anchors, i.e. without the
    fit's own derivative ``dg/dx`` (dense, rank <= 6 per environment). The linearised implicit step
    stays consistent (order 1) with any Jacobian; what it loses is that rigid motions see the anchor
    stiffness in the solve.
    """
    n = model.n_vertices
    diag = np.eye(3) * _blocks_of(model.vertex_ks_shape)
    jx[:n] -= diag
    jd[:n] -= diag
    if model.kd_shape > 0.0:
        kd_shape = _blocks_of(model.vertex_kd_shape)
        anchor = model.rest_positions if model.anchor == "world" else anchor_positions(model, x[None])[0]
        dx = x - anchor
        length = np.linalg.norm(dx, axis=1)
        # Same convention as forces.py: inside the ball the term is zero, so is its derivative.
        ok = length > SHAPE_DAMPING_EPS * model.bounding_radius
        inv_len = np.where(ok, 1.0 / np.where(ok, length, 1.0), 0.0)
        u = dx * inv_len[:, None]
        proj = (np.eye(3) - _outer(u, u)) * ok[:, None, None]
        rate = np.sum(v * u, axis=1)
        pv = (v - u * rate[:, None]) * ok[:, None]
        jx[:n] -= kd_shape * inv_len[:, None, None] * (_outer(u, pv) + rate[:, None, None] * proj)
        jv[:n] -= kd_shape * _outer(u, u)


def _volume(
    model: Model, pattern: _Pattern, x: FloatArray, jx: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """``F = p g`` with ``p = -K (V - V_t) / V_t``: ``dF/dx = p d^2V/dx^2 - (K / V_t) g g^T``."""
    if model.bulk_modulus_pa == 0.0:
        return None
    target = model.target_volume
    pressure = -model.bulk_modulus_pa * (float(enclosed_volume(model, x[None])[0]) - target) / target
    g = volume_gradient(model, x[None])[0].reshape(-1)
    # Face (a, b, c) adds g_a = (x_b x x_c) / 6 (cyclic), so d g_a / d x_b = -[x_c]_x / 6, etc.
    f = model.faces
    xa, xb, xc = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
    sa, sb, sc = _skew(xa), _skew(xb), _skew(xc)
    blocks = np.stack([-sc, sb, -sa, sc, -sb, sa], axis=1) * (pressure / 6.0)  # pairs as in block_pattern
    n = model.n_vertices
    jx[n:] += np.asarray(pattern.face_scatter @ blocks.reshape(-1, 9)).reshape(-1, 3, 3)
    return -(model.bulk_modulus_pa / target) * g, g


def force_jacobians(model: Model, x: FloatArray, v: FloatArray, pattern: _Pattern | None = None) -> Jacobians:
    """Jacobians of ``total_force(model, x, v)`` for one environment, x and v (N, 3), in float64.

    Exact for every term that is on in ``model.terms`` (gravity and external forces add nothing),
    except inside the SHAPE_DAMPING_EPS ball, where the eq. 3 damping term and its derivative are zero.
    """
    n = model.n_vertices
    if np.shape(x) != (n, 3) or np.shape(v) != (n, 3):
        raise ValueError(f"force_jacobians: x and v must be ({n}, 3), got {np.shape(x)} and {np.shape(v)}")
    if model.terms.bending:
        raise ValueError(
            "force_jacobians: the bending term has no exact Jacobian here (its hinges couple vertices that"
            " share no edge); implicit Euler and the deformed-state step estimate do not take it"
        )
    pattern = block_pattern(model) if pattern is None else pattern
    x64 = np.asarray(x, dtype=np.float64)
    v64 = np.asarray(v, dtype=np.float64)
    slots = n + 2 * model.n_edges
    jx, jd, jv = (np.zeros((slots, 3, 3)) for _ in range(3))
    terms = model.terms
    if terms.surface_springs:
        _surface_springs(model, pattern, x64, v64, jx, jd, jv)
    if terms.shape_springs:
        _shape_springs(model, x64, v64, jx, jd, jv)
    if terms.node_damping:
        jv[:n] -= _blocks_of(model.vertex_gamma) * np.eye(3)
    low_rank = _volume(model, pattern, x64, jx) if terms.volume else None
    return Jacobians(pattern, jx, jd, jv, low_rank)


def bending_stiffness(model: Model) -> sp.csr_matrix:
    """``-dF/dx`` of the bending term at rest, (3N, 3N), N/m: ``sum_h k_h g_h g_h^T`` with ``g_h`` the
    dihedral angle's gradient (exact at rest, where every angle is its rest angle, so the angle's
    Hessian drops out); symmetric positive semi-definite."""
    from cavity_env.physics.hinges import dihedral_gradients

    _, weight = model.hinge_rest
    k = model.bending_rigidity * weight
    h = model.hinges
    _, grad = dihedral_gradients(model.rest_positions[None].astype(np.float64), h)
    g = grad[0].reshape(4, -1, 3).transpose(1, 0, 2).reshape(-1, 12)  # (H, 12): i, j, k, l
    dof = (3 * h[:, :, None] + np.arange(3)).reshape(-1, 12)
    blocks = k[:, None, None] * g[:, :, None] * g[:, None, :]
    rows = np.repeat(dof, 12, axis=1).reshape(-1)
    cols = np.tile(dof, (1, 12)).reshape(-1)
    n3 = 3 * model.n_vertices
    return sp.csr_matrix((blocks.reshape(-1), (rows, cols)), shape=(n3, n3))


def linear_static_response(model: Model, f_ext: FloatArray) -> FloatArray:
    """Static displacement (N, 3), m, of the rest state under the small load ``f_ext`` (N, 3), N.

    Solves ``-(dF/dx) u = f_ext`` at the rest positions over the free vertices (pinned ones stay): the
    first-order response, exact as the load goes to zero. The rest state must be an equilibrium
    without the load (no gravity, no contact) and the model world-anchored (the Jacobian of
    shape-matched anchors leaves out the fit's derivative, and their rigid motions are free).
    """
    n = model.n_vertices
    if np.shape(f_ext) != (n, 3):
        raise ValueError(f"linear_static_response: f_ext must be ({n}, 3), got {np.shape(f_ext)}")
    if model.anchor != "world":
        raise ValueError(f"linear_static_response: needs world anchors, the model has {model.anchor!r}")
    import scipy.sparse.linalg as spla

    x = np.asarray(model.rest_positions, dtype=np.float64)
    bending = model.terms.bending
    jac = force_jacobians(model.replace(terms=replace(model.terms, bending=False)), x, np.zeros_like(x))
    free = np.repeat(~np.asarray(model.pinned, dtype=bool), 3)
    stiffness = -jac.dfdx
    if bending:
        stiffness = stiffness + bending_stiffness(model)
    stiffness = stiffness[free][:, free].tocsc()
    load = np.asarray(f_ext, dtype=np.float64).reshape(-1)[free]
    try:
        lu = spla.splu(stiffness)
    except RuntimeError as err:  # SuperLU: "Factor is exactly singular"
        raise ValueError(f"linear_static_response: the rest stiffness is singular ({err})") from err
    solved = lu.solve(load)
    if jac.low_rank is not None:  # Sherman-Morrison: (K - u w^T)^-1 f
        u, w = (part[free] for part in jac.low_rank)
        k_u = lu.solve(u)
        solved = solved + k_u * (w @ solved) / (1.0 - w @ k_u)
        residual = stiffness @ solved - u * (w @ solved) - load
    else:
        residual = stiffness @ solved - load
    if not np.all(np.isfinite(solved)) or np.linalg.norm(residual) > 1e-8 * np.linalg.norm(load):
        raise ValueError(
            "linear_static_response: the rest stiffness is singular (nothing holds the organ against"
            " some motion: pin vertices or turn on the shape-preserving springs)"
        )
    out = np.zeros(3 * n)
    out[free] = solved
    return out.reshape(n, 3)
