"""Gradient planners for the reach and tool tasks: the control whose settled response reaches the goal,
found by differentiating the scene's own goal settling on the torch backend.

Reach task (``CavityReach-v0``, force probes), :class:`GradientPlanner`. It knows what the
least-squares expert (:mod:`agents.expert`) knows - the observation and the scene - and decodes the
probe sites the same way; where the expert linearises the settled response by finite differences and
corrects it by shooting, this planner minimises the settled marker error directly: the gradient of
``|achieved(settle(a)) - desired|^2`` with respect to the action ``a`` comes by autograd through every
RK4 step of the settling (:func:`cavity_env.physics.torch_backend.advance`), and L-BFGS-B keeps ``a``
in the action box ([0, 1] for a push's normal component, [-1, 1] else). The env's action -> force map
is repeated here on tensors (push-only normal, friction disk), as it must be differentiable.

Tool task (``CavityToolReach-v0``, kinematic tools), :class:`ToolGradientPlanner`. It decodes each
tool's site from its start as the scripted expert does (:func:`agents.tool_expert.decode_tool_sites`)
and plans the held tip positions ``p`` (T, 3): the surface settled under tools slid from first touch
to ``p`` and held (the task's own goal recipe, :meth:`~cavity_env.envs.tools.ToolTask.draw_episodes`,
here in float64 on the torch backend, tool and plane contact included) should match the desired goal;
``|achieved(settle(p)) - desired|^2`` is minimised by L-BFGS-B on its autograd gradient, ``p`` kept in
the workspace. The env then drives each tool in a straight line to its planned tip at up to
``max_speed_m_s`` and holds it there (:meth:`ToolGradientPlanner.act`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.optimize import minimize

from agents.expert import decode_sites
from agents.tool_expert import decode_tool_sites, reporting_markers, tool_positions
from cavity_env.arrays import FloatArray, IntArray
from cavity_env.envs.task import Task
from cavity_env.envs.tools import ToolTask
from cavity_env.physics import probes as physics_probes
from cavity_env.physics.torch_backend import TorchModel, advance


@dataclass(frozen=True)
class GradientPlan:
    """The planner's plan for one episode."""

    action: FloatArray
    """Action to hold, (K * P,), float64, in [-1, 1]."""
    sites: IntArray
    """Probe site vertices decoded from the observation, (K,)."""
    predicted_error_m: float
    """RMS marker error of the settled response to ``action``, m."""
    evaluations: int
    """Settling simulations run, forward and backward."""


def action_to_forces(task: Task, frames: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Probe forces (..., K, 3), N, from actions (..., K * P) in [-1, 1] and contact frames
    (..., K, 3, 3): the env's map (:func:`cavity_env.physics.probes.action_to_forces`) on tensors,
    for one env (no leading axis) or a batch (B, ...)."""
    spec = task.scene.probes
    a = action.reshape(*frames.shape[:-2], task.components)
    if spec.mode == "push":
        f_n = spec.max_force_n * torch.clamp(a[..., 0], min=0.0)
        limit = spec.friction_coefficient * f_n
    else:
        f_n = spec.max_force_n * a[..., 0]
        limit = torch.full_like(f_n, spec.friction_coefficient * spec.max_force_n)
    force = -f_n[..., None] * frames[..., 0, :]
    if a.shape[-1] == 3:
        t = a[..., 1:]
        norm = torch.sqrt(t[..., 0] ** 2 + t[..., 1] ** 2)
        t = t / torch.clamp(norm, min=1.0)[..., None]
        ft = limit[..., None] * t
        force = force + ft[..., 0:1] * frames[..., 1, :] + ft[..., 1:2] * frames[..., 2, :]
    return force


class GradientPlanner:
    """Plans the held action by L-BFGS-B on the autograd gradient of the settled marker error."""

    def __init__(self, task: Task, max_evaluations: int = 30, tolerance_fraction: float = 0.05) -> None:
        self.task = task
        self.max_evaluations = int(max_evaluations)
        self.tolerance_m = float(tolerance_fraction) * task.scene.goal.success_threshold_m
        """Stops once the settled error is below this, m (the expert's tolerance)."""
        self.tm = TorchModel.from_model(task.geometry, dtype="float64")
        sim = task.scene.simulation
        self.dt_s, self.steps, self.integrator = sim.dt_s, task.settle_steps, sim.integrator
        self.markers = torch.as_tensor(np.asarray(task.markers), dtype=torch.long)
        self.marker_rest = torch.as_tensor(np.asarray(task.marker_rest, dtype=np.float64))

    def settled_error(
        self, action: torch.Tensor, frames: torch.Tensor, weights: torch.Tensor, desired: torch.Tensor
    ) -> torch.Tensor:
        """Sum of squared scaled marker errors after holding ``action`` from rest for the settling time."""
        forces = action_to_forces(self.task, frames, action)  # (K, 3)
        f_ext = (weights[:, :, None] * forces[:, None, :]).sum(0)[None]  # (1, N, 3)
        x0, v0 = self.tm.state(1)
        x, _ = advance(self.tm, x0, v0, self.dt_s, self.steps, self.integrator, f_ext)
        achieved = (x[0, self.markers] - self.marker_rest).reshape(-1) / self.task.length_scale_m
        return ((achieved - desired) ** 2).sum()

    def plan(self, observation: Any, desired_goal: Any) -> GradientPlan:
        """Plan the action for an episode from its first observation and desired goal (scaled, 3 M)."""
        task = self.task
        sites = decode_sites(task, observation)
        frames_np = physics_probes.contact_frames(task.normals, sites[None, :])[0]
        weights_np = physics_probes.patch_weights(
            task.geometry, sites[None, :], task.scene.probes.patch_radius_m
        )[0]
        frames, weights = torch.as_tensor(frames_np), torch.as_tensor(weights_np)
        desired = torch.as_tensor(np.asarray(desired_goal, dtype=np.float64))
        m = int(self.markers.shape[0])
        evaluations = 0

        def value_and_grad(a: FloatArray) -> tuple[float, FloatArray]:
            nonlocal evaluations
            evaluations += 1
            at = torch.tensor(a, dtype=torch.float64, requires_grad=True)
            loss = self.settled_error(at, frames, weights, desired)
            (grad,) = torch.autograd.grad(loss, [at])
            return float(loss.detach()), grad.numpy().astype(np.float64)

        def error_m(loss: float) -> float:
            return float(np.sqrt(loss / m)) * task.length_scale_m

        # Stop at the expert's tolerance: the loss below it is (tolerance / length scale)^2 M.
        start = np.zeros(task.action_dim)
        start[0 :: task.components] = 0.5
        stop = (self.tolerance_m / task.length_scale_m) ** 2 * m
        # A push's normal component acts only above 0 (the map clips it): its box is [0, 1], as in the
        # expert's solve. Over [-1, 0] its gradient is exactly zero, and a first step that lands there
        # stalls the fit at a dead point (measured: seed 3 of the benchmark, 1.1 mm, before this bound).
        bounds = [(-1.0, 1.0)] * task.action_dim
        if task.scene.probes.mode == "push":
            for k in range(task.n_probes):
                bounds[k * task.components] = (0.0, 1.0)

        def done(intermediate_result: Any) -> None:
            if intermediate_result.fun < stop:
                raise StopIteration  # scipy ends the fit and returns this iterate

        fit = minimize(
            value_and_grad,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxfun": self.max_evaluations, "ftol": 1e-12, "gtol": 1e-12},
            callback=done,
        )
        action = np.asarray(fit.x, dtype=np.float64)
        return GradientPlan(action, sites, error_m(float(fit.fun)), evaluations)


@dataclass(frozen=True)
class ToolPlan:
    """The tool planner's plan for one episode."""

    tip_position: FloatArray
    """Tip centres to drive the tools to and hold, (T, 3), float64, m."""
    sites: IntArray
    """Touch site of each tool decoded from the observation, (T,)."""
    predicted_error_m: float
    """RMS marker error of the surface settled under ``tip_position``, m."""
    evaluations: int
    """Settling simulations run, forward and backward."""


class ToolGradientPlanner:
    """Plans the held tip positions of the tool task by L-BFGS-B on the autograd gradient of the
    settled marker error (see the module docstring), then drives the tools there."""

    name = "gradient planner"

    def __init__(self, task: ToolTask, max_evaluations: int = 12, tolerance_fraction: float = 0.1) -> None:
        self.task = task
        self.max_evaluations = int(max_evaluations)
        self.tolerance_fraction = float(tolerance_fraction)
        """Stops once the settled error is below this fraction of the success bound of the goal (the
        smaller of ``success_threshold_m`` and ``success_fraction`` times the goal's RMS size)."""
        self.tm = TorchModel.from_model(task.geometry, dtype="float64")
        self.dt_s, self.steps, self.integrator = (
            task.scene.simulation.dt_s,
            task.settle_steps,
            task.scene.simulation.integrator,
        )
        self.approach_steps = max(1, self.steps // 2)
        """Steps of the slide from first touch to the held tip (the recipe's first half)."""
        self.markers = torch.as_tensor(np.asarray(task.markers), dtype=torch.long)
        self.marker_rest = torch.as_tensor(np.asarray(task.marker_rest, dtype=np.float64))
        self.marker_of = reporting_markers(task)
        self.plan_: ToolPlan | None = None

    def settled_error(self, tips: torch.Tensor, touch: torch.Tensor, desired: torch.Tensor) -> torch.Tensor:
        """Sum of squared scaled marker errors of the surface settled with the tools slid from ``touch``
        to ``tips`` (T, 3), m, over the first half of the settling and held there for the rest."""
        x, v = self.tm.state(1)
        speed = (tips - touch) / (self.approach_steps * self.dt_s)
        x, v = advance(
            self.tm, x, v, self.dt_s, self.approach_steps, self.integrator, None, touch[None], speed[None]
        )
        if self.steps > self.approach_steps:
            hold = self.steps - self.approach_steps
            x, v = advance(self.tm, x, v, self.dt_s, hold, self.integrator, None, tips[None], None)
        achieved = (x[0, self.markers] - self.marker_rest).reshape(-1) / self.task.length_scale_m
        return ((achieved - desired) ** 2).sum()

    def first_guess(self, sites: IntArray, desired_goal: FloatArray) -> FloatArray:
        """Tip centres (T, 3), m, that press each site as deep as its goal displaces it along the normal
        (the surface under a sphere tip follows it about one to one, as the expert's feedback assumes)."""
        task = self.task
        x_s, n_s = task.geometry.rest_positions[sites], task.normals[sites]
        goal = (
            np.asarray(desired_goal, np.float64).reshape(-1, 3)[self.marker_of[sites]] * task.length_scale_m
        )
        push = (goal * n_s).sum(axis=1)  # < 0: into the surface
        return x_s + n_s * (task.tools.radius_m + push)[:, None]

    def plan(self, observation: Any, desired_goal: Any) -> ToolPlan:
        """Plan the held tips for an episode from its first observation and desired goal (scaled, 3 M)."""
        task = self.task
        sites = decode_tool_sites(task, np.asarray(observation))
        x_s, n_s = task.geometry.rest_positions[sites], task.normals[sites]
        touch = torch.as_tensor(x_s + n_s * task.tools.radius_m)
        desired_np = np.asarray(desired_goal, dtype=np.float64)
        desired = torch.as_tensor(desired_np)
        m, scale = int(self.markers.shape[0]), task.length_scale_m
        start = self.first_guess(sites, desired_np)
        evaluations = 0

        def value_and_grad(u: FloatArray) -> tuple[float, FloatArray]:
            # u: the tips' offset from the first guess in length-scale units (an order-1 search space)
            nonlocal evaluations
            evaluations += 1
            ut = torch.tensor(u, dtype=torch.float64, requires_grad=True)
            tips = torch.as_tensor(start) + scale * ut.reshape(-1, 3)
            loss = self.settled_error(tips, touch, desired)
            (grad,) = torch.autograd.grad(loss, [ut])
            return float(loss.detach()), grad.numpy().astype(np.float64)

        goal = task.scene.goal
        bound = goal.success_threshold_m
        if goal.success_fraction > 0.0:
            bound = min(bound, goal.success_fraction * float(task.goal_size_m(desired_np)))
        stop = (self.tolerance_fraction * bound / scale) ** 2 * m
        low = (task.workspace[0] - start) / scale
        high = (task.workspace[1] - start) / scale
        bounds = list(zip(low.reshape(-1), high.reshape(-1), strict=True))

        def done(intermediate_result: Any) -> None:
            if intermediate_result.fun < stop:
                raise StopIteration  # scipy ends the fit and returns this iterate

        fit = minimize(
            value_and_grad,
            np.zeros(3 * task.n_tools),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxfun": self.max_evaluations, "ftol": 1e-14, "gtol": 1e-12},
            callback=done,
        )
        tips = start + scale * np.asarray(fit.x, dtype=np.float64).reshape(-1, 3)
        error = float(np.sqrt(float(fit.fun) / m)) * scale
        return ToolPlan(tips, sites, error, evaluations)

    def reset(self, obs: dict[str, np.ndarray], seed: int = 0) -> None:
        """Plan the episode from its first observation (the policy interface of the scripted expert)."""
        self.plan_ = self.plan(obs["observation"], obs["desired_goal"])

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """One action (3 T,) float32 in [-1, 1]: each tool's velocity straight at its planned tip, the
        whole step's motion scaled down to ``max_speed_m_s`` per component where it is farther."""
        if self.plan_ is None:
            raise RuntimeError("ToolGradientPlanner.act before reset")
        return drive_to(self.task, obs["observation"], self.plan_.tip_position)


def drive_to(task: ToolTask, observation: Any, tips: FloatArray) -> np.ndarray:
    """The velocity action (3 T,) float32 that moves each tool from where the observation puts it toward
    ``tips`` (T, 3), m: there in one control period if it can be, else in a straight line at the
    largest speed a component allows (``max_speed_m_s``)."""
    spec = task.tools
    if spec.control != "velocity":
        raise ValueError(f"the tool planner drives [tools] control = 'velocity', not {spec.control!r}")
    step = (tips - tool_positions(task, np.asarray(observation))) / (
        task.simulator.control_dt_s * spec.max_speed_m_s
    )
    over = np.maximum(np.abs(step).max(axis=1, keepdims=True), 1.0)
    return np.clip(step / over, -1.0, 1.0).reshape(-1).astype(np.float32)
