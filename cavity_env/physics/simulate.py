"""Advance a batched state: one entry point over every integrator and both backends.

``backend="numpy"`` runs the plain reference (:mod:`cavity_env.physics.forces` through a generic
integrator); ``backend="numba"`` runs the fused fast kernel (:mod:`cavity_env.physics.kernels`), which
implements the fixed-step explicit schemes; ``"auto"`` picks the kernel wherever it exists.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cavity_env.physics.forces import acceleration
from cavity_env.physics.integrators import (
    DEFAULT_INTEGRATOR,
    INTEGRATORS,
    Dynamics,
    Integrator,
    make_integrator,
)
from cavity_env.physics.model import FloatArray, Model, State

BACKENDS = ("auto", "numpy", "numba")


def model_dynamics(model: Model, f_ext: FloatArray | None = None) -> Dynamics:
    """The model as a :class:`Dynamics` with external forces ``f_ext`` held constant."""

    def accel(x: FloatArray, v: FloatArray) -> FloatArray:
        return acceleration(model, x, v, f_ext)

    def linearize(x: FloatArray, v: FloatArray, b: int) -> Any:
        from cavity_env.physics.jacobians import force_jacobians

        return force_jacobians(model, x[b], v[b])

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
    """Advance ``state`` by ``substeps`` steps of ``dt`` s with external forces ``f_ext`` (B, N, 3) N.

    ``integrator`` is a registry name or an integrator instance from :func:`make_integrator` (an
    instance runs on the NumPy backend and keeps its own memory across calls, e.g. the adaptive step
    size and its statistics). Returns a new :class:`State`; the input is not modified.
    """
    if substeps < 1:
        raise ValueError(f"substeps: {substeps} must be >= 1")
    if not dt > 0.0:
        raise ValueError(f"dt: {dt!r} must be > 0")
    which = resolve_backend(integrator, backend) if isinstance(integrator, str) else "numpy"
    dtype = model.float_dtype
    x = np.array(state.x, dtype=dtype, order="C", copy=True)
    v = np.array(state.v, dtype=dtype, order="C", copy=True)
    f = None if f_ext is None else np.ascontiguousarray(np.broadcast_to(f_ext, x.shape), dtype=dtype)
    if which == "numba":
        from cavity_env.physics import kernels

        kernels.advance(model, x, v, f, float(dt), int(substeps), str(integrator))
        return State(x=x, v=v)
    if isinstance(integrator, str):
        advance = make_integrator(integrator, **(options or {}))
    elif options:
        raise ValueError("options: pass them to make_integrator when giving an integrator instance")
    else:
        advance = integrator
    dyn = model_dynamics(model, f)
    for _ in range(substeps):
        x, v = advance(dyn, x, v, float(dt))
    return State(x=x, v=v)
