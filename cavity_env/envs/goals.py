"""Markers and reachable goal deformations.

The goal is the displacement of M marker vertices from rest. Goals are reachable by construction:
for each episode an admissible probe action is drawn (normal force a fraction of ``max_force_n``
from ``[goal] force_fraction_range``, tangential part inside the friction cone), held on the
episode's own probe sites from the rest state with the scene's own physics for
``settle_time_s``, and the settled marker displacements recorded. Holding that action reaches the
goal, so a perfect agent can always succeed.

Settling runs in ``[goal] settle_dtype`` (float32 by default), the rest of the physics in the scene's
own precision. The kernel settles float32 about 2.5x as fast (half the bytes, twice the SIMD lanes),
and a float32 goal differs from the float64 one by ~1e-4 of ``success_threshold_m``
(tests/envs/test_goals.py asserts < 1e-3 on every scene): far below what the float32 goal vector and
the success test can tell apart, and settling was half of the env's physics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.physics import Control, Simulator
from cavity_env.physics.model import Model
from cavity_env.scene import BuiltScene
from cavity_env.scene.schema import SceneError
from cavity_env.scene.spec import GoalSpec, ProbeSpec, SimulationSpec


def marker_vertices(model: Model, spec: GoalSpec, source: str) -> IntArray:
    """M marker vertices spread over the free surface by farthest-point sampling, (M,), int64.

    Deterministic: the first marker is the free vertex farthest from the rest centroid (lowest
    index on ties), each next one the free vertex farthest from all markers so far. ``markers = 0``
    takes every free vertex (pinned ones never move and would only dilute the error).
    """
    free = np.flatnonzero(~np.asarray(model.pinned)).astype(np.int64)
    if spec.markers == 0:
        return free
    if spec.markers > free.size:
        raise SceneError(
            f"{source}: [goal] markers = {spec.markers}: out of range for this mesh; allowed 0..{free.size}"
            f" (its free vertices; 0 = all)"
        )
    rest = model.rest_positions.astype(np.float64)[free]
    dist = np.linalg.norm(rest - rest.mean(axis=0), axis=1)
    chosen = [int(np.argmax(dist))]
    nearest = np.linalg.norm(rest - rest[chosen[0]], axis=1)
    for _ in range(spec.markers - 1):
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        nearest = np.minimum(nearest, np.linalg.norm(rest - rest[nxt], axis=1))
    return np.sort(free[chosen])


def sample_goal_action(
    rng: np.random.Generator, goal: GoalSpec, probes: ProbeSpec, components: int
) -> FloatArray:
    """One admissible probe action (K * P,), float64, in [-1, 1], drawn with ``rng``.

    Normal part: a fraction of the largest force drawn uniformly from ``force_fraction_range``
    (with a random sign in grasp mode, which may pull). Tangential part: uniform over the unit disk,
    which the probe map scales into the friction cone.
    """
    k = probes.count
    lo, hi = goal.force_fraction_range
    normal = rng.uniform(lo, hi, size=k)
    if probes.mode == "grasp":
        normal = normal * rng.choice(np.array([-1.0, 1.0]), size=k)
    if components == 1:
        return normal
    angle = rng.uniform(0.0, 2.0 * math.pi, size=k)
    radius = np.sqrt(rng.uniform(0.0, 1.0, size=k))
    return np.stack([normal, radius * np.cos(angle), radius * np.sin(angle)], axis=1).reshape(-1)


def settle_steps(goal: GoalSpec, sim: SimulationSpec) -> int:
    """Physics steps that simulate ``settle_time_s`` at the scene's ``dt_s``."""
    return max(1, math.ceil(goal.settle_time_s / sim.dt_s - 1e-9))


def settle_model(model: Model, geometry: Model, goal: GoalSpec) -> Model:
    """The model that settles goals, in ``[goal] settle_dtype``: the physics ``model`` or its float64
    ``geometry`` twin where one has that dtype, else a copy of the twin in it (so goals do not depend
    on the physics' dtype)."""
    for candidate in (model, geometry):
        if candidate.dtype == goal.settle_dtype:
            return candidate
    return replace(geometry, dtype=goal.settle_dtype)


def settled_start(built: BuiltScene, settle_model: Model, geometry: Model) -> FloatArray:
    """The shape the scene settles to with no action over ``[episode] start_settle_s`` from rest (e.g.
    sagged under gravity onto its support), (N, 3), float64: where its episodes start."""
    scene = built.scene
    steps = max(1, round(scene.episode.start_settle_s / scene.simulation.dt_s))
    sim = built.simulator(settle_model, substeps=steps)
    what = "settling the start shape with no action ([episode] start_settle_s)"
    return settle_stages(sim, [(Control(), steps)], scene.source, what, geometry, 1)[0]


def settle(sim: Simulator, f_ext: FloatArray, source: str, physics: Model | None = None) -> FloatArray:
    """Hold the per-vertex forces ``f_ext`` (B, N, 3), N, on the rest state for one advance of ``sim``.

    ``sim`` is the settling simulator (the settling model, :func:`settle_model`, with the settle step
    count as its substeps) and ``physics`` the env's own model (default: the same). Returns the settled
    positions (B, N, 3), float64 (see :func:`settle_stages`).
    """
    what = "holding an admissible probe force"
    return settle_stages(sim, [(Control(f_ext), sim.substeps)], source, what, physics, f_ext.shape[0])


def settle_stages(
    sim: Simulator,
    stages: Sequence[tuple[Control, int]],
    source: str,
    what: str,
    physics: Model | None = None,
    size: int | None = None,
) -> FloatArray:
    """Run ``stages`` (a control and its step count each) from the rest state with ``sim``'s model.

    Returns the settled positions (B, N, 3), float64, as ``physics``'s rest positions plus the
    settled displacement, so a float32 settle adds only its round-off, not float32's rounding of the
    rest shape. ``size``: B (default: the first control's tool or force rows).

    A goal whose settling diverges is a scene error (forces too large for the model at this step),
    not an episode outcome: it raises ``RuntimeError`` rather than hand out a non-finite goal.
    """
    model = sim.model
    physics = model if physics is None else physics
    if size is None:
        first = stages[0][0]
        rows = first.tool_position if first.tool_position is not None else first.f_ext
        assert rows is not None
        size = int(np.shape(rows)[0])
    state = model.state(size)
    steps = 0
    with np.errstate(all="ignore"):  # divergence is detected by the guard just below
        for control, n in stages:
            state = sim.advance(state, control, substeps=n)
            steps += n
        bad = sim.inspect(state).unstable
    if bad.any():
        raise RuntimeError(
            f"{source}: goal sampling diverged: {what} for {steps} steps of dt_s = {sim.dt_s:g} s made the"
            " simulation unstable; lower [probes] max_force_n, [goal] force_fraction_range or"
            " [tools] goal_depth_range_m, or [simulation] dt_s"
        )
    displacement = state.x.astype(np.float64) - model.rest_positions.astype(np.float64)
    rest: FloatArray = physics.rest_positions.astype(np.float64) + displacement
    return rest
