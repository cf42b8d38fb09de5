"""The benchmark cavities, their start states, the timed runners of each backend, and a measured row."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cavity_env.mesh import build_topology, icosphere
from cavity_env.physics import Model, Simulator, State, kernels

DT_REPORT = 1e-3
"""The step of the real-time factor, s."""

Runner = Callable[[int], None]
"""``run(steps)``: ``steps`` physics steps from the same start state."""


def sphere(subdivisions: int, dtype: str = "float64") -> Model:
    """The benchmark cavity: icosphere, radius 5 cm, 0.1 kg, default material, nothing pinned."""
    return Model.from_topology(build_topology(icosphere(subdivisions, 0.05), 0.1), dtype=dtype)


def start_state(model: Model, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """Rest perturbed by 1 % of the radius, velocities ~1 cm/s (far from denormals), in the model's dtype."""
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((batch, model.n_vertices, 3))
    x = model.rest_positions + 0.01 * model.bounding_radius * noise
    v = 0.01 * rng.standard_normal(x.shape)
    return x.astype(model.dtype), v.astype(model.dtype)


@dataclass
class Row:
    """One measurement: ``best_us`` per step of the whole batch."""

    backend: str
    integrator: str
    dtype: str
    vertices: int
    batch: int
    dt_s: float
    best_us: float
    median_us: float
    cpu_us: float = math.nan
    layout: str = ""
    note: str = ""

    @property
    def env_steps_per_s(self) -> float:
        """Environment-steps per second."""
        return self.batch / (self.best_us * 1e-6)

    @property
    def rtf_1ms(self) -> float:
        """Simulated seconds per wall second of the whole batch at dt = 1 ms."""
        return DT_REPORT / (self.best_us * 1e-6)


def kernel_runner(model: Model, batch: int, integrator: str, dt: float, **kw: Any) -> Runner:
    """``steps`` kernel steps in one call, in place, from the start state: the kernel alone (no state
    copies, unlike :meth:`Simulator.advance`), on the simulator's prepared arrays. ``kw``: options of
    :func:`cavity_env.physics.kernels.advance` (``flush_denormals``)."""
    prepared = Simulator(model, dt_s=dt, integrator=integrator, backend="numba").prepared
    x0, v0 = start_state(model, batch)
    x, v = x0.copy(), v0.copy()

    def run(steps: int) -> None:
        x[...] = x0
        v[...] = v0
        kernels.advance(prepared, x, v, None, dt, steps, integrator, **kw)

    return run


def simulator_runner(model: Model, batch: int, integrator: str, dt: float, backend: str) -> Runner:
    """``steps`` steps in one :meth:`Simulator.advance` on ``backend``."""
    sim = Simulator(model, dt_s=dt, integrator=integrator, backend=backend)
    state = State(*start_state(model, batch))

    def run(steps: int) -> None:
        sim.advance(state, substeps=steps)

    return run


def call_per_step_runner(model: Model, integrator: str, dt: float) -> Runner:
    """``steps`` calls of :meth:`Simulator.advance`, one step each, B = 1: its per-call overhead."""
    sim = Simulator(model, dt_s=dt, integrator=integrator, backend="numba")
    state = State(*start_state(model, 1))

    def run(steps: int) -> None:
        for _ in range(steps):
            sim.advance(state)

    return run


def mujoco_runner(model: Model, integrator: str, dt: float) -> tuple[Runner, Callable[[], bool]]:
    """The same model in MuJoCo (``mujoco_euler`` or ``mujoco_rk4``), one environment: ``run(steps)``
    from the start state, and whether the last run diverged."""
    from benchmarks.common import mujoco_cavity

    cavity = mujoco_cavity.build(model.replace(dtype="float64"))
    cavity.set_integrator(integrator, dt)
    x0, v0 = start_state(model, 1)
    mujoco_cavity.quiet_warnings()  # divergence is read from data.warning

    def run(steps: int) -> None:
        cavity.reset(x0[0].astype(np.float64), v0[0].astype(np.float64))
        cavity.step(steps)

    return run, cavity.diverged
