"""The stable-step estimate: the largest step each integrator takes on the model without growing.

The estimate linearises the model at rest, finds its highest mode (angular frequency ``omega_max``
of the mass-weighted stiffness, with that mode's damping rate ``c``) and returns the largest step
``h`` for which the integrator's amplification matrix on ``q'' + c q' + omega^2 q = 0`` has spectral
radius <= 1. The guard flags environments whose state is non-finite or blown up; it never clamps or
repairs anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from cavity_env.physics.model import Model


@dataclass(frozen=True)
class TopMode:
    """The model's highest mode at rest."""

    omega: float
    """Angular frequency, rad/s."""
    damping_rate: float
    """Modal damping rate c in ``q'' + c q' + omega^2 q = 0``, 1/s."""

    @property
    def damping_ratio(self) -> float:
        """zeta = c / (2 omega)."""
        return self.damping_rate / (2.0 * self.omega) if self.omega > 0 else math.inf


def _edge_blocks(model: Model, coeff: float) -> sp.csr_matrix:
    """Assemble ``sum_e coeff u u^T`` edge blocks at rest into a (3N, 3N) Laplacian-like matrix."""
    p = model.rest_positions.astype(np.float64)
    i, j = model.edges[:, 0], model.edges[:, 1]
    d = p[i] - p[j]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    blocks = coeff * np.einsum("ek,el->ekl", u, u)  # (E, 3, 3)
    rows, cols, vals = [], [], []
    kk, ll = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    for a, b, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        rows.append((3 * a[:, None, None] + kk).ravel())
        cols.append((3 * b[:, None, None] + ll).ravel())
        vals.append((sign * blocks).ravel())
    n3 = 3 * model.n_vertices
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n3, n3))


def top_mode(model: Model) -> TopMode:
    """Highest mode of the model linearised at rest (free vertices only)."""
    terms = model.terms
    n3 = 3 * model.n_vertices
    stiffness = sp.csr_matrix((n3, n3))
    damping = sp.csr_matrix((n3, n3))
    eye = sp.identity(n3, format="csr")
    if terms.surface_springs:
        stiffness = stiffness + _edge_blocks(model, model.ks)
        damping = damping + _edge_blocks(model, model.kd)
    if terms.shape_springs:
        # The eq. 3 damping acts along dx only; taken as isotropic here (an upper bound on its rate).
        stiffness = stiffness + model.ks_shape * eye
        damping = damping + model.kd_shape * eye
    if terms.node_damping:
        damping = damping + model.gamma * eye
    free = np.repeat(~np.asarray(model.pinned), 3)
    inv_sqrt_m = 1.0 / np.sqrt(np.repeat(model.mass.astype(np.float64), 3))[free]
    scale = sp.diags(inv_sqrt_m)
    a = scale @ stiffness[free][:, free] @ scale
    c = scale @ damping[free][:, free] @ scale
    if a.nnz == 0:
        return TopMode(omega=0.0, damping_rate=float(c.diagonal().max(initial=0.0)))
    if a.shape[0] <= 600:
        vals, vecs = np.linalg.eigh(a.toarray())
        lam, phi = vals[-1], vecs[:, -1]
    else:
        vals, vecs = spla.eigsh(a, k=1, which="LA", tol=1e-8)
        lam, phi = vals[0], vecs[:, 0]
    if terms.volume and model.bulk_modulus_pa > 0.0:
        # The volume term adds a rank-1 stiffness K/V_t g g^T; its Rayleigh quotient on phi bounds it.
        from cavity_env.physics.forces import volume_gradient

        g = volume_gradient(model, model.rest_positions[None].astype(np.float64))[0].reshape(-1)[free]
        g = g * inv_sqrt_m
        lam = lam + model.bulk_modulus_pa / model.target_volume * max(float(g @ g), 0.0)
    return TopMode(omega=math.sqrt(max(lam, 0.0)), damping_rate=float(phi @ (c @ phi)))


def amplification(name: str, h: float, omega: float, c: float) -> NDArray[np.float64] | None:
    """One-step amplification matrix of integrator ``name`` on ``q'' + c q' + omega^2 q = 0``.

    ``None`` for integrators without a fixed linear step map (A-stable or error-controlled).
    """
    jac = np.array([[0.0, 1.0], [-(omega**2), -c]])
    eye = np.eye(2)
    if name == "explicit_euler":
        return eye + h * jac
    if name == "semi_implicit_euler":
        w2 = omega**2
        return np.array([[1.0 - h * h * w2, h * (1.0 - h * c)], [-h * w2, 1.0 - h * c]])
    if name == "rk4":
        z = h * jac
        return eye + z + z @ z / 2.0 + z @ z @ z / 6.0 + z @ z @ z @ z / 24.0
    return None


def _stable(name: str, h: float, mode: TopMode) -> bool:
    g = amplification(name, h, mode.omega, mode.damping_rate)
    return g is None or float(np.max(np.abs(np.linalg.eigvals(g)))) <= 1.0 + 1e-12


def stable_dt(model: Model, integrator: str, mode: TopMode | None = None) -> float:
    """Largest stable step of ``integrator`` for ``model``'s top mode, s (``inf`` if unbounded).

    0 when no step of at least ``1e-5 / max(omega, c)`` is stable (undamped explicit Euler: none is).
    """
    mode = top_mode(model) if mode is None else mode
    rate = max(mode.omega, mode.damping_rate)
    if rate == 0.0 or amplification(integrator, 1.0, 1.0, 0.0) is None:
        return math.inf
    # Probe far enough from h = 0 that growth is resolvable: undamped explicit Euler exceeds 1 by
    # (h omega)^2 / 2 = 5e-11 here, above the round-off tolerance of _stable (at 1e-9 it was 5e-19).
    lo = 1e-5 / rate
    if not _stable(integrator, lo, mode):
        return 0.0  # unstable at every step that matters, e.g. undamped explicit Euler
    hi = lo
    while _stable(integrator, hi, mode):
        hi *= 2.0
        if hi > 1e6 / rate:
            return math.inf
    lo = hi / 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _stable(integrator, mid, mode) else (lo, mid)
    return lo
