"""The scripted expert of the tool task: approach along the goal's contact normal, then a model-based push.

It acts from the observation alone (no hidden episode state): each tool starts on the approach line of
its goal's touch site, so the site is the candidate whose rest normal line passes closest to the
tool's start. Then, every step, the expert drives the tool along that line to a depth found by
feedback on the goal itself: the site marker's desired displacement along the normal against its
achieved one (the surface under a pressed tool follows it about one to one, minus the small contact
penetration). Before contact the error is the whole goal, so the same law is the approach at full
speed. Under force control the depth error becomes a force command through a stiffness estimate
(``push_stiffness_n_m``), and the admittance loop of the env moves the tool. The expert's success
rate on a scene is what a good policy should approach; it uses the rest geometry (sites and normals)
that the scene file gives anyone.
"""

from __future__ import annotations

import numpy as np

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.envs.task import observation_layout
from cavity_env.envs.tools import ToolTask


def tool_positions(task: ToolTask, observation: FloatArray) -> FloatArray:
    """The tools' tip centres (T, 3), m, from a flat observation (6 M + 9 T,)."""
    scaled = np.asarray(observation[observation_layout(task)["tool_position"]], np.float64)
    return scaled.reshape(task.n_tools, 3) * task.bounding_radius + task.centroid


def decode_tool_sites(task: ToolTask, observation: FloatArray) -> IntArray:
    """Each tool's touch site (T,), int64, from an episode's first observation: the candidate whose
    rest normal line passes closest to the tool's start, with the tool outside, above it."""
    x, n = task.geometry.rest_positions[task.candidates], task.normals[task.candidates]
    sites = []
    for p in tool_positions(task, observation):
        d = p - x
        off_line = d - (d * n).sum(axis=1, keepdims=True) * n
        ahead = (d * n).sum(axis=1) > 0.0  # the tool is outside, above the site
        score = np.where(ahead, np.linalg.norm(off_line, axis=1), np.inf)
        sites.append(int(task.candidates[int(np.argmin(score))]))
    return np.asarray(sites, np.int64)


def reporting_markers(task: ToolTask) -> IntArray:
    """The marker (index into ``task.markers``) that reports each vertex's displacement, (N,), int64:
    the vertex itself where it is a marker, else the nearest marker at rest."""
    rest = task.geometry.rest_positions
    marker_index = np.full(task.model.n_vertices, -1, np.int64)
    marker_index[task.markers] = np.arange(task.n_markers)
    nearest = np.argmin(np.linalg.norm(rest[:, None, :] - rest[task.markers][None, :, :], axis=2), axis=1)
    return np.where(marker_index >= 0, marker_index, nearest)


class ToolExpert:
    """Feedback pushing along each tool's approach line (see the module docstring)."""

    name = "expert"

    def __init__(self, task: ToolTask, gain: float = 0.8, push_stiffness_n_m: float = 20.0) -> None:
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"gain: {gain!r} must be in (0, 1]")
        self.task = task
        self.gain = gain
        """Fraction of the depth error corrected per step."""
        self.push_stiffness = push_stiffness_n_m
        """Force control: newtons of extra command per metre of depth still missing."""
        self.layout = observation_layout(task)
        rest = task.geometry.rest_positions
        self.rest, self.normals = rest, task.normals
        self.marker_of = reporting_markers(task)
        """The marker that reports each vertex's displacement (itself, or the nearest marker)."""
        self.sites: IntArray | None = None

    def _positions(self, observation: FloatArray) -> FloatArray:
        return tool_positions(self.task, observation)

    def reset(self, obs: dict[str, np.ndarray], seed: int = 0) -> None:
        """Find each tool's site: the candidate whose rest normal line passes closest to its start."""
        self.sites = decode_tool_sites(self.task, obs["observation"])

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """One action (3 T,) float32 in [-1, 1]."""
        if self.sites is None:
            raise RuntimeError("ToolExpert.act before reset")
        task, spec = self.task, self.task.tools
        period = task.simulator.control_dt_s
        p = self._positions(obs["observation"])
        x_s, n_s = self.rest[self.sites], self.normals[self.sites]
        m = self.marker_of[self.sites]
        scale = task.length_scale_m
        desired = np.asarray(obs["desired_goal"], np.float64).reshape(-1, 3)[m] * scale
        achieved = np.asarray(obs["achieved_goal"], np.float64).reshape(-1, 3)[m] * scale
        missing = ((achieved - desired) * n_s).sum(axis=1)  # > 0: push deeper by this much
        height = ((p - x_s) * n_s).sum(axis=1)
        target = x_s + n_s * (height - self.gain * missing)[:, None]
        step = (target - p) / period  # the velocity that gets there in one step (lateral drift too)
        if spec.control == "velocity":
            action = step / spec.max_speed_m_s
        else:
            axis, t1, t2 = task.frame
            sensed = np.asarray(obs["observation"][self.layout["tool_force"]], np.float64).reshape(-1, 3)
            push = sensed * spec.safe_force_n @ axis  # the force the tool now applies along -axis
            command = push + self.push_stiffness * self.gain * missing / max(float(-(n_s @ axis).min()), 0.2)
            action = np.stack(
                [command / spec.max_force_n, step @ t1 / spec.max_speed_m_s, step @ t2 / spec.max_speed_m_s],
                axis=1,
            )
        return np.clip(action, -1.0, 1.0).reshape(-1).astype(np.float32)
