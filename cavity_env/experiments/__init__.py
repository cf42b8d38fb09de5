"""Experiments over the physics and scene layers: the paper's press-release test and its studies.

Pure computation returning dataclasses (summary figures in :mod:`cavity_env.experiments.summary`).
Figures live in :mod:`cavity_env.experiments.plots` (matplotlib, imported only when drawing), tables
and files in :mod:`cavity_env.experiments.report`.
"""

from cavity_env.experiments.press_release import (
    PLAIN,
    SHAPE_PRESERVING,
    VARIANTS,
    PressReleaseResult,
    PressSetup,
    Trace,
    press_setup,
    run_model,
    run_press_release,
)
from cavity_env.experiments.studies import (
    CriticalForce,
    IntegratorStudy,
    SweepResult,
    bisect_critical,
    force_sweep,
    integrator_study,
    registered_integrators,
)
from cavity_env.experiments.summary import RECOVERY_THRESHOLD, Summary, recovery_time, summarize

__all__ = [
    "PLAIN",
    "RECOVERY_THRESHOLD",
    "SHAPE_PRESERVING",
    "VARIANTS",
    "CriticalForce",
    "IntegratorStudy",
    "PressReleaseResult",
    "PressSetup",
    "Summary",
    "SweepResult",
    "Trace",
    "bisect_critical",
    "force_sweep",
    "integrator_study",
    "press_setup",
    "recovery_time",
    "registered_integrators",
    "run_model",
    "run_press_release",
    "summarize",
]
