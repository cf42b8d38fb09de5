"""Physics layer: the frozen model, force terms, integrators, fast kernels, diagnostics, stability.

Pure functions over batched arrays ``(B, N, 3)``; no RNG, I/O or Gymnasium in here.
"""

from cavity_env.physics import adaptive, implicit  # noqa: F401  (registers adaptive_rk, implicit_euler)
from cavity_env.physics.diagnostics import (
    enclosed_volume,
    kinetic_energy,
    momentum,
    potential_energy,
    shape_error,
    total_energy,
    volume_ratio,
)
from cavity_env.physics.forces import acceleration, total_force
from cavity_env.physics.integrators import INTEGRATORS, Dynamics, make_integrator
from cavity_env.physics.model import Model, State, Terms
from cavity_env.physics.simulate import model_dynamics, step
from cavity_env.physics.stability import GuardLimits, stable_dt, top_mode, unstable_mask
from cavity_env.physics.summary import StateSummary, state_summary

__all__ = [
    "INTEGRATORS",
    "Dynamics",
    "GuardLimits",
    "Model",
    "State",
    "StateSummary",
    "Terms",
    "acceleration",
    "enclosed_volume",
    "kinetic_energy",
    "make_integrator",
    "model_dynamics",
    "momentum",
    "potential_energy",
    "shape_error",
    "stable_dt",
    "state_summary",
    "step",
    "top_mode",
    "total_energy",
    "total_force",
    "unstable_mask",
    "volume_ratio",
]
