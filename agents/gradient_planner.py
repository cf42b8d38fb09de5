"""A gradient planner for the reach task: the probe action whose settled response reaches the goal,
found by differentiating the scene's own settling on the torch backend.

It knows what the least-squares expert (:mod:`agents.expert`) knows - the observation and the scene -
and decodes the probe sites the same way; where the expert linearises the settled response by finite
differences and corrects it by shooting, this planner minimises the settled marker error directly:
the gradient of ``|achieved(settle(a)) - desired|^2`` with respect to the action ``a`` comes by
autograd through every RK4 step of the settling (:func:`cavity_env.physics.torch_backend.advance`),
and L-BFGS-B keeps ``a`` in the action box ([0, 1] for a push's normal component, [-1, 1] else).
The env's action -> force map is repeated here on tensors (push-only normal, friction disk), as it
must be differentiable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.optimize import minimize

from agents.expert import decode_sites
from cavity_env.arrays import FloatArray, IntArray
from cavity_env.envs.task import Task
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
    """Probe forces (K, 3), N, from an action (K * P,) in [-1, 1]: the env's map
    (:func:`cavity_env.physics.probes.action_to_forces`) on tensors."""
    spec = task.scene.probes
    k = frames.shape[0]
    a = action.reshape(k, task.components)
    if spec.mode == "push":
        f_n = spec.max_force_n * torch.clamp(a[:, 0], min=0.0)
        limit = spec.friction_coefficient * f_n
    else:
        f_n = spec.max_force_n * a[:, 0]
        limit = torch.full_like(f_n, spec.friction_coefficient * spec.max_force_n)
    force = -f_n[:, None] * frames[:, 0, :]
    if a.shape[1] == 3:
        t = a[:, 1:]
        norm = torch.sqrt(t[:, 0] ** 2 + t[:, 1] ** 2)
        t = t / torch.clamp(norm, min=1.0)[:, None]
        ft = limit[:, None] * t
        force = force + ft[:, 0:1] * frames[:, 1, :] + ft[:, 1:2] * frames[:, 2, :]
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
