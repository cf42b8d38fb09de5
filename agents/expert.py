"""A model-based expert: invert the scene's known physics for the probe action that reaches the goal.

What it may know is what any agent could: the observation (probe sites, their normals, the desired
marker displacements) and the scene file (mesh, material, integrator, the goal's settling time). It
never reads the env's hidden goal action.

Plan, once per episode (from the first observation):

1. decode the probe sites from the observation (scaled rest positions -> the nearest candidate
   vertex) and rebuild their contact frames and force patches with the env's public probe functions;
2. linearise the static response at rest: the settled marker displacement per unit force along each
   probe's contact axes (n, t1, t2), by finite differences through the scene's own settling routine
   (one batched simulation of ``K * 3`` small forces);
3. solve a bounded least squares for the action whose linear response matches the desired goal:
   :func:`scipy.optimize.lsq_linear` where the action -> force map is linear (a frictionless push,
   ``a_n`` in [0, 1]), otherwise :func:`scipy.optimize.least_squares` over the action box [-1, 1]
   through the env's exact action -> force map (push-only normal, friction cone);
4. correct for the nonlinearity by shooting: simulate the settled response of the solution, refit
   the linear model to it (Broyden's rank-one update, no extra simulations) and solve again, until
   the simulated error is a small fraction of the success threshold.

It then holds the planned action. Holding it from rest for the goal's settling time reproduces the
settled response it was planned on, which is how goals are made: where the planner's error is below
the success threshold, the expert reaches the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares, lsq_linear

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.envs import goals, probes
from cavity_env.envs import task as T
from cavity_env.envs.task import Task
from cavity_env.physics import probes as physics_probes

PROBE_AXES = 3
"""Force directions per probe in its contact frame: inward normal, t1, t2."""


@dataclass(frozen=True)
class Plan:
    """The expert's plan for one episode."""

    action: FloatArray
    """Action to hold, (K * P,), float64, in [-1, 1]."""
    sites: IntArray
    """Probe site vertices decoded from the observation, (K,), int64."""
    predicted_error_m: float
    """RMS marker error of the simulated settled response to ``action``, m."""
    iterations: int
    """Shooting iterations used."""


def decode_sites(task: Task, observation: Any) -> IntArray:
    """Probe site vertices, (K,), from an ``observation`` vector: the nearest candidate to each site.

    The observation carries each site's rest position relative to the rest centroid over the
    bounding radius (float32); candidates lie at least a few millimetres apart, so the nearest one
    is exact.
    """
    layout = T.observation_layout(task)
    site_pos = np.asarray(observation, dtype=np.float64)[layout["probe_site"]].reshape(-1, 3)
    scaled = task.site_positions[task.candidates]
    dist = np.linalg.norm(scaled[None, :, :] - site_pos[:, None, :], axis=2)
    return task.candidates[np.argmin(dist, axis=1)].astype(np.int64)


class Expert:
    """Plans and holds the action whose settled response matches the goal (see the module docstring)."""

    def __init__(
        self,
        task: Task,
        probe_fraction: float = 0.5,
        shooting_iterations: int = 8,
        tolerance_fraction: float = 0.05,
    ) -> None:
        self.task = task
        self.probe_fraction = float(probe_fraction)
        """Size of the finite-difference forces, as a fraction of ``max_force_n`` (the goals' middle)."""
        self.shooting_iterations = int(shooting_iterations)
        """Most simulate-and-correct rounds after the first linear solve."""
        self.tolerance_m = float(tolerance_fraction) * task.scene.goal.success_threshold_m
        """Planner stops once the simulated settled error is below this, m."""
        self._planning_simulator = task.built.simulator(task.geometry, substeps=task.settle_steps)
        """The scene's physics on the float64 twin, one advance = one goal settling (plans in float64)."""

    # -- the physics the expert knows: the scene's own settling of held probe forces --------------
    def _frames_weights(self, sites: IntArray) -> tuple[FloatArray, FloatArray]:
        """Contact frames (1, K, 3, 3) and patch weights (1, K, N) of the sites."""
        s = sites[None, :]
        return (
            physics_probes.contact_frames(self.task.normals, s),
            physics_probes.patch_weights(self.task.geometry, s, self.task.scene.probes.patch_radius_m),
        )

    def settled_response(self, forces: FloatArray, weights: FloatArray) -> FloatArray:
        """Scaled marker displacements (B, 3 M) after holding probe forces (B, K, 3) N from rest."""
        task = self.task
        w = np.broadcast_to(weights, (forces.shape[0], *weights.shape[1:]))
        f_ext = physics_probes.vertex_forces(w, forces)
        settled = goals.settle(self._planning_simulator, f_ext, task.scene.source, task.model)
        return task.achieved_goal(settled)

    def sensitivity(self, frames: FloatArray, weights: FloatArray) -> FloatArray:
        """Marker response per newton along each probe axis at rest, (3 M, K * 3): column k*3+c, axis c.

        Axis 0 is the inward normal ``-n`` (the direction a push acts), 1 and 2 the tangents.
        """
        k = self.task.n_probes
        h = self.probe_fraction * self.task.scene.probes.max_force_n
        axes = frames[0] * np.array([-1.0, 1.0, 1.0])[:, None]  # (K, 3 axes, 3 xyz)
        forces = np.zeros((k * PROBE_AXES, k, 3))
        for j in range(k):
            forces[j * PROBE_AXES : (j + 1) * PROBE_AXES, j, :] = h * axes[j]
        response = self.settled_response(forces, weights)  # (K * 3, 3 M)
        return response.T / h

    # -- action <-> force components in each contact frame ----------------------------------------
    def force_components(self, action: FloatArray) -> FloatArray:
        """Per-probe force along (-n, t1, t2) in N, (K * 3,), for one action (the env's exact map)."""
        spec = self.task.scene.probes
        identity = np.broadcast_to(np.eye(3), (1, self.task.n_probes, 3, 3))
        world = probes.action_to_forces(spec, identity, action[None, :])[0]  # frame = world axes
        return (world * np.array([-1.0, 1.0, 1.0])).reshape(-1)

    def solve(self, sens: FloatArray, target: FloatArray) -> FloatArray:
        """Action in the admissible box whose linear response ``sens @ forces`` best matches ``target``."""
        spec, k, p = self.task.scene.probes, self.task.n_probes, self.task.components
        f_max = spec.max_force_n
        if p == 1:
            # Normal force only, linear in a_n: f_n = f_max a_n with a_n in [0, 1] (push) or [-1, 1] (grasp).
            columns = sens[:, 0::PROBE_AXES] * f_max
            lower = 0.0 if spec.mode == "push" else -1.0
            return np.asarray(lsq_linear(columns, target, bounds=(lower, 1.0)).x, dtype=np.float64)

        def residual(a: FloatArray) -> FloatArray:
            """Linear-model marker error of action ``a`` (scaled, 3 M)."""
            return sens @ self.force_components(a) - target

        # Start from the normal-only solution (tangents at zero): inside the cone and usually close.
        start = np.zeros(k * p)
        normal = lsq_linear(sens[:, 0::PROBE_AXES] * f_max, target, bounds=(-1.0, 1.0)).x
        start[0::p] = np.clip(normal, 0.05, 1.0) if spec.mode == "push" else normal
        fit = least_squares(residual, start, bounds=(-1.0, 1.0), x_scale=1.0, xtol=1e-10, ftol=1e-10)
        return np.asarray(fit.x, dtype=np.float64)

    def plan(self, observation: Any, desired_goal: Any) -> Plan:
        """Plan the action for an episode from its first observation and desired goal (scaled, 3 M)."""
        task = self.task
        sites = decode_sites(task, observation)
        frames, weights = self._frames_weights(sites)
        sens = self.sensitivity(frames, weights)
        desired = np.asarray(desired_goal, dtype=np.float64)
        # Affine model of the settled response around the last simulated point: R(F) ~ R_i + J (F - F_i).
        reached_i: FloatArray = np.zeros_like(desired)
        forces_i: FloatArray = np.zeros(task.n_probes * PROBE_AXES)
        best_action: FloatArray = np.zeros(task.action_dim)
        best_error = np.inf
        used = 0
        for used in range(self.shooting_iterations + 1):  # noqa: B007 (reported in the plan)
            action = self.solve(sens, desired - reached_i + sens @ forces_i)
            forces = probes.action_to_forces(task.scene.probes, frames, action[None, :])
            reached = self.settled_response(forces, weights)[0]
            error = float(task.goal_error_m(reached, desired))
            if error < best_error:
                best_action, best_error = action, error
            if error < self.tolerance_m:
                break
            components = self.force_components(action)
            step = components - forces_i
            if float(step @ step) > 0.0:  # Broyden: fit J to the response change just simulated
                sens = sens + np.outer((reached - reached_i) - sens @ step, step) / float(step @ step)
            reached_i, forces_i = reached, components
        return Plan(action=best_action, sites=sites, predicted_error_m=best_error, iterations=used)
