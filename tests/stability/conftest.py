"""Shared helpers of the stability suite: scenes at the edges, probe-like forces and honest outcomes.

Every case ends in one of three honest outcomes, and :func:`simulate` tells which:

- ``"stable"``: every state finite and never flagged by the guard (and, where the test can check it,
  close to a converged reference);
- ``"flagged"``: the guard (``unstable_mask``) flagged the state, or the integrator gave up with its
  own error (``StepLimitError``, ``SolverError``) - the run is reported unstable, never continued;
- a clear error at load (``SceneError`` / ``MeshError``) - raised before any simulation.

Anything else (a non-finite state the guard missed, another exception, a run over its time budget)
fails the test.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics import Model, State, probes, step, unstable_mask
from cavity_env.physics.adaptive import StepLimitError
from cavity_env.physics.implicit import SolverError
from cavity_env.physics.integrators import INTEGRATORS, make_integrator
from cavity_env.scene import BuiltScene, build_scene, load_scene

RUN_BUDGET_S = 60.0
"""Longest one case may simulate: a slower case counts as a hang (generous: a first call may compile
kernels, and CI machines are shared)."""

BOUNDED_OPTIONS: dict[str, dict[str, Any]] = {
    "adaptive_rk": {"max_steps": 400},
    "implicit_euler": {"on_failure": "nan"},
}
"""Integrator options that keep a stiff or diverging case bounded in time (and report failure)."""


def built_sphere(overrides: Mapping[str, Any] | None = None) -> BuiltScene:
    """The default env scene (162-vertex sphere), overridden and built (may raise SceneError)."""
    return build_scene(load_scene("sphere", overrides or {}))


def probe_forces(model: Model, rng: np.random.Generator, magnitude_n: float, periods: int) -> FloatArray:
    """Probe-like external forces (periods, N, 3), N: two random probes, one set of actions per period.

    The env's own force model (:mod:`cavity_env.physics.probes`): each period two free sites, a push
    of up to ``magnitude_n`` with a tangential part inside a friction cone of 0.5, spread by the
    Wendland patch over three mean edge lengths.
    """
    normals = probes.rest_normals(model)
    radius = 3.0 * float(np.mean(model.rest_length))
    free = np.flatnonzero(~model.pinned)
    out = np.zeros((periods, model.n_vertices, 3))
    for p in range(periods):
        sites = rng.choice(free, size=2, replace=False)[None]
        frames = probes.contact_frames(normals, sites)
        action = np.zeros((1, 2, 3))
        for k in range(2):
            tangent = frames[0, k, 1:] @ rng.normal(size=3)  # a random sliding direction (t1, t2)
            action[0, k, 0] = rng.uniform(0.0, magnitude_n) / magnitude_n
            action[0, k, 1:] = rng.uniform() * tangent / max(float(np.linalg.norm(tangent)), 1e-12)
        forces = probes.action_to_forces(
            frames, action.reshape(1, -1), mode="push", max_force_n=magnitude_n, friction_coefficient=0.5
        )
        out[p] = probes.vertex_forces(probes.patch_weights(model, sites, radius), forces)[0]
    return out


@dataclass
class Outcome:
    """How a run ended."""

    kind: str
    """"stable" or "flagged"."""
    states: list[State]
    """The committed (never flagged) state after each control period."""
    why: str = ""
    wall_s: float = 0.0

    @property
    def final(self) -> State:
        """The last committed state."""
        return self.states[-1]


def simulate(
    model: Model,
    forces: FloatArray,
    dt_s: float,
    substeps: int,
    integrator: str,
    start: State | None = None,
    options: Mapping[str, Any] | None = None,
) -> Outcome:
    """Run one control period of ``substeps`` steps per row of ``forces``, as the env does, and classify.

    Asserts the invariants of an honest outcome on the way: a state the guard passes is finite, and
    the run stays within :data:`RUN_BUDGET_S`.
    """
    opts = {**BOUNDED_OPTIONS.get(integrator, {}), **(options or {})}
    stateful = not INTEGRATORS[integrator].kernel
    integ: Any = make_integrator(integrator, **opts) if stateful else integrator
    state = model.state() if start is None else start
    states = [state]
    t0 = time.perf_counter()
    for f in forces:
        try:
            with np.errstate(all="ignore"):  # a diverging run overflows on purpose; the guard decides
                new = step(model, state, f[None], dt_s, substeps=substeps, integrator=integ)
        except (StepLimitError, SolverError) as err:
            return Outcome("flagged", states, type(err).__name__, time.perf_counter() - t0)
        if unstable_mask(model, new.x, new.v)[0]:
            return Outcome("flagged", states, "guard", time.perf_counter() - t0)
        assert np.isfinite(new.x).all() and np.isfinite(new.v).all(), "the guard passed a non-finite state"
        state = new
        states.append(state)
        elapsed = time.perf_counter() - t0
        assert elapsed < RUN_BUDGET_S, f"run exceeded {RUN_BUDGET_S} s: a hang"
    return Outcome("stable", states, "", time.perf_counter() - t0)


def relative_error(run: Outcome, reference: Outcome, model: Model) -> float:
    """Largest RMS distance to the reference over the periods, over the reference's largest RMS motion."""
    rest = model.rest_positions.astype(np.float64)
    x = np.stack([s.x[0].astype(np.float64) for s in run.states])
    xr = np.stack([s.x[0].astype(np.float64) for s in reference.states])
    diff = np.sqrt(np.mean(np.sum((x - xr) ** 2, axis=2), axis=1)).max()
    motion = np.sqrt(np.mean(np.sum((xr - rest) ** 2, axis=2), axis=1)).max()
    return float(diff / max(motion, 1e-300))
