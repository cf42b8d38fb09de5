"""The mutable state of B envs: the fields every task has (:class:`Batch`) and the reach task's.

Plain dataclasses with the env axis first, written by the batch core (:mod:`cavity_env.envs.core`) and
the tasks' hooks; the tool task's :class:`~cavity_env.envs.tools.ToolBatch` extends :class:`Batch` in
its own module. Nothing here imports a task, so every task module can import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cavity_env.arrays import BoolArray, FloatArray, IntArray
from cavity_env.physics.model import State


@dataclass
class Batch:
    """Mutable state of B envs, what every task has; every array has the env axis first.

    Each task adds its own fields in a subclass (:class:`ReachBatch`, the tool task's
    :class:`~cavity_env.envs.tools.ToolBatch`)."""

    physics: State
    """Node positions and velocities, (B, N, 3), m and m/s."""
    desired: NDArray[np.float32]
    """Scaled goal marker displacements, (B, 3 M), float32."""
    obs: NDArray[np.float32]
    """Last finite ``observation`` vectors, (B, obs_dim), float32."""
    achieved: NDArray[np.float32]
    """Last finite scaled marker displacements, (B, 3 M), float32."""
    shape_error: FloatArray
    """Shape error of the last finite state, (B,) (see :class:`~cavity_env.physics.Inspection`)."""
    volume_ratio: FloatArray
    """Volume ratio of the last finite state, (B,)."""
    hold: IntArray
    """Consecutive successful steps, (B,), int64."""
    unstable: BoolArray
    """Env diverged since its last reset, (B,)."""

    @property
    def size(self) -> int:
        """Number of envs B."""
        return int(self.hold.shape[0])


@dataclass
class ReachBatch(Batch):
    """The reach task's batch: the force probes' sites, frames, patch weights and forces."""

    sites: IntArray
    """Probe site vertices, (B, K), int64."""
    frames: FloatArray
    """Contact frames (n, t1, t2) of the sites, (B, K, 3, 3)."""
    weights: FloatArray
    """Force share of every vertex for each probe, (B, K, N); rows sum to 1."""
    forces: FloatArray
    """Probe forces applied in the last step, world frame, (B, K, 3), N."""
    goal_action: FloatArray
    """The admissible action that produced each goal, (B, K * P) (what an oracle would hold)."""


def shared_fields(task: Any, size: int) -> dict[str, Any]:
    """The shared :class:`Batch` fields of B envs at rest with zero goals (keywords for a subclass)."""
    return {
        "physics": task.model.state(size),
        "desired": np.zeros((size, task.goal_dim), dtype=np.float32),
        "obs": np.zeros((size, task.obs_dim), dtype=np.float32),
        "achieved": np.zeros((size, task.goal_dim), dtype=np.float32),
        "shape_error": np.zeros(size),
        "volume_ratio": np.ones(size),
        "hold": np.zeros(size, dtype=np.int64),
        "unstable": np.zeros(size, dtype=bool),
    }
