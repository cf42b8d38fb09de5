"""The :class:`Simulator`: a model bound once to its step settings; :class:`Control`: what acts on it.

Every caller that advances physics (the envs, goal settling, the experiments, the benchmarks) builds
one :class:`Simulator` from a model and its step settings (integrator and options, ``dt_s``,
``substeps``, backend) and then calls :meth:`Simulator.advance` with a :class:`Control` per control
period, and :meth:`Simulator.inspect` for the guard's verdict and the diagnostics. The simulator owns
the kernel's prepared arrays (:class:`cavity_env.physics.kernels.Prepared`); nothing is cached at
module level.

``backend="numpy"`` runs the plain reference (:mod:`cavity_env.physics.forces` through a generic
integrator); ``backend="numba"`` runs the fused fast kernel (:mod:`cavity_env.physics.kernels`), which
implements the fixed-step explicit schemes; ``"auto"`` picks the kernel wherever it exists.
:func:`step` is the one-call form for scripts and tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics.forces import acceleration
from cavity_env.physics.guard import DEFAULT_LIMITS, GuardLimits
from cavity_env.physics.inspection import Inspection, inspect_state
from cavity_env.physics.integrators import (
    DEFAULT_INTEGRATOR,
    INTEGRATORS,
    Dynamics,
    Integrator,
    make_integrator,
)
from cavity_env.physics.model import Model, State

if TYPE_CHECKING:
    from cavity_env.physics.kernels import Prepared

BACKENDS = ("auto", "numpy", "numba")


def model_dynamics(model: Model, f_ext: FloatArray | None = None, pattern: Any = None) -> Dynamics:
    """The model as a :class:`Dynamics` with external forces ``f_ext`` held constant.

    ``pattern``: the model's Jacobian block pattern (:func:`~cavity_env.physics.jacobians.block_pattern`)
    where the caller keeps one; else implicit Euler's linearisation builds it per call.
    """

    def accel(x: FloatArray, v: FloatArray) -> FloatArray:
        return acceleration(model, x, v, f_ext)

    def linearize(x: FloatArray, v: FloatArray, b: int) -> Any:
        from cavity_env.physics.jacobians import force_jacobians

        return force_jacobians(model, x[b], v[b], pattern)

    return Dynamics(accel=accel, linearize=linearize, mass=model.mass, inv_mass=model.inv_mass)


def resolve_backend(integrator: str, backend: str) -> str:
    """The backend that will actually run ``integrator`` ("numpy" or "numba")."""
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not one of {list(BACKENDS)}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator {integrator!r} is not one of {sorted(INTEGRATORS)}")
    has_kernel = INTEGRATORS[integrator].kernel
    if backend == "numba" and not has_kernel:
        raise ValueError(f"integrator {integrator!r} has no fast kernel; use backend='numpy' or 'auto'")
    if backend == "auto":
        return "numba" if has_kernel else "numpy"
    return backend


@dataclass(frozen=True)
class Control:
    """Everything applied to the body from outside during one :meth:`Simulator.advance`."""

    f_ext: FloatArray | None = None
    """External per-vertex forces held over the advance, (B, N, 3) (or broadcastable), N; None = none."""


NO_CONTROL = Control()
"""Nothing applied from outside."""


class Simulator:
    """A :class:`Model` bound to its step settings: ``advance(state, control)`` and ``inspect(state)``.

    ``integrator`` is a registry name (:data:`~cavity_env.physics.integrators.INTEGRATORS`) with its
    ``options``, or an integrator instance from :func:`make_integrator` (which runs on the NumPy
    backend and keeps its own memory across calls, e.g. the adaptive step size and its statistics). A
    named integrator starts afresh in every :meth:`advance`: control periods are independent calls.
    """

    def __init__(
        self,
        model: Model,
        *,
        dt_s: float,
        substeps: int = 1,
        integrator: str | Integrator = DEFAULT_INTEGRATOR,
        backend: str = "auto",
        options: dict[str, Any] | None = None,
        limits: GuardLimits = DEFAULT_LIMITS,
    ) -> None:
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps: {substeps!r} must be an int >= 1")
        if not float(dt_s) > 0.0:
            raise ValueError(f"dt: {dt_s!r} must be > 0")
        self.model = model
        self.dt_s = float(dt_s)
        self.substeps = int(substeps)
        self.options = dict(options or {})
        self.limits = limits
        if isinstance(integrator, str):
            self.backend = resolve_backend(integrator, backend)
            make_integrator(integrator, **self.options)  # refuse bad options now, not at the first step
            self.integrator_name = integrator
            self._instance: Integrator | None = None
        else:
            if self.options:
                raise ValueError("options: pass them to make_integrator when giving an integrator instance")
            self.backend = "numpy"
            self.integrator_name = getattr(integrator, "name", type(integrator).__name__)
            self._instance = integrator
        self._inspect_backend = "numpy" if backend == "numpy" else "auto"
        self._prepared: Prepared | None = None
        self._pattern: Any = None
        # Only implicit Euler linearises; an instance of it is recognised by its class.
        self._linearizes = self.integrator_name in ("implicit_euler", "ImplicitEuler")

    @property
    def prepared(self) -> Prepared:
        """The kernel's arrays for this model (built on first use; kept for the simulator's life)."""
        if self._prepared is None:
            from cavity_env.physics import kernels

            self._prepared = kernels.Prepared(self.model)
        return self._prepared

    @property
    def jacobian_pattern(self) -> Any:
        """The force Jacobians' block pattern (implicit Euler; built on first use, kept)."""
        if self._pattern is None:
            from cavity_env.physics.jacobians import block_pattern

            self._pattern = block_pattern(self.model)
        return self._pattern

    @property
    def control_dt_s(self) -> float:
        """Simulated time of one :meth:`advance`, ``dt_s * substeps``, s."""
        return self.dt_s * self.substeps

    def advance(self, state: State, control: Control = NO_CONTROL, substeps: int | None = None) -> State:
        """``state`` advanced by ``substeps`` (default: the bound count) steps under ``control``.

        Returns a new :class:`State`; the input is not modified.
        """
        n = self.substeps if substeps is None else int(substeps)
        if n < 1:
            raise ValueError(f"substeps: {substeps} must be >= 1")
        dtype = self.model.float_dtype
        x = np.array(state.x, dtype=dtype, order="C", copy=True)
        v = np.array(state.v, dtype=dtype, order="C", copy=True)
        f_ext = control.f_ext
        f = None if f_ext is None else np.ascontiguousarray(np.broadcast_to(f_ext, x.shape), dtype=dtype)
        if self.backend == "numba":
            from cavity_env.physics import kernels

            kernels.advance(self.prepared, x, v, f, self.dt_s, n, self.integrator_name)
            return State(x=x, v=v)
        integrate = self._instance or make_integrator(self.integrator_name, **self.options)
        dyn = model_dynamics(self.model, f, self.jacobian_pattern if self._linearizes else None)
        for _ in range(n):
            x, v = integrate(dyn, x, v, self.dt_s)
        return State(x=x, v=v)

    def inspect(self, state: State) -> Inspection:
        """The guard's verdict and the diagnostics of ``state`` (one pass, on this backend)."""
        prepared = None if self._inspect_backend == "numpy" else self.prepared
        return inspect_state(
            self.model, state.x, state.v, self.limits, backend=self._inspect_backend, prepared=prepared
        )


def step(
    model: Model,
    state: State,
    f_ext: FloatArray | None = None,
    dt: float = 1e-3,
    *,
    substeps: int = 1,
    integrator: str | Integrator = DEFAULT_INTEGRATOR,
    backend: str = "auto",
    options: dict[str, Any] | None = None,
) -> State:
    """Advance ``state`` by ``substeps`` steps of ``dt`` s under ``f_ext`` (B, N, 3) N, in one call.

    A :class:`Simulator` built for this call only: loops should build one and keep it.
    """
    sim = Simulator(
        model, dt_s=dt, substeps=substeps, integrator=integrator, backend=backend, options=options
    )
    return sim.advance(state, Control(f_ext))
