"""Physics layer: model, state, control, simulator, force terms, integrators, kernels, diagnostics, guard.

Pure functions over batched arrays ``(B, N, 3)``; no RNG, I/O or Gymnasium in here.
"""

from cavity_env.physics import adaptive, implicit  # noqa: F401  (registers adaptive_rk, implicit_euler)
from cavity_env.physics.contact import ContactLaw, Planes, ToolContact, Tools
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
from cavity_env.physics.guard import GuardLimits, unstable_mask
from cavity_env.physics.inspection import Inspection, inspect_state
from cavity_env.physics.integrators import INTEGRATORS, Dynamics, IntegrationError, make_integrator
from cavity_env.physics.model import Model, State, Terms
from cavity_env.physics.simulator import Control, Simulator, model_dynamics, step
from cavity_env.physics.stable_step import max_tool_speed, stable_dt, top_mode

__all__ = [
    "INTEGRATORS",
    "ContactLaw",
    "Control",
    "Dynamics",
    "GuardLimits",
    "Inspection",
    "IntegrationError",
    "Model",
    "Planes",
    "Simulator",
    "State",
    "Terms",
    "ToolContact",
    "Tools",
    "acceleration",
    "enclosed_volume",
    "inspect_state",
    "kinetic_energy",
    "make_integrator",
    "max_tool_speed",
    "model_dynamics",
    "momentum",
    "potential_energy",
    "shape_error",
    "stable_dt",
    "step",
    "top_mode",
    "total_energy",
    "total_force",
    "unstable_mask",
    "volume_ratio",
]
