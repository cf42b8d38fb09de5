"""The stable-step estimate: the largest step each integrator takes on the model without growing.

The estimate linearises the model at rest (or, :func:`deformed_top_mode`, at any state), finds its
highest mode (angular frequency ``omega_max``
of the mass-weighted stiffness, with that mode's damping rate ``c``) and returns the largest step
``h`` for which the integrator's amplification matrix on ``q'' + c q' + omega^2 q = 0`` has spectral
radius <= 1. The guard flags environments whose state is non-finite or blown up; it never clamps or
repairs anything.

Deformed states. A held press stretches springs, and a stretched spring's transverse stiffness
``ks (1 - r / L)`` adds to the axial one, so the highest mode of a deformed organ can be stiffer than
at rest: measured from a 15 % squash, the stable limit fell to 0.94x the rest estimate for the damped
stomach with RK4 and to 0.59-0.92x for undamped semi-implicit Euler. :func:`deformed_top_mode`
linearises at a given state (the exact force Jacobians of :mod:`cavity_env.physics.jacobians`, contact
excluded), :func:`stable_dt_at` gives that state's limit, and :data:`DEFORMED_MARGIN` is the share of
the rest estimate that :func:`cavity_env.scene.build_scene` accepts (``tests/stability/
test_deformed.py`` drives every shipped scene to its largest admissible deformation, its probes'
largest force held, at its own step, and checks both that it stays stable and that the step is within
the deformed state's limit).

Contact (a model with tools or planes) is one more spring at every free vertex, as
:func:`cavity_env.physics.contact.contact_stiffness` says: the law's effective stiffness
``e k delta^(e - 1)`` and damping at a stated reference penetration :func:`reference_penetration`
(the deepest the scene allows: by default the smallest tool radius, past which the tool's centre
has crossed the surface), added isotropically to each free vertex's stiffness and damping, once for
the tools' law and once for the planes' (a vertex may touch a tool and a plane at once). Isotropic
and at every vertex: an upper bound on any set of contacts with one tool contact and one plane
contact per vertex. The regularised friction is a damper too, ``mu f_n / v_eps`` at zero slip, and
a stiff one where ``v_eps`` is small: its most damped mode is checked beside the stiffest
(:attr:`TopMode.also`). :func:`max_tool_speed` states the speed up to which a tool cannot tunnel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from cavity_env.arrays import FloatArray
from cavity_env.physics.contact import ContactLaw, contact_damping, contact_stiffness
from cavity_env.physics.model import Model

PLANE_PENETRATION_EDGES = 0.25
"""Reference penetration of a model with planes and no tools, in mean rest edge lengths: a vertex a
quarter of an edge below a plane has visibly gone through it."""

TUNNEL_PENETRATION_FRACTION = 0.5
""":func:`max_tool_speed` stops a face within this fraction of the tool's radius (a margin of half a
radius before the tool's centre would reach the surface)."""

TUNNEL_STEP_FRACTION = 0.5
""":func:`max_tool_speed` lets a tool move at most this fraction of its radius per step (a quarter per
RK4 half-step), so every stage sees the contact build up."""


@dataclass(frozen=True)
class TopMode:
    """The model's highest mode at rest."""

    omega: float
    """Angular frequency, rad/s."""
    damping_rate: float
    """Modal damping rate c in ``q'' + c q' + omega^2 q = 0``, 1/s."""
    also: tuple[TopMode, ...] = ()
    """Further modes the step must keep stable too: with contact friction, the most damped mode."""

    @property
    def damping_ratio(self) -> float:
        """zeta = c / (2 omega)."""
        return self.damping_rate / (2.0 * self.omega) if self.omega > 0 else math.inf


def _edge_blocks(model: Model, coeff: float | FloatArray) -> sp.csr_matrix:
    """Assemble ``sum_e coeff_e u u^T`` edge blocks at rest into a (3N, 3N) Laplacian-like matrix
    (``coeff``: one float, or one per edge)."""
    p = model.rest_positions.astype(np.float64)
    i, j = model.edges[:, 0], model.edges[:, 1]
    d = p[i] - p[j]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    scale = coeff if isinstance(coeff, float) else np.asarray(coeff, dtype=np.float64)[:, None, None]
    blocks = scale * np.einsum("ek,el->ekl", u, u)  # (E, 3, 3)
    rows, cols, vals = [], [], []
    kk, ll = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    for a, b, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        rows.append((3 * a[:, None, None] + kk).ravel())
        cols.append((3 * b[:, None, None] + ll).ravel())
        vals.append((sign * blocks).ravel())
    n3 = 3 * model.n_vertices
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n3, n3))


def _vertex_diag(value: float | FloatArray, n3: int) -> sp.csr_matrix:
    """``value`` (one float, or one per vertex) on the diagonal of a (3N, 3N) matrix."""
    if isinstance(value, float):
        return value * sp.identity(n3, format="csr")
    return sp.diags(np.repeat(np.asarray(value, dtype=np.float64), 3), format="csr")


def reference_penetration(model: Model, max_penetration_m: float | None = None) -> float:
    """Penetration at which the stable-step estimate evaluates the contact stiffness, m.

    ``max_penetration_m`` if given; else the smallest tool radius (deeper, the tool's centre is past the
    surface: it has tunnelled); else, planes only, :data:`PLANE_PENETRATION_EDGES` mean rest edge lengths.
    """
    if max_penetration_m is not None:
        if not (math.isfinite(max_penetration_m) and max_penetration_m > 0.0):
            raise ValueError(f"max_penetration_m: {max_penetration_m!r} must be finite and > 0")
        return float(max_penetration_m)
    if model.tools is not None:
        return float(np.min(model.tools.radius_m))
    return PLANE_PENETRATION_EDGES * float(np.mean(model.rest_length))


def _laws(model: Model) -> list[ContactLaw]:
    return [x.law for x in (model.tools, model.planes) if x is not None]


def contact_coefficients(model: Model, max_penetration_m: float | None = None) -> tuple[float, float]:
    """Per-vertex contact stiffness (N/m) and damping (N s/m) the estimate adds, at the reference
    penetration: the sum over the tools' and the planes' laws of ``contact_stiffness`` and of
    ``contact_damping`` plus the friction's ``mu f_n / v_eps``. (0, 0) without contact."""
    if not model.has_contact:
        return 0.0, 0.0
    depth = reference_penetration(model, max_penetration_m)
    k = c = 0.0
    for law in _laws(model):
        k += float(contact_stiffness(law, depth))
        normal = law.stiffness * depth**law.exponent
        c += float(contact_damping(law, depth)) + law.friction * normal / law.slip_velocity
    return k, c


def _top_pair(a: sp.csr_matrix) -> tuple[float, NDArray[np.float64]]:
    """Largest eigenvalue of the symmetric ``a`` and its unit eigenvector."""
    if a.shape[0] <= 600:
        vals, vecs = np.linalg.eigh(a.toarray())
        return float(vals[-1]), vecs[:, -1]
    vals, vecs = spla.eigsh(a, k=1, which="LA", tol=1e-8)
    return float(vals[0]), vecs[:, 0]


def top_mode(model: Model, max_penetration_m: float | None = None, elastic_scale: float = 1.0) -> TopMode:
    """Highest mode of the model linearised at rest (free vertices only), contact included at the
    reference penetration (:func:`reference_penetration`; ``max_penetration_m`` overrides it).

    ``elastic_scale`` multiplies the springs' and the volume term's stiffness (not the contact's): what
    :func:`accepted_dt` uses to leave room for deformed states."""
    terms = model.terms
    n3 = 3 * model.n_vertices
    stiffness = sp.csr_matrix((n3, n3))
    damping = sp.csr_matrix((n3, n3))
    eye = sp.identity(n3, format="csr")
    if terms.surface_springs:
        stiffness = stiffness + elastic_scale * _edge_blocks(model, model.edge_ks)
        damping = damping + _edge_blocks(model, model.edge_kd)
    if terms.shape_springs:
        # The eq. 3 damping acts along dx only; taken as isotropic here (an upper bound on its rate).
        # Shape-matched anchors: their stiffness at rest is k (I - P), P the rigid modes' projector in
        # the k-weighted product, at most the fixed anchors' k I used here (an upper bound).
        stiffness = stiffness + elastic_scale * _vertex_diag(model.vertex_ks_shape, n3)
        damping = damping + _vertex_diag(model.vertex_kd_shape, n3)
    if terms.node_damping:
        damping = damping + _vertex_diag(model.vertex_gamma, n3)
    if terms.bending:
        from cavity_env.physics.jacobians import bending_stiffness

        stiffness = stiffness + elastic_scale * bending_stiffness(model)
    k_contact, c_contact = contact_coefficients(model, max_penetration_m)
    if model.has_contact:
        stiffness = stiffness + k_contact * eye
        damping = damping + c_contact * eye
    free = np.repeat(~np.asarray(model.pinned), 3)
    inv_sqrt_m = 1.0 / np.sqrt(np.repeat(model.mass.astype(np.float64), 3))[free]
    scale = sp.diags(inv_sqrt_m)
    a = scale @ stiffness[free][:, free] @ scale
    c = scale @ damping[free][:, free] @ scale
    if a.nnz == 0:
        return TopMode(omega=0.0, damping_rate=float(c.diagonal().max(initial=0.0)))
    lam, phi = _top_pair(a)
    volume_gain = 0.0
    if terms.volume and model.bulk_modulus_pa > 0.0:
        # The volume term adds a rank-1 stiffness K/V_t g g^T; its Rayleigh quotient on phi bounds it.
        from cavity_env.physics.forces import volume_gradient

        g = volume_gradient(model, model.rest_positions[None].astype(np.float64))[0].reshape(-1)[free]
        g = g * inv_sqrt_m
        volume_gain = elastic_scale * model.bulk_modulus_pa / model.target_volume * max(float(g @ g), 0.0)
    also: tuple[TopMode, ...] = ()
    if c_contact > 0.0:
        rate, psi = _top_pair(c)
        also = (TopMode(omega=math.sqrt(max(float(psi @ (a @ psi)) + volume_gain, 0.0)), damping_rate=rate),)
    lam = lam + volume_gain
    return TopMode(omega=math.sqrt(max(lam, 0.0)), damping_rate=float(phi @ (c @ phi)), also=also)


DEFORMED_MARGIN = 0.9
"""Room kept for the stiffening of deformed states: :func:`accepted_dt` (what ``build_scene``
accepts unless ``allow_unstable_dt``) is the stable step of the model whose elastic stiffness is
``1 / DEFORMED_MARGIN^2`` times its rest value, i.e. whose elastic modes are ``1 / DEFORMED_MARGIN``
times faster; contact stays at its reference penetration (already the deepest a scene allows). For a
model without contact and without damping that is ``DEFORMED_MARGIN`` times the rest estimate. The
shipped scenes use 0.13-0.81 of their rest estimates (the contact scenes 0.99, of an estimate whose
elastic part is small), and at their largest deformations their limits stay above 0.99x the rest
estimate (``tests/stability/test_deformed.py``). Not a guarantee for any deformation:
:func:`stable_dt_at` checks a given state."""


def accepted_dt(
    model: Model, integrator: str, mode: TopMode | None = None, max_penetration_m: float | None = None
) -> float:
    """The largest step a scene may take on ``model``, s: :func:`stable_dt` with the elastic stiffness
    raised by ``1 / DEFORMED_MARGIN^2`` (see there). ``mode``: the model's :func:`top_mode`, if known
    (without contact the raised mode is then that one, faster; with contact it is solved again)."""
    boost = 1.0 / DEFORMED_MARGIN**2
    mode = top_mode(model, max_penetration_m) if mode is None else mode
    if model.has_contact:
        raised = top_mode(model, max_penetration_m, elastic_scale=boost)
    else:
        raised = TopMode(omega=mode.omega / DEFORMED_MARGIN, damping_rate=mode.damping_rate, also=mode.also)
    rest = stable_dt(model, integrator, mode)
    return min(stable_dt(model, integrator, raised), rest)


def deformed_top_mode(model: Model, x: FloatArray, v: FloatArray | None = None) -> TopMode:
    """Highest mode of the model linearised at the state ``x`` (N, 3) (velocities ``v``, default 0):
    the top eigenpair of ``M^-1/2 K M^-1/2`` over the free vertices with ``K`` the symmetric part of
    ``-df/dx`` (exact: stretched springs' transverse stiffness in, compressed ones' negative one too;
    the volume term's rank-1 part included) and the damping rate of ``-df/dv`` on that mode.

    Contact is not linearised here (use :func:`top_mode`'s reference penetration for it); the anchors'
    own fit derivative is left out (the fixed-anchor blocks are an upper bound on it).
    """
    from cavity_env.physics.jacobians import force_jacobians

    x64 = np.asarray(x, dtype=np.float64)
    v64 = np.zeros_like(x64) if v is None else np.asarray(v, dtype=np.float64)
    jac = force_jacobians(model, x64, v64)
    stiffness = -0.5 * (jac.dfdx + jac.dfdx.T)
    damping = -0.5 * (jac.dfdv + jac.dfdv.T)
    free = np.repeat(~np.asarray(model.pinned), 3)
    inv_sqrt_m = 1.0 / np.sqrt(np.repeat(model.mass.astype(np.float64), 3))[free]
    scale = sp.diags(inv_sqrt_m)
    a = sp.csr_matrix(scale @ stiffness[free][:, free] @ scale)
    c = sp.csr_matrix(scale @ damping[free][:, free] @ scale)
    if jac.low_rank is not None:
        u, w = (arr[free] * inv_sqrt_m for arr in jac.low_rank)
        dense = a.toarray() - 0.5 * (np.outer(u, w) + np.outer(w, u))
        vals, vecs = np.linalg.eigh(dense)
        lam, phi = float(vals[-1]), vecs[:, -1]
    else:
        lam, phi = _top_pair(a)
    return TopMode(omega=math.sqrt(max(lam, 0.0)), damping_rate=float(phi @ (c @ phi)))


def stable_dt_at(model: Model, integrator: str, x: FloatArray, v: FloatArray | None = None) -> float:
    """Largest stable step of ``integrator`` for the model linearised at ``x`` (N, 3), s
    (:func:`deformed_top_mode`; as :func:`stable_dt` otherwise)."""
    return stable_dt(model, integrator, deformed_top_mode(model, x, v))


def max_tool_speed(model: Model, dt_s: float) -> float:
    """Speed up to which a tool cannot tunnel through a free part of the surface at step ``dt_s``, m/s.

    The smallest of, over the tools: the speed whose kinetic energy relative to the heaviest free face
    (a hit at its centre shares the force equally, so the face moves as one mass) the law absorbs
    before the penetration reaches :data:`TUNNEL_PENETRATION_FRACTION` of the radius,
    ``sqrt(2 k d^(e + 1) / ((e + 1) m_face))`` with ``d = fraction * r``; and the speed that moves the
    tool :data:`TUNNEL_STEP_FRACTION` of its radius per step. Springs only help (they resist the dent).
    The pinned region cannot move and stops nothing: a tool driven into it goes through at any speed.
    ``inf`` without tools.
    """
    if model.tools is None:
        return math.inf
    law = model.tools.law
    free_faces = ~np.any(np.asarray(model.pinned)[model.faces], axis=1)
    masses = model.mass.astype(np.float64)[model.faces].sum(axis=1)
    m_face = float(np.max(masses[free_faces])) if np.any(free_faces) else float(np.max(masses))
    out = math.inf
    for r in model.tools.radius_m:
        d = TUNNEL_PENETRATION_FRACTION * float(r)
        energy = 2.0 * law.stiffness * d ** (law.exponent + 1.0) / ((law.exponent + 1.0) * m_face)
        out = min(out, math.sqrt(energy), TUNNEL_STEP_FRACTION * float(r) / float(dt_s))
    return out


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
    ok = g is None or float(np.max(np.abs(np.linalg.eigvals(g)))) <= 1.0 + 1e-12
    return ok and all(_stable(name, h, other) for other in mode.also)


def stable_dt(
    model: Model, integrator: str, mode: TopMode | None = None, max_penetration_m: float | None = None
) -> float:
    """Largest stable step of ``integrator`` for ``model``'s top mode, s (``inf`` if unbounded).

    Contact included (see the module docstring; ``max_penetration_m`` as in :func:`top_mode`, used
    only when ``mode`` is not given). 0 when no step of at least ``1e-5 / max(omega, c)`` is stable
    (undamped explicit Euler: none is).
    """
    mode = top_mode(model, max_penetration_m) if mode is None else mode
    rate = max([mode.omega, mode.damping_rate, *(m for o in mode.also for m in (o.omega, o.damping_rate))])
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
