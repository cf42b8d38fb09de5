"""Advancing the model on torch: one control period (:func:`advance`), the tool sensor (:func:`sense`) and
the differentiable multi-period :func:`rollout` with gradient checkpointing.

The integrators are the registry's own (:data:`~cavity_env.physics.integrators.INTEGRATORS`): they
only add and scale their arguments, so the same ``rk4``, ``semi_implicit_euler`` and
``explicit_euler`` run on tensors unchanged, stage for stage as on the NumPy reference. Time is passed
as there: step ``k`` of a period runs from ``t = k dt``, and the tools sit at ``tool_position + t *
tool_velocity`` at each stage.

Memory: backpropagating through ``K`` periods of ``S`` steps keeps every stage's intermediates, which
grows as ``K S`` (an RK4 step of a 162-vertex sphere without contact keeps ~100 kB per environment).
``checkpoint_every = k`` wraps each run of ``k`` steps in :func:`torch.utils.checkpoint.checkpoint`,
which keeps only the state at the start of each run and recomputes the run during the backward pass:
memory ``~ K S / k`` states plus one run's graph, for about one extra forward pass of compute.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import torch
from torch.utils.checkpoint import checkpoint

from cavity_env.physics.integrators import INTEGRATORS, Dynamics
from cavity_env.physics.torch_backend.contact import TorchToolContact, tool_contact
from cavity_env.physics.torch_backend.forces import acceleration
from cavity_env.physics.torch_backend.model import TorchModel

Tensor = torch.Tensor

STEPPERS = tuple(name for name, info in INTEGRATORS.items() if info.kernel)
"""The integrators the torch backend runs: the fixed-step explicit schemes."""


def stepper(name: str) -> Callable[[Dynamics, Tensor, Tensor, float], tuple[Tensor, Tensor]]:
    """The registry's integrator ``name`` (one of :data:`STEPPERS`), typed for tensors."""
    if name not in STEPPERS:
        raise ValueError(
            f"integrator {name!r} has no torch path; the torch backend runs {list(STEPPERS)}"
            " (implicit_euler and adaptive_rk run on backend='numpy')"
        )
    return cast(Any, INTEGRATORS[name].factory())


def dynamics(
    tm: TorchModel,
    f_ext: Tensor | None = None,
    tool_position: Tensor | None = None,
    tool_velocity: Tensor | None = None,
) -> Dynamics:
    """The model as a :class:`~cavity_env.physics.integrators.Dynamics` over tensors.

    ``f_ext`` (B, N, 3), N, held constant; ``tool_position`` (B, T, 3), m, the tips at ``t = 0``,
    moving at ``tool_velocity`` (B, T, 3), m/s (None: at rest). A model with tools needs the position.
    """
    c = tm.contact
    if c is not None and c.tools is not None and tool_position is None:
        raise ValueError(f"the model has {c.tools.n_tools} tool(s): tool_position (B, T, 3), m, is required")
    if (c is None or c.tools is None) and (tool_position is not None or tool_velocity is not None):
        raise ValueError("tool_position/tool_velocity given, but the model has no tools (Model.tools)")
    p0 = tool_position
    tv = None if p0 is None else (torch.zeros_like(p0) if tool_velocity is None else tool_velocity)

    def accel(x: Tensor, v: Tensor, t: float) -> Tensor:
        tips = None if p0 is None or tv is None else (p0 if t == 0.0 else p0 + t * tv)
        return acceleration(tm, x, v, f_ext, tips, tv)

    return Dynamics(accel=cast(Any, accel))


def advance(
    tm: TorchModel,
    x: Tensor,
    v: Tensor,
    dt: float,
    substeps: int = 1,
    integrator: str = "rk4",
    f_ext: Tensor | None = None,
    tool_position: Tensor | None = None,
    tool_velocity: Tensor | None = None,
    checkpoint_every: int | None = None,
) -> tuple[Tensor, Tensor]:
    """``(x, v)`` (B, N, 3) advanced by ``substeps`` steps of ``dt`` s under one control period's
    ``f_ext`` (B, N, 3), N, and tools starting at ``tool_position`` (B, T, 3), m, moving at
    ``tool_velocity`` (B, T, 3), m/s. Differentiable in every tensor argument and in ``tm``'s
    parameters; ``checkpoint_every`` steps per checkpointed run (None: no checkpointing)."""
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps: {substeps!r} must be an int >= 1")
    if checkpoint_every is not None and (int(checkpoint_every) != checkpoint_every or checkpoint_every < 1):
        raise ValueError(f"checkpoint_every: {checkpoint_every!r} must be an int >= 1 or None")
    step = stepper(integrator)
    dyn = dynamics(tm, f_ext, tool_position, tool_velocity)

    def run(first: int, count: int, x: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        for k in range(first, first + count):
            x, v = step(dyn.shifted(k * dt), x, v, dt)
        return x, v

    every = substeps if checkpoint_every is None else int(checkpoint_every)
    grad = torch.is_grad_enabled()
    for first in range(0, substeps, every):
        count = min(every, substeps - first)
        if checkpoint_every is None or not grad:
            x, v = run(first, count, x, v)
        else:
            x, v = checkpoint(run, first, count, x, v, use_reentrant=False)
    return x, v


def sense(
    tm: TorchModel, x: Tensor, v: Tensor, tips: Tensor, tool_velocity: Tensor | None = None
) -> TorchToolContact:
    """The contact on each tool at state ``(x, v)`` with the tips at ``tips`` (B, T, 3), m, moving at
    ``tool_velocity`` (B, T, 3), m/s: ``tool_force`` (B, T, 3), N, ``tool_torque``, ``penetration``."""
    c = tm.contact
    if c is None or c.tools is None:
        raise ValueError("sense: the model has no tools")
    return tool_contact(c, x, v, tips, torch.zeros_like(tips) if tool_velocity is None else tool_velocity)


@dataclass(frozen=True)
class Rollout:
    """The trajectory of :func:`rollout`, K control periods of one batch; tensors in the graph."""

    x: Tensor
    """Positions at the start and after each period, (K + 1, B, N, 3), m."""
    v: Tensor
    """Velocities likewise, (K + 1, B, N, 3), m/s."""
    tool_force: Tensor | None
    """Net contact force on each tool at the end of each period, (K, B, T, 3), N (None without tools)."""


def _period(control: Tensor | None, k: int, name: str, periods: int) -> Tensor | None:
    if control is None:
        return None
    if control.shape[0] != periods:
        raise ValueError(f"{name}: leading dimension {control.shape[0]} is not the {periods} periods")
    return control[k]


def rollout(
    tm: TorchModel,
    x0: Tensor,
    v0: Tensor,
    dt: float,
    substeps: int,
    periods: int,
    *,
    integrator: str = "rk4",
    f_ext: Tensor | None = None,
    tool_position: Tensor | None = None,
    tool_velocity: Tensor | None = None,
    checkpoint_every: int | None = None,
) -> Rollout:
    """Run ``periods`` control periods of ``substeps`` steps of ``dt`` s from ``(x0, v0)`` (B, N, 3).

    Controls carry the period first: ``f_ext`` (K, B, N, 3), N (or broadcastable per period, e.g.
    (K, 1, N, 3)); ``tool_position`` (K, B, T, 3), m, the tips at the start of each period;
    ``tool_velocity`` (K, B, T, 3), m/s, held over it. Any of them, ``x0``, ``v0`` and the parameters
    of ``tm`` (:meth:`TorchModel.replace`) may require grad; any scalar of the result then
    backpropagates to them. ``checkpoint_every``: steps per checkpointed run (see the module).
    """
    if int(periods) != periods or periods < 1:
        raise ValueError(f"periods: {periods!r} must be an int >= 1")
    xs, vs, forces = [x0], [v0], []
    x, v = x0, v0
    for k in range(periods):
        f = _period(f_ext, k, "f_ext", periods)
        p = _period(tool_position, k, "tool_position", periods)
        tv = _period(tool_velocity, k, "tool_velocity", periods)
        f = None if f is None else f.expand_as(x)
        x, v = advance(tm, x, v, dt, substeps, integrator, f, p, tv, checkpoint_every)
        xs.append(x)
        vs.append(v)
        if p is not None:
            tips = p if tv is None else p + (substeps * dt) * tv
            forces.append(sense(tm, x, v, tips, tv).tool_force)
    return Rollout(torch.stack(xs), torch.stack(vs), torch.stack(forces) if forces else None)
