"""Linearised implicit (backward) Euler, Baraff-Witkin style, registered as ``"implicit_euler"``.

One step of ``h`` for each environment solves the backward-Euler system linearised at the current
state (one Newton iteration),

    (M - h dfdv - h^2 dfdx) dv = h (f + h dfdx v),      v += dv,  x += h v,

over the free degrees of freedom only: rows and columns of pinned vertices are decoupled and their
right-hand side is zero, so their velocity is left as it is (zero for a support). ``f`` is
``M a(x, v)`` from the dynamics (external forces included); the Jacobians come from
``dynamics.linearize`` (:mod:`cavity_env.physics.jacobians`), whose dense rank-1 volume part enters
through a LinearOperator (iterative solvers) or a Sherman-Morrison correction (direct solver).

``symmetric=True`` (default) uses the definite Jacobian approximation (see
:attr:`~cavity_env.physics.jacobians.Jacobians.definite_dfdx`): the system is then symmetric positive
definite at every step size and conjugate gradient applies. ``symmetric=False`` uses the exact
Jacobians, a non-symmetric system, solved by SuperLU (default) or GMRES. Either choice keeps
order 1. The exact system turns indefinite where springs are compressed (their transverse stiffness
is negative) and the step is large: GMRES with its Jacobi preconditioner then stalls, and the
linearised step itself can amplify the buckling mode (measured: a 42-vertex sphere at ks = 1e5,
5 % random displacement, 50x the RK4 limit, blew up with the exact Jacobians and decayed with the
definite ones). Use ``symmetric=False`` for accuracy at moderate steps, not for robustness.

Contact (tools, planes) has no Jacobian here: :class:`~cavity_env.physics.simulator.Simulator` refuses a
model with contact for this integrator (a documented limitation; the stiff contact spring would need its
``e k delta^(e - 1) n n^T`` blocks, and the feature switches make it only piecewise smooth).

A solve that fails or does not converge never returns its iterate: with ``on_failure="raise"`` it
raises :class:`SolverError`; with ``on_failure="nan"`` that environment's state becomes NaN, which
the divergence guard (:func:`cavity_env.physics.guard.unstable_mask`) flags so the env ends the
episode, and ``last_stats.failed`` marks it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cavity_env.arrays import FloatArray
from cavity_env.physics.integrators import Dynamics, IntegrationError, IntegratorInfo, register
from cavity_env.physics.jacobians import Jacobians

__all__ = ["ImplicitEuler", "ImplicitStats", "SolverError"]

SOLVERS = ("auto", "cg", "direct", "gmres")


class SolverError(IntegrationError):
    """The linear solve of an implicit step failed or did not converge."""


@dataclass
class ImplicitStats:
    """What the last call did, per environment."""

    iterations: list[int] = field(default_factory=list)
    """Krylov iterations per environment (0 for the direct solver)."""
    failed: list[bool] = field(default_factory=list)
    """True where the solve failed (only with ``on_failure="nan"``; otherwise it raised)."""


class _Counter:
    """Counts Krylov iterations through scipy's callback."""

    def __init__(self) -> None:
        self.n = 0

    def __call__(self, _: Any) -> None:
        self.n += 1


class ImplicitEuler:
    """Linearised backward Euler; call as ``integrator(dynamics, x, v, dt) -> (x, v)``."""

    def __init__(
        self,
        symmetric: bool = True,
        solver: str = "auto",
        tol: float = 1e-8,
        max_iter: int | None = None,
        restart: int = 100,
        on_failure: str = "raise",
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"implicit_euler: solver {solver!r} is not one of {list(SOLVERS)}")
        if solver == "cg" and not symmetric:
            raise ValueError("implicit_euler: solver 'cg' needs symmetric=True (the exact system is not SPD)")
        if not (np.isfinite(tol) and 0.0 < tol < 1.0):
            raise ValueError(f"implicit_euler: tol {tol!r} must be in (0, 1)")
        if max_iter is not None and max_iter < 1:
            raise ValueError(f"implicit_euler: max_iter {max_iter!r} must be >= 1")
        if restart < 1:
            raise ValueError(f"implicit_euler: restart {restart!r} must be >= 1")
        if on_failure not in ("raise", "nan"):
            raise ValueError(f"implicit_euler: on_failure {on_failure!r} is not 'raise' or 'nan'")
        self.symmetric = symmetric
        self.solver = ("cg" if symmetric else "direct") if solver == "auto" else solver
        self.tol = float(tol)
        self.max_iter = max_iter
        self.restart = restart
        self.on_failure = on_failure
        self.last_stats = ImplicitStats()

    def __call__(
        self, dynamics: Dynamics, x: FloatArray, v: FloatArray, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        """Advance every environment of ``(x, v)`` (B, N, 3) by one step ``dt`` s."""
        if dynamics.linearize is None or dynamics.mass is None or dynamics.inv_mass is None:
            raise ValueError("implicit_euler: the dynamics must provide linearize, mass and inv_mass")
        h = float(dt)
        fixed_nodes = ~(np.asarray(dynamics.inv_mass) > 0.0)
        free = np.repeat(~fixed_nodes, 3).astype(np.float64)  # 1 at free DOFs, 0 at pinned ones
        node_mass = np.asarray(dynamics.mass, dtype=np.float64)
        mass = np.repeat(node_mass, 3)
        force = np.asarray(dynamics.accel(x, v, 0.0), dtype=np.float64) * node_mass[:, None]
        x_new, v_new = x.copy(), v.copy()
        stats = ImplicitStats()
        for b in range(x.shape[0]):
            jac = dynamics.linearize(x, v, b)
            system = jac.system_matrix(h, node_mass, fixed_nodes, definite=self.symmetric)
            try:
                dv, iters = self._solve(jac, system, mass, free, force[b].reshape(-1), v[b].reshape(-1), h, b)
            except SolverError:
                if self.on_failure == "raise":
                    raise
                x_new[b], v_new[b] = np.nan, np.nan
                stats.iterations.append(-1)
                stats.failed.append(True)
                continue
            v_new[b] = v[b] + dv.reshape(v[b].shape)
            x_new[b] = x[b] + h * v_new[b]
            stats.iterations.append(iters)
            stats.failed.append(False)
        self.last_stats = stats
        return x_new, v_new

    def _solve(
        self,
        jac: Jacobians,
        system: sp.csr_matrix,
        mass: FloatArray,
        free: FloatArray,
        force: FloatArray,
        v_flat: FloatArray,
        h: float,
        b: int,
    ) -> tuple[FloatArray, int]:
        """Solve for dv (3N,) of environment ``b``, zero at pinned DOFs; returns (dv, iterations)."""
        dfdx = jac.definite_dfdx if self.symmetric else jac.dfdx
        v64 = np.asarray(v_flat, dtype=np.float64)
        rhs_x = np.asarray(dfdx @ v64)
        low = jac.low_rank
        if low is not None:
            rhs_x = rhs_x + low[0] * float(low[1] @ v64)
        rhs = h * (force + h * rhs_x) * free
        # The rank-1 volume part -h^2 u w^T of the system, decoupled from pinned DOFs like the rest.
        lr = None if low is None else (-(h * h) * low[0] * free, low[1] * free)
        if not np.all(np.isfinite(rhs)) or not np.all(np.isfinite(system.data)):
            raise SolverError(f"implicit_euler: environment {b}: non-finite system (state already diverged)")
        if self.solver == "direct":
            return self._direct(system, lr, rhs, b), 0
        return self._krylov(system, lr, rhs, mass, b)

    def _direct(
        self, system: sp.csr_matrix, lr: tuple[FloatArray, FloatArray] | None, rhs: FloatArray, b: int
    ) -> FloatArray:
        """SuperLU, with Sherman-Morrison for the rank-1 part."""
        try:
            lu = spla.splu(system.tocsc())
        except RuntimeError as err:  # SuperLU reports an exactly singular matrix this way
            raise SolverError(f"implicit_euler: environment {b}: direct solve failed: {err}") from err
        dv = lu.solve(rhs)
        if lr is not None:
            a, w = lr
            z = lu.solve(a)
            denom = 1.0 + float(w @ z)
            if not abs(denom) > 1e-14:
                raise SolverError(f"implicit_euler: environment {b}: singular rank-1 update ({denom:.3g})")
            dv = dv - z * (float(w @ dv) / denom)
        if not np.all(np.isfinite(dv)):
            raise SolverError(f"implicit_euler: environment {b}: direct solve gave a non-finite result")
        return np.asarray(dv)

    def _krylov(
        self,
        system: sp.csr_matrix,
        lr: tuple[FloatArray, FloatArray] | None,
        rhs: FloatArray,
        mass: FloatArray,
        b: int,
    ) -> tuple[FloatArray, int]:
        """CG or GMRES with a Jacobi preconditioner, started from the explicit guess ``M^-1 rhs``."""
        diag = system.diagonal()
        operator: Any = system
        if lr is not None:
            a, w = lr
            diag = diag + a * w

            def apply(y: FloatArray) -> FloatArray:
                return np.asarray(system @ y) + a * float(w @ y)

            operator = spla.LinearOperator(system.shape, matvec=apply, dtype=np.float64)
        safe = np.where(np.abs(diag) > 0.0, diag, 1.0)
        precond = spla.LinearOperator(system.shape, matvec=lambda y: y / safe, dtype=np.float64)
        counter = _Counter()
        max_iter = self.max_iter if self.max_iter is not None else max(10 * system.shape[0], 100)
        x0 = rhs / mass
        if self.solver == "cg":
            dv, info = spla.cg(
                operator, rhs, x0=x0, rtol=self.tol, atol=0.0, maxiter=max_iter, M=precond, callback=counter
            )
        else:
            dv, info = spla.gmres(
                operator,
                rhs,
                x0=x0,
                rtol=self.tol,
                atol=0.0,
                restart=self.restart,
                maxiter=-(-max_iter // self.restart),  # scipy counts restart cycles
                M=precond,
                callback=counter,
                callback_type="pr_norm",
            )
        if info != 0 or not np.all(np.isfinite(dv)):
            why = f"did not converge in {counter.n} iterations" if info > 0 else f"failed (info={info})"
            raise SolverError(f"implicit_euler: environment {b}: {self.solver} {why} (tol={self.tol:g})")
        return np.asarray(dv), counter.n


register(
    "implicit_euler",
    IntegratorInfo(
        ImplicitEuler,
        order=1,
        explicit=False,
        kernel=False,
        options=("symmetric", "solver", "tol", "max_iter", "restart", "on_failure"),
    ),
)
