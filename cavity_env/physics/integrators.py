"""Time integrators behind one signature, chosen by name.

An integrator advances ``(x, v)`` by one step ``dt`` of a second-order system ``x'' = a(x, v, t)``:
``integrator(dynamics, x, v, dt) -> (x, v)``. It knows no force term: the system is the
:class:`Dynamics` it is handed. Time is local to the step: each force evaluation passes its stage's
time since the start of the step (RK4: 0, h/2, h/2, h; the Euler schemes: 0; the adaptive pair: its
stage nodes; implicit Euler: 0), and :meth:`Dynamics.shifted` moves the origin, so a caller running
several steps of one advance hands step ``k`` the dynamics shifted by ``k h`` (what moves with time:
the kinematic tools' poses). Integrators that need more than accelerations (implicit Euler needs
the force Jacobians) find it on the same object. :func:`make_integrator` builds one by name from
:data:`INTEGRATORS`, with its options (e.g. the tolerance of the adaptive pair).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

from cavity_env.arrays import FloatArray


class IntegrationError(RuntimeError):
    """An integrator gave up on a step (a solver that failed, a step limit reached): for the caller,
    that environment diverged. Raised for the whole batch of the call; the caller isolates it."""


AccelFn = Callable[[FloatArray, FloatArray, float], FloatArray]
"""``a(x, v, t)``: accelerations (B, N, 3) from positions and velocities (B, N, 3) at time ``t``, s."""


def _takes_time(fn: Callable[..., Any]) -> bool:
    """Whether ``fn`` accepts a third positional argument (the time)."""
    try:
        params = list(inspect.signature(fn).parameters.values())
    except (TypeError, ValueError):  # no signature to read (some builtins): assume the current form
        return True
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) >= 3 or any(p.kind is p.VAR_POSITIONAL for p in params)


@dataclass(frozen=True)
class Dynamics:
    """A second-order system handed to an integrator.

    ``accel(x, v, t)`` takes the time since the start of the current step (or, after
    :meth:`shifted`, of the advance); an autonomous ``accel(x, v)`` of two arguments is accepted and
    wrapped, so systems written before time was passed keep working.
    """

    accel: AccelFn
    """Accelerations ``a(x, v, t)``, m/s^2; ``t`` in s."""
    linearize: Callable[[FloatArray, FloatArray, int], Any] | None = None
    """Optional ``linearize(x, v, b)``: force Jacobians of environment ``b`` (used by implicit Euler)."""
    mass: FloatArray | None = None
    """Lumped masses (N,), kg, with ``inv_mass`` 0 at pinned vertices (used by implicit Euler)."""
    inv_mass: FloatArray | None = None
    """1 / m at free vertices, 0 at pinned ones, (N,), 1/kg."""

    def __post_init__(self) -> None:
        if not _takes_time(self.accel):
            autonomous: Callable[[FloatArray, FloatArray], FloatArray] = self.accel  # type: ignore[assignment]

            def timed(x: FloatArray, v: FloatArray, t: float) -> FloatArray:
                return autonomous(x, v)

            object.__setattr__(self, "accel", timed)

    def shifted(self, t0: float) -> Dynamics:
        """The same system with its clock started at ``t0`` s: ``accel(x, v, t)`` reads ``t0 + t``.

        ``t0 = 0`` returns ``self``, so a single step sees exactly the times its integrator passes.
        """
        if t0 == 0.0:
            return self
        accel = self.accel

        def later(x: FloatArray, v: FloatArray, t: float) -> FloatArray:
            return accel(x, v, t0 + t)

        return replace(self, accel=later)


class Integrator(Protocol):
    """``integrator(dynamics, x, v, dt) -> (x, v)``."""

    def __call__(
        self, dynamics: Dynamics, x: FloatArray, v: FloatArray, dt: float
    ) -> tuple[FloatArray, FloatArray]: ...


def explicit_euler(
    dynamics: Dynamics, x: FloatArray, v: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Forward Euler: ``x += dt v``, ``v += dt a(x, v, 0)`` (both from the old state); order 1."""
    a = dynamics.accel(x, v, 0.0)
    return x + dt * v, v + dt * a


def semi_implicit_euler(
    dynamics: Dynamics, x: FloatArray, v: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Symplectic Euler: ``v += dt a(x, v, 0)`` first, then ``x += dt v_new``; order 1, symplectic."""
    v_new = v + dt * dynamics.accel(x, v, 0.0)
    return x + dt * v_new, v_new


def rk4(dynamics: Dynamics, x: FloatArray, v: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Classical 4th-order Runge-Kutta on the first-order system ``(x, v)' = (v, a)``, as in the paper.

    Stage times 0, h/2, h/2, h.
    """
    h = dt
    a1 = dynamics.accel(x, v, 0.0)
    x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
    a2 = dynamics.accel(x2, v2, 0.5 * h)
    x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
    a3 = dynamics.accel(x3, v3, 0.5 * h)
    x4, v4 = x + h * v3, v + h * a3
    a4 = dynamics.accel(x4, v4, h)
    x_new = x + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return x_new, v_new


@dataclass(frozen=True)
class IntegratorInfo:
    """What the registry knows about one integrator."""

    factory: Callable[..., Integrator]
    """Builds the integrator from its options."""
    order: int
    """Global order of accuracy."""
    explicit: bool
    """True if a step costs only force evaluations."""
    kernel: bool
    """True if the fast kernel implements it (fixed-step explicit schemes)."""
    options: tuple[str, ...] = ()
    """Names of the options ``factory`` accepts."""


def _fixed(fn: Integrator) -> Callable[..., Integrator]:
    def factory() -> Integrator:
        return fn

    return factory


INTEGRATORS: dict[str, IntegratorInfo] = {
    "explicit_euler": IntegratorInfo(_fixed(explicit_euler), order=1, explicit=True, kernel=True),
    "semi_implicit_euler": IntegratorInfo(_fixed(semi_implicit_euler), order=1, explicit=True, kernel=True),
    "rk4": IntegratorInfo(_fixed(rk4), order=4, explicit=True, kernel=True),
}
"""Integrators by name. ``rk4`` is the default, as in the paper."""

DEFAULT_INTEGRATOR = "rk4"


def register(name: str, info: IntegratorInfo) -> None:
    """Add an integrator to the registry (used by the modules that define the others)."""
    INTEGRATORS[name] = info


def make_integrator(name: str, **options: Any) -> Integrator:
    """Build the integrator ``name`` with ``options``; unknown names or options raise ``ValueError``."""
    if name not in INTEGRATORS:
        raise ValueError(f"integrator {name!r} is not one of {sorted(INTEGRATORS)}")
    info = INTEGRATORS[name]
    unknown = sorted(set(options) - set(info.options))
    if unknown:
        allowed = list(info.options) or "none"
        raise ValueError(f"integrator {name!r}: unknown option(s) {unknown}; allowed: {allowed}")
    return info.factory(**options)
