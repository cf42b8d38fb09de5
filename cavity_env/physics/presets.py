"""Named speed/accuracy presets: an integrator and a step rule, measured by ``benchmarks/tradeoff.py``.

A preset names an integrator and a fraction of that integrator's stable-step estimate
(:func:`~cavity_env.physics.stable_step.stable_dt`) for the model at hand. :func:`resolve_preset` turns
it into a step for a given control period: the fewest equal physics steps, each no longer than the
fraction times the estimate, that fill the period exactly. So the control period (what an agent sees)
never changes; only how finely it is simulated. Because the step follows the model's own estimate,
the same preset stays stable and keeps its accuracy across mesh sizes, stiffness and mass.

With contact (a model with tools or planes) nothing changes in the rule: the estimate already holds the
contact law's stiffness and damping at its reference penetration, and the regularised friction's
damper ``mu f_n / v_eps`` (:mod:`cavity_env.physics.stable_step`), so a preset takes a shorter step on a
stiff contact or a sharp friction law - more substeps per control period, never a step past the
contact's own limit (``tests/stability/test_presets_contact.py``). The errors quoted below were measured
without contact; ``docs/tradeoff.md`` gives the contact study's penetration and force errors.

The figures quoted for each preset are the study's (``benchmarks/results/tradeoff.md``, made by
``python -m benchmarks.tradeoff``, 2 cores): *error* is the largest RMS vertex distance to a converged
RK4 reference over the run, divided by the largest RMS displacement from rest (0.01 = 1 % of the
motion), worst over every cell where that step was run (162 and 642 vertices at ks = 50, 500 and 5000
N/m, plus 2562 for RK4) and both workloads (the paper's press-release and a CavityReach-like episode);
*cost* is CPU seconds of stepping per simulated second on one core (the kernel is serial for one
environment).

| preset | integrator | step | worst error | cost, 162 vertices | cost, 642 vertices |
|---|---|---|---|---|---|
| fast | semi_implicit_euler | <= 0.9 x estimate | 9.2 % | 0.0029 s/s | 0.023 s/s |
| balanced | rk4 | <= 0.5 x estimate | 0.093 % | 0.0090 s/s | 0.079 s/s |
| accurate | rk4 | <= 0.25 x estimate | 0.006 % | 0.017 s/s | 0.16 s/s |

(Costs: mean of the two workloads; the shared machine's noise on them is about +-25 %.)

Each is the cheapest kernel scheme and fraction whose worst error met a target (10 %, 1 %, 0.01 %).
Every preset keeps at least 10 % below the estimate, because the estimate linearises the model at
rest: a deformation large enough to stiffen it (strain of order one) can raise the top frequency past
the step. Far past it a run blows up and the guard flags it; just past it a run can stay finite but
wrong for a while (the study: RK4 at 1.14-1.19 x the estimate, unflagged for 0.6 s, 200-300 % off).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

from cavity_env.physics.model import Model
from cavity_env.physics.stable_step import TopMode, stable_dt, top_mode

PresetName = Literal["fast", "balanced", "accurate"]


@dataclass(frozen=True)
class Preset:
    """An integrator and its physics step as a fraction of the model's stable-step estimate."""

    name: str
    integrator: str
    """Registry name of the integrator."""
    fraction: float
    """Physics step over the integrator's stable-step estimate (an upper bound: steps divide the period)."""
    worst_error: float
    """Measured worst relative trajectory error (see the module docstring)."""
    cost_s_per_sim_s: float
    """Measured CPU seconds per simulated second on the 642-vertex sphere (paper material)."""
    summary: str
    """One line for users: what it is for."""
    options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    """Integrator options."""


PRESETS: dict[str, Preset] = {
    "fast": Preset(
        "fast",
        "semi_implicit_euler",
        0.9,
        worst_error=0.092,
        cost_s_per_sim_s=0.023,
        summary="Training throughput: symplectic Euler near its limit; at most ~9 % off the converged motion",
    ),
    "balanced": Preset(
        "balanced",
        "rk4",
        0.5,
        worst_error=9.3e-4,
        cost_s_per_sim_s=0.079,
        summary="The paper's RK4 at half its limit: under 0.1 % off, at about 3x the cost of fast.",
    ),
    "accurate": Preset(
        "accurate",
        "rk4",
        0.25,
        worst_error=6.0e-5,
        cost_s_per_sim_s=0.16,
        summary="Reference-quality RK4 for evaluation and figures: < 1e-4 off, about 6x the cost of fast.",
    ),
}
"""The presets by name."""


@dataclass(frozen=True)
class ResolvedStep:
    """What a preset means for one model and control period."""

    integrator: str
    dt_s: float
    """Physics step, s."""
    substeps: int
    """Physics steps per control period (``dt_s * substeps`` = the control period)."""
    estimate_s: float
    """The integrator's stable-step estimate for the model, s (inf if unbounded)."""
    options: Mapping[str, Any]


def resolve_preset(
    preset: str | Preset, model: Model, control_dt_s: float, mode: TopMode | None = None
) -> ResolvedStep:
    """The integrator and step of ``preset`` for ``model`` with a control period of ``control_dt_s`` s.

    Raises ``ValueError`` for an unknown preset name, a non-positive period, or a model for which the
    preset's integrator has no stable step at all.
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"preset {preset!r} is not one of {sorted(PRESETS)}")
        preset = PRESETS[preset]
    if not (math.isfinite(control_dt_s) and control_dt_s > 0.0):
        raise ValueError(f"control_dt_s: {control_dt_s!r} must be finite and > 0")
    mode = top_mode(model) if mode is None else mode
    estimate = stable_dt(model, preset.integrator, mode)
    if estimate == 0.0:
        raise ValueError(f"preset {preset.name!r}: {preset.integrator} has no stable step for this model")
    target = preset.fraction * estimate
    # The fewest steps with control_dt_s / n <= target; the tolerance keeps an exact fit at n, not n + 1.
    substeps = 1 if math.isinf(target) else max(1, math.ceil(control_dt_s / target * (1.0 - 1e-12)))
    return ResolvedStep(
        preset.integrator, control_dt_s / substeps, substeps, estimate, MappingProxyType(dict(preset.options))
    )
