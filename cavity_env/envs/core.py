"""The batched core of the reach task: reset and step B environments at once.

A :class:`Batch` is the mutable state of B envs that share one :class:`~cavity_env.envs.task.Task`.
:func:`reset` asks the task for new episodes; :func:`step_batch` turns actions into probe forces,
advances the physics once for the whole batch (the task's :class:`~cavity_env.physics.Simulator`),
inspects the new state, commits it, and asks the task once for the step's reward, success, hold and
termination (:meth:`~cavity_env.envs.task.Task.evaluate`). :class:`~cavity_env.envs.reach.CavityReachEnv`
is B = 1 of it; the native vector env runs it at B = num_envs. Randomness comes only from the
generators the caller hands in, one per env, so env ``b`` of a batch sees exactly what a single env
with the same generator sees.

The guard's verdict and the reported shape error and volume ratio come from one compiled pass over
the new state (:meth:`cavity_env.physics.Simulator.inspect`), not from separate NumPy gathers.

Divergence is an outcome: a step whose new state the guard flags (or whose observation would be
non-finite or out of bounds) is not committed. That env keeps its last finite state and
observation, reports ``unstable``, and is terminated with a bounded penalty.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cavity_env.arrays import BoolArray, FloatArray, IntArray
from cavity_env.envs import task as T
from cavity_env.envs.task import Task
from cavity_env.physics import Control, Inspection, IntegrationError
from cavity_env.physics import probes as physics_probes
from cavity_env.physics.model import State

INFO_KEYS = (
    *(f"reward_{name}" for name in T.REWARD_TERMS),
    "is_success",
    "goal_error_m",
    "shape_error",
    "volume_ratio",
    "unstable",
    "action_clipped",
    "action_effort",
    "hold_count",
)
"""Keys of the per-step info arrays (each (B,)); a reset info holds the diagnostic ones."""

RESET_INFO_KEYS = ("is_success", "goal_error_m", "shape_error", "volume_ratio", "unstable")


@dataclass
class Batch:
    """Mutable state of B envs; every array has the env axis first."""

    physics: State
    """Node positions and velocities, (B, N, 3), m and m/s."""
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
    desired: NDArray[np.float32]
    """Scaled goal marker displacements, (B, 3 M), float32."""
    obs: NDArray[np.float32]
    """Last finite ``observation`` vectors, (B, 6 M + 9 K), float32."""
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
        return int(self.sites.shape[0])


def new_batch(task: Task, size: int) -> Batch:
    """B envs at rest with placeholder sites and zero goals; call :func:`reset` before stepping."""
    if size < 1:
        raise ValueError(f"batch size: {size} must be >= 1")
    k, n = task.n_probes, task.model.n_vertices
    sites = np.broadcast_to(task.candidates[:k], (size, k)).copy()
    batch = Batch(
        physics=task.model.state(size),
        sites=sites,
        frames=physics_probes.contact_frames(task.normals, sites),
        weights=physics_probes.patch_weights(task.geometry, sites, task.scene.probes.patch_radius_m),
        forces=np.zeros((size, k, 3)),
        goal_action=np.zeros((size, task.action_dim)),
        desired=np.zeros((size, task.goal_dim), dtype=np.float32),
        obs=np.zeros((size, task.obs_dim), dtype=np.float32),
        achieved=np.zeros((size, task.goal_dim), dtype=np.float32),
        shape_error=np.zeros(size),
        volume_ratio=np.ones(size),
        hold=np.zeros(size, dtype=np.int64),
        unstable=np.zeros(size, dtype=bool),
    )
    assert batch.weights.shape == (size, k, n)
    return batch


def _commit(
    task: Task,
    batch: Batch,
    ok: BoolArray,
    new: State,
    inspection: Inspection,
    forces: FloatArray,
    obs: NDArray[np.float32],
) -> None:
    """Adopt the new state, its diagnostics, forces and observation of the envs in ``ok``; the others
    keep their last."""
    if ok.all():  # the common case: take the fresh arrays as they are (no masked copies)
        batch.physics = new
        batch.shape_error = inspection.shape_error
        batch.volume_ratio = inspection.volume_ratio
        batch.forces = forces
        batch.obs = obs
        batch.achieved = obs[:, : task.goal_dim].copy()  # the observation starts with the achieved goal
        return
    batch.physics.x[ok] = new.x[ok]
    batch.physics.v[ok] = new.v[ok]
    batch.shape_error[ok] = inspection.shape_error[ok]
    batch.volume_ratio[ok] = inspection.volume_ratio[ok]
    batch.forces[ok] = forces[ok]
    batch.obs[ok] = obs[ok]
    batch.achieved[ok] = obs[ok, : task.goal_dim]


def reset(
    task: Task,
    batch: Batch,
    envs: Sequence[int],
    rngs: Sequence[np.random.Generator],
    sites: IntArray | None = None,
) -> dict[str, Any]:
    """Start new episodes for ``envs`` (indices into the batch), env ``envs[i]`` drawing from ``rngs[i]``.

    Per env: sample probe sites, then an admissible goal action, in that order; then all goals
    settle in one batched simulation. Returns the reset info arrays, each (len(envs),).
    """
    idx = np.asarray(envs, dtype=np.int64).reshape(-1)
    if len(rngs) != idx.size:
        raise ValueError(f"reset: {len(rngs)} generators for {idx.size} envs")
    if idx.size == 0:  # a vector env may ask to reset nobody
        return {
            key: np.zeros(0, dtype=bool if key in ("is_success", "unstable") else np.float64)
            for key in RESET_INFO_KEYS
        }
    episodes = task.sample_episodes(rngs, sites)
    model = task.model
    rest_state = model.state(idx.size)
    batch.physics.x[idx] = rest_state.x
    batch.physics.v[idx] = rest_state.v
    batch.sites[idx] = episodes.sites
    batch.frames[idx] = episodes.frames
    batch.weights[idx] = episodes.weights
    batch.forces[idx] = 0.0
    batch.goal_action[idx] = episodes.goal_action
    batch.desired[idx] = episodes.desired
    batch.hold[idx] = 0
    batch.unstable[idx] = False
    at_rest = task.simulator.inspect(rest_state)
    batch.shape_error[idx] = at_rest.shape_error
    batch.volume_ratio[idx] = at_rest.volume_ratio
    obs = task.observe(rest_state.x, rest_state.v, episodes.sites, batch.forces[idx])
    batch.obs[idx] = obs.astype(np.float32)
    batch.achieved[idx] = batch.obs[idx, : task.goal_dim]

    err = task.goal_error_m(batch.achieved[idx], batch.desired[idx])
    return {
        "is_success": task.is_success(err, np.zeros(idx.size, dtype=bool)),
        "goal_error_m": err,
        "shape_error": at_rest.shape_error,
        "volume_ratio": at_rest.volume_ratio,
        "unstable": np.zeros(idx.size, dtype=bool),
    }


def advance_isolated(task: Task, state: State, f_ext: FloatArray) -> tuple[State, BoolArray]:
    """One control period of the whole batch, and which envs' integrator gave up, (B,).

    An integrator that gives up (:class:`~cavity_env.physics.IntegrationError`: implicit Euler's
    solver, the adaptive scheme's step limit) raises for the whole call. Then each env is advanced on
    its own, so only the ones that fail are flagged (keeping their state; the caller does not commit
    it), and the others get exactly the result they would have had alone.
    """
    try:
        return task.simulator.advance(state, Control(f_ext)), np.zeros(state.x.shape[0], dtype=bool)
    except IntegrationError:
        if state.x.shape[0] == 1:
            return State(x=state.x.copy(), v=state.v.copy()), np.ones(1, dtype=bool)
    x, v = state.x.copy(), state.v.copy()
    gave_up = np.zeros(state.x.shape[0], dtype=bool)
    for b in range(state.x.shape[0]):
        one = State(x=state.x[b : b + 1], v=state.v[b : b + 1])
        try:
            moved = task.simulator.advance(one, Control(f_ext[b : b + 1]))
        except IntegrationError:
            gave_up[b] = True
            continue
        x[b], v[b] = moved.x[0], moved.v[0]
    return State(x=x, v=v), gave_up


def step_batch(task: Task, batch: Batch, action: FloatArray, clipped: BoolArray) -> dict[str, NDArray[Any]]:
    """Advance every env one control period under checked actions (B, K * P) from
    :meth:`Task.check_action <cavity_env.envs.task.Task.check_action>`.

    Returns ``reward`` (B,), ``terminated`` (B,) and the :data:`INFO_KEYS` arrays. Observations are
    in ``batch.obs``, ``batch.achieved`` and ``batch.desired`` afterwards.
    """
    forces = task.probe_forces(batch.frames, action)
    f_ext = physics_probes.vertex_forces(batch.weights, forces)
    with np.errstate(all="ignore"):  # a diverging state overflows on purpose; the guard decides
        new, gave_up = advance_isolated(task, batch.physics, f_ext)
        obs = task.observe(new.x, new.v, batch.sites, forces)
        inspection = task.simulator.inspect(new)
        bad = inspection.unstable | ~T.in_bounds(obs) | gave_up
        obs32 = obs.astype(np.float32)  # a diverged env's values overflow float32 here; never committed
    _commit(task, batch, ~bad, new, inspection, forces, obs32)
    batch.unstable |= bad

    outcome = task.evaluate(batch.achieved, batch.desired, forces, bad, batch.hold)
    batch.hold = outcome.hold
    out: dict[str, NDArray[Any]] = {
        "reward": outcome.reward,
        "terminated": outcome.terminated,
        **{f"reward_{name}": value for name, value in outcome.terms.items()},
        "is_success": outcome.success,
        "goal_error_m": outcome.goal_error_m,
        "shape_error": batch.shape_error.copy(),
        "volume_ratio": batch.volume_ratio.copy(),
        "unstable": bad,
        "action_clipped": np.asarray(clipped, dtype=bool),
        "action_effort": outcome.effort,
        "hold_count": batch.hold.copy(),
    }
    return out
