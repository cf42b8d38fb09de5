"""Dormand-Prince 5(4) with error control, registered as ``"adaptive_rk"``.

Each call advances exactly ``dt`` through internal steps whose size the embedded 4th-order solution
controls (Hairer, Norsett & Wanner, *Solving ODEs I*, II.4). The 7th stage is the first stage of the
next internal step (FSAL), so an accepted step costs 6 force evaluations. FSAL is not carried from
one call to the next: a caller may change the state or the forces in between.

Error norm: for each environment, the RMS over all of x and v of
``err / (atol + rtol * max(|y_old|, |y_new|))``, componentwise (atol in m for x and m/s for v); the
step is accepted when the largest of these over the batch is <= 1. One step size for the whole
batch keeps batched environments in lockstep (a per-env size would desynchronise them); the price
is that every environment steps as finely as the hardest one.

The controller is ``h *= clip(safety * err^(-1/5), min_factor, max_factor)`` (no growth right after a
rejection). The step proposed at the end of one call starts the next call of the same object. More
than ``max_steps`` internal attempts in one call raise :class:`StepLimitError`, so a stiff or
diverging state can never loop forever; ``last_stats`` / ``total_stats`` report the work done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics.integrators import Dynamics, IntegrationError, IntegratorInfo, register

__all__ = ["AdaptiveRK", "AdaptiveStats", "StepLimitError"]

# Dormand-Prince 5(4) tableau: nodes C, stage matrix A (row s for stage s + 1), 5th-order weights B
# (= the last row of A: FSAL) and E = B - B*, the difference to the embedded 4th-order weights.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)


class StepLimitError(IntegrationError):
    """The adaptive integrator needed more than ``max_steps`` internal steps for one call."""


@dataclass
class AdaptiveStats:
    """Work done by the adaptive integrator."""

    accepted: int = 0
    """Accepted internal steps."""
    rejected: int = 0
    """Rejected internal steps (their error was above tolerance)."""
    evaluations: int = 0
    """Acceleration evaluations (force calls), each over the whole batch."""


class AdaptiveRK:
    """Dormand-Prince 5(4); call as ``integrator(dynamics, x, v, dt) -> (x, v)``."""

    def __init__(
        self,
        rtol: float = 1e-6,
        atol: float = 1e-9,
        safety: float = 0.9,
        min_factor: float = 0.2,
        max_factor: float = 5.0,
        max_steps: int = 10_000,
        first_step: float | None = None,
    ) -> None:
        checks: dict[str, tuple[float | None, bool]] = {
            "rtol": (rtol, rtol >= 0.0),
            "atol": (atol, atol >= 0.0 and rtol + atol > 0.0),
            "safety": (safety, 0.0 < safety < 1.0),
            "min_factor": (min_factor, 0.0 < min_factor < 1.0),
            "max_factor": (max_factor, max_factor > 1.0),
            "max_steps": (max_steps, max_steps >= 1),
            "first_step": (first_step, first_step is None or first_step > 0.0),
        }
        for name, (value, ok) in checks.items():
            if value is not None and not (ok and math.isfinite(value)):
                raise ValueError(f"adaptive_rk: {name} = {value!r} is out of range")
        self.rtol, self.atol, self.safety = float(rtol), float(atol), float(safety)
        self.min_factor, self.max_factor = float(min_factor), float(max_factor)
        self.max_steps = int(max_steps)
        self.next_step = first_step
        """Internal step the next call starts with, s (None: try the whole ``dt``)."""
        self.last_stats = AdaptiveStats()
        """Work of the last call."""
        self.total_stats = AdaptiveStats()
        """Work of every call of this object."""

    def _error(
        self, x: FloatArray, v: FloatArray, xn: FloatArray, vn: FloatArray, ex: FloatArray, ev: FloatArray
    ) -> float:
        """Largest per-environment RMS scaled error (see the module docstring)."""
        with np.errstate(over="ignore", invalid="ignore"):
            sx = self.atol + self.rtol * np.maximum(np.abs(x), np.abs(xn))
            sv = self.atol + self.rtol * np.maximum(np.abs(v), np.abs(vn))
            total = np.einsum("bnk->b", (ex / sx) ** 2) + np.einsum("bnk->b", (ev / sv) ** 2)
            per_env = np.sqrt(total / (2 * x[0].size))
        worst = float(np.max(per_env))
        return worst if math.isfinite(worst) else math.inf

    def __call__(
        self, dynamics: Dynamics, x: FloatArray, v: FloatArray, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        """Advance every environment of ``(x, v)`` (B, N, 3) by exactly ``dt`` s."""
        stats = AdaptiveStats()
        t, t_end = 0.0, float(dt)
        h = min(t_end, self.next_step or t_end)
        kx0, kv0 = v, dynamics.accel(x, v, 0.0)
        stats.evaluations += 1
        rejected_last = False
        while True:
            if stats.accepted + stats.rejected >= self.max_steps:
                self._record(stats)
                raise StepLimitError(
                    f"adaptive_rk: {self.max_steps} internal steps did not cover dt = {dt:g} s "
                    f"(reached t = {t:g} s, step {h:.3g} s; rtol={self.rtol:g}, atol={self.atol:g}): "
                    "the state is stiff or diverging; raise max_steps, loosen the tolerance or use "
                    "implicit_euler"
                )
            # Land exactly on t_end; stretch a step by up to 1 % rather than leave a sliver behind.
            last = t + 1.01 * h >= t_end
            step = t_end - t if last else h
            kx, kv = [kx0], [kv0]
            for s in range(1, 7):
                xs, vs = x, v
                for a, bx, bv in zip(_A[s], kx, kv, strict=True):
                    if a != 0.0:
                        xs = xs + (step * a) * bx
                        vs = vs + (step * a) * bv
                kx.append(vs)
                kv.append(dynamics.accel(xs, vs, t + _C[s] * step))  # stage s at its node
            # Row 6 of A holds the 5th-order weights: (xs, vs) is the new state, stage 7 its derivative.
            stats.evaluations += 6
            ex = sum((step * e) * k for e, k in zip(_E, kx, strict=True) if e != 0.0)
            ev = sum((step * e) * k for e, k in zip(_E, kv, strict=True) if e != 0.0)
            err = self._error(x, v, xs, vs, np.asarray(ex), np.asarray(ev))
            if err <= 1.0:
                factor = self.max_factor if err == 0.0 else self.safety * err**-0.2
                factor = min(1.0 if rejected_last else self.max_factor, max(self.min_factor, factor))
                stats.accepted += 1
                x, v, kx0, kv0 = xs, vs, kx[6], kv[6]
                rejected_last = False
                if last:
                    # A step clipped to land on t_end says little about the next call's size.
                    self.next_step = max(h, step * factor) if step < h else step * factor
                    break
                t += step
                h = step * factor
            else:
                factor = self.safety * err**-0.2 if math.isfinite(err) else self.min_factor
                h = step * max(self.min_factor, min(factor, 1.0))
                stats.rejected += 1
                rejected_last = True
        self._record(stats)
        return x, v

    def _record(self, stats: AdaptiveStats) -> None:
        self.last_stats = stats
        self.total_stats.accepted += stats.accepted
        self.total_stats.rejected += stats.rejected
        self.total_stats.evaluations += stats.evaluations


register(
    "adaptive_rk",
    IntegratorInfo(
        AdaptiveRK,
        order=5,
        explicit=True,
        kernel=False,
        options=("rtol", "atol", "safety", "min_factor", "max_factor", "max_steps", "first_step"),
    ),
)
