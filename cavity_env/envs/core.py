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
non-finite or out of bounds, or that the task refuses as beyond its model: a tool sunk past half its
radius, :meth:`~cavity_env.envs.task.GoalTask.refused`) is not committed. That env keeps its last
finite state and observation, reports ``unstable``, and is terminated with a bounded penalty.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cavity_env.arrays import BoolArray, FloatArray, IntArray
from cavity_env.envs import task as T
from cavity_env.envs.batch import Batch
from cavity_env.physics import Control, Inspection, IntegrationError
from cavity_env.physics.model import State

SHARED_INFO_KEYS = (
    "is_success",
    "goal_error_m",
    "shape_error",
    "volume_ratio",
    "unstable",
    "action_clipped",
    "action_effort",
    "hold_count",
)
"""Per-step info keys every task reports (after its ``reward_<name>`` terms, before its own extras)."""

INFO_KEYS = (*(f"reward_{name}" for name in T.REWARD_TERMS), *SHARED_INFO_KEYS)
"""Keys of the reach task's per-step info arrays (each (B,)); :func:`info_keys` gives any task's."""

RESET_INFO_KEYS = ("is_success", "goal_error_m", "shape_error", "volume_ratio", "unstable")
"""Keys of a reset's info arrays, every task alike."""


def info_keys(task: T.GoalTask) -> tuple[str, ...]:
    """Keys of ``task``'s per-step info arrays: its reward terms, the shared keys, then its own."""
    return (*task.reward_keys, *SHARED_INFO_KEYS, *task.extra_info_keys)


def new_batch(task: T.GoalTask, size: int) -> Any:
    """B envs at rest with placeholder episodes and zero goals; call :func:`reset` before stepping."""
    if size < 1:
        raise ValueError(f"batch size: {size} must be >= 1")
    return task.new_batch(size)


def _commit(
    task: T.GoalTask,
    batch: Batch,
    bad: BoolArray,
    new: State,
    inspection: Inspection,
    values: dict[str, NDArray[Any]],
    obs: NDArray[np.float32],
) -> None:
    """Adopt the new state, its diagnostics, the step's values and observation of the envs not in
    ``bad``; those keep their last."""
    if not bad.any():  # the common case: take the fresh arrays as they are (no masked copies)
        batch.physics = new
        batch.shape_error = inspection.shape_error
        batch.volume_ratio = inspection.volume_ratio
        for name, value in values.items():
            setattr(batch, name, value)
        batch.obs = obs
        batch.achieved = obs[:, : task.goal_dim].copy()  # the observation starts with the achieved goal
        return
    ok = ~bad
    batch.physics.x[ok] = new.x[ok]
    batch.physics.v[ok] = new.v[ok]
    batch.shape_error[ok] = inspection.shape_error[ok]
    batch.volume_ratio[ok] = inspection.volume_ratio[ok]
    for name, value in values.items():
        getattr(batch, name)[ok] = value[ok]
    batch.obs[ok] = obs[ok]
    batch.achieved[ok] = obs[ok, : task.goal_dim]


def reset(
    task: T.GoalTask,
    batch: Batch,
    envs: Sequence[int],
    rngs: Sequence[np.random.Generator],
    sites: IntArray | None = None,
) -> dict[str, Any]:
    """Start new episodes for ``envs`` (indices into the batch), env ``envs[i]`` drawing from ``rngs[i]``.

    Per env the task draws its episode (sites, then a goal); then all goals settle in one batched
    simulation. Returns the reset info arrays, each (len(envs),).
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
    rest_state = task.model.state(idx.size)
    batch.physics.x[idx] = rest_state.x
    batch.physics.v[idx] = rest_state.v
    obs = task.start(batch, idx, episodes, rest_state)
    batch.hold[idx] = 0
    batch.unstable[idx] = False
    at_rest = task.simulator.inspect(rest_state)
    batch.shape_error[idx] = at_rest.shape_error
    batch.volume_ratio[idx] = at_rest.volume_ratio
    batch.obs[idx] = obs.astype(np.float32)
    batch.achieved[idx] = batch.obs[idx, : task.goal_dim]

    err = task.goal_error_m(batch.achieved[idx], batch.desired[idx])
    return {
        "is_success": task.is_success(err, np.zeros(idx.size, dtype=bool), batch.desired[idx]),
        "goal_error_m": err,
        "shape_error": at_rest.shape_error,
        "volume_ratio": at_rest.volume_ratio,
        "unstable": np.zeros(idx.size, dtype=bool),
    }


def advance_isolated(task: T.GoalTask, state: State, control: Control) -> tuple[State, BoolArray]:
    """One control period of the whole batch, and which envs' integrator gave up, (B,).

    An integrator that gives up (:class:`~cavity_env.physics.IntegrationError`: implicit Euler's
    solver, the adaptive scheme's step limit) raises for the whole call. Then each env is advanced on
    its own, so only the ones that fail are flagged (keeping their state; the caller does not commit
    it), and the others get exactly the result they would have had alone.
    """
    try:
        return task.simulator.advance(state, control), np.zeros(state.x.shape[0], dtype=bool)
    except IntegrationError:
        if state.x.shape[0] == 1:
            return State(x=state.x.copy(), v=state.v.copy()), np.ones(1, dtype=bool)
    x, v = state.x.copy(), state.v.copy()
    gave_up = np.zeros(state.x.shape[0], dtype=bool)
    for b in range(state.x.shape[0]):
        one = State(x=state.x[b : b + 1], v=state.v[b : b + 1])
        try:
            moved = task.simulator.advance(one, _row(control, b, state.x.shape[0]))
        except IntegrationError:
            gave_up[b] = True
            continue
        x[b], v[b] = moved.x[0], moved.v[0]
    return State(x=x, v=v), gave_up


def _row(control: Control, b: int, size: int) -> Control:
    """Env ``b``'s part of a batched control (arrays with a leading axis of ``size`` are sliced)."""

    def part(a: FloatArray | None) -> FloatArray | None:
        if a is None:
            return None
        arr = np.asarray(a)
        return arr[b : b + 1] if arr.ndim == 3 and arr.shape[0] == size else arr

    return Control(part(control.f_ext), part(control.tool_position), part(control.tool_velocity))


def step_batch(
    task: T.GoalTask, batch: Batch, action: FloatArray, clipped: BoolArray
) -> dict[str, NDArray[Any]]:
    """Advance every env one control period under checked actions (B, A) from
    :meth:`Task.check_action <cavity_env.envs.task.GoalTask.check_action>`.

    Returns ``reward`` (B,), ``terminated`` (B,) and the :func:`info_keys` arrays. Observations are
    in ``batch.obs``, ``batch.achieved`` and ``batch.desired`` afterwards.
    """
    step = task.act(batch, action)
    with np.errstate(all="ignore"):  # a diverging state overflows on purpose; the guard decides
        new, gave_up = advance_isolated(task, batch.physics, step.control)
        obs = task.observe_step(new, batch, step)
        inspection = task.simulator.inspect(new)
        bad = inspection.unstable | ~T.in_bounds(obs)
        refused = task.refused(step)
        if refused is not False:
            bad |= refused
        if gave_up.any():
            bad |= gave_up
        obs32 = obs.astype(np.float32)  # a diverged env's values overflow float32 here; never committed
    _commit(task, batch, bad, new, inspection, step.values, obs32)
    batch.unstable |= bad

    outcome = task.evaluate_step(batch, step, bad)
    batch.hold = outcome.hold
    terms = outcome.terms
    out: dict[str, NDArray[Any]] = {
        "reward": outcome.reward,
        "terminated": outcome.terminated,
        **{key: terms[name] for name, key in zip(task.reward_names, task.reward_keys, strict=True)},
        "is_success": outcome.success,
        "goal_error_m": outcome.goal_error_m,
        "shape_error": batch.shape_error.copy(),
        "volume_ratio": batch.volume_ratio.copy(),
        "unstable": bad,
        "action_clipped": np.asarray(clipped, dtype=bool),
        "action_effort": outcome.effort,
        "hold_count": outcome.hold.copy(),
        **outcome.extra,
    }
    return out
