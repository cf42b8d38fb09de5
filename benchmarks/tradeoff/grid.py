"""The study's grid: which meshes, materials, steps, precisions and MuJoCo runs a run measures."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from benchmarks.tradeoff.limits import LIMIT_CASES, LIMIT_STEPS, MUJOCO_LIMIT_CASES, MUJOCO_OURS, LimitsPlan

FRACTIONS = {
    "explicit_euler": (1.5, 1.0, 0.9, 0.5, 0.25, 0.1, 0.05),
    "semi_implicit_euler": (1.5, 1.0, 0.9, 0.5, 0.25, 0.1, 0.05),
    "rk4": (1.5, 1.2, 1.0, 0.9, 0.5, 0.25, 0.1),
}
"""Physics steps of the explicit schemes, as fractions of each one's own stable-step estimate."""

IMPLICIT_SUBSTEPS = (1, 2, 5, 10, 20, 40)
"""Implicit Euler steps per control period (20 ms down to 0.5 ms): it has no stability limit."""

ADAPTIVE_RTOLS = (1e-3, 1e-5, 1e-7)
"""Tolerances of the adaptive pair (atol = rtol * 1e-3 in m and m/s)."""

MUJOCO_FRACTIONS = {
    "mujoco_euler": (MUJOCO_OURS["mujoco_euler"], (1.5, 1.0, 0.5, 0.25)),
    "mujoco_implicitfast": (MUJOCO_OURS["mujoco_implicitfast"], (1.5, 1.0, 0.5)),
    "mujoco_rk4": (MUJOCO_OURS["mujoco_rk4"], (1.0, 0.5, 0.25)),
}
"""MuJoCo's integrators at fractions of the estimate of our corresponding scheme (same step as ours)."""

STIFFNESS = {"soft": 50.0, "stiff": 500.0, "very_stiff": 5000.0}
"""Surface stiffness ks of each level, N/m; the paper's material is "soft". ks_shape = ks / 10, and kd,
gamma scale with sqrt(ks / 50) so every level keeps the paper's damping ratios: a stiffer level is the
same motion, faster. (With the paper's damping at ks = 5000 the press buckles chaotically: two RK4 runs
at 26 and 52 us differed by 2 % of the motion, so no reference converges.)"""


@dataclass(frozen=True)
class Group:
    """One (mesh, stiffness) cell of the grid and what is run on it."""

    subdivisions: int
    stiffness: str
    fractions: Mapping[str, tuple[float, ...]]
    implicit_substeps: tuple[int, ...]
    adaptive_rtols: tuple[float, ...]
    float32_fractions: tuple[float, ...]
    mujoco: Mapping[str, tuple[str, tuple[float, ...]]]
    periods: tuple[int, int, int]
    """Press on, press off, reach control periods."""
    ref_fraction: float
    """Reference RK4 step as a fraction of the RK4 estimate (checked against twice that step)."""
    float32_integrators: tuple[str, ...] = ("explicit_euler", "semi_implicit_euler", "rk4")


@dataclass(frozen=True)
class Plan:
    """A whole run: the grid, the stability bisection, the speed meshes, the per-run budget."""

    groups: tuple[Group, ...]
    limits: LimitsPlan
    speed_subdivisions: tuple[int, ...]
    budget_s: float
    """A run projected to take more CPU seconds than this is stopped and shown as skipped."""


def _only(
    fractions: Mapping[str, tuple[float, ...]], keep: tuple[float, ...]
) -> dict[str, tuple[float, ...]]:
    return {k: tuple(f for f in v if f in keep) for k, v in fractions.items()}


def full_plan() -> Plan:
    """Full dt sweeps at 162 and 642 vertices, fewer points at 2562 and 10242 (cost); ~15 min."""
    groups = [
        Group(
            sub,
            level,
            FRACTIONS,
            IMPLICIT_SUBSTEPS,
            ADAPTIVE_RTOLS,
            (1.0, 0.5, 0.1),
            MUJOCO_FRACTIONS,
            (15, 15, 30),
            1 / 16,
        )
        for sub in (2, 3)
        for level in STIFFNESS
    ]
    mid = _only(FRACTIONS, (1.5, 1.0, 0.5, 0.25, 0.1))
    mj_mid = {k: (v[0], (1.0, 0.5)) for k, v in MUJOCO_FRACTIONS.items() if k != "mujoco_implicitfast"}
    groups.append(Group(4, "soft", mid, (2, 10), (1e-4,), (), mj_mid, (15, 15, 30), 1 / 8))
    fine = {"explicit_euler": (1.5, 0.5), "semi_implicit_euler": (1.5, 1.0, 0.5), "rk4": (1.5, 1.0)}
    groups.append(Group(5, "soft", fine, (2,), (), (), {}, (3, 2, 5), 1 / 4))
    limits = LimitsPlan(3, LIMIT_CASES, LIMIT_STEPS, MUJOCO_LIMIT_CASES, tuple(MUJOCO_OURS))
    return Plan(tuple(groups), limits, (2, 3, 4, 5), 12.0)


def quick_plan() -> Plan:
    """Seconds: the 42-vertex sphere, two steps per scheme, short workloads, one bisection case."""
    few = _only(FRACTIONS, (1.5, 0.5))
    mujoco = {k: (v[0], (1.0,)) for k, v in MUJOCO_FRACTIONS.items() if k != "mujoco_implicitfast"}
    group = Group(1, "soft", few, (1, 5), (1e-3,), (0.5,), mujoco, (3, 2, 4), 1 / 4)
    limits = LimitsPlan(1, LIMIT_CASES[1:2], 200, LIMIT_CASES[1:2], ("mujoco_euler",))
    return Plan((group,), limits, (1,), 3.0)
