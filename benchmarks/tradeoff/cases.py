"""The study's models (*cases*) and the external-force schedules they run (*workloads*).

A *case* is one sphere model (mesh resolution, stiffness, mass, precision) built through the scene
layer from ``scenarios/press_sphere.toml``. A *workload* is a piecewise-constant schedule of external
forces over control periods of ``CONTROL_S``:

- ``press``: the paper's experiment - a force spread evenly over the top cap, on for a while, then off;
- ``reach``: a CavityReach-like episode - two probes at fixed sites pushing with fixed, seeded actions
  that change every control period, through the env's probe force model
  (:mod:`cavity_env.physics.probes`: contact frames, Wendland patch, push actions in the friction cone).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cavity_env.mesh import cap_vertices
from cavity_env.physics import Model, stable_dt, top_mode
from cavity_env.physics import probes as probe_forces
from cavity_env.physics.model import FloatArray
from cavity_env.physics.stable_step import TopMode
from cavity_env.scene import build_mesh, build_model, load_scene

CONTROL_S = 0.02
"""Control period of both workloads, s (the default CavityReach scene's: 2 ms x 10 substeps)."""

PAPER_KS = 50.0
"""The paper's surface stiffness, N/m: forces scale with ks / PAPER_KS so every stiffness dents alike."""

PAPER_KD = 0.05
"""The paper's surface spring damping, N s/m (scenarios/press_sphere.toml)."""

PAPER_GAMMA = 0.02
"""The paper's node damping, N s/m."""


@dataclass(frozen=True, eq=False)
class Case:
    """One model of the study and its stability figures."""

    subdivisions: int
    ks: float
    ks_shape: float
    total_mass_kg: float
    dtype: str
    model: Model
    mode: TopMode
    """The model's highest mode at rest (of its float64 twin)."""
    mesh_vertices: Any = field(repr=False)
    """Rest vertices of the mesh, (N, 3), m (for selections)."""

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return self.model.n_vertices

    def estimate_s(self, integrator: str) -> float:
        """The model's stable-step estimate for ``integrator``, s."""
        return stable_dt(self.model, integrator, self.mode)


class Cases:
    """Builds cases, computing each material's top mode once (``top_mode``'s sparse eigen-solve takes
    minutes at 10242 vertices on a loaded machine)."""

    def __init__(self) -> None:
        self._modes: dict[tuple[float, ...], TopMode] = {}

    def make(
        self,
        subdivisions: int,
        ks: float = PAPER_KS,
        ks_shape: float | None = None,
        total_mass_kg: float = 0.1,
        dtype: str = "float64",
        damping_scale: float = 1.0,
    ) -> Case:
        """The press_sphere scene at ``subdivisions`` with the given material.

        ks_shape = ks / 10 by default; kd and gamma are the paper's (0.05, 0.02 N s/m) times
        ``damping_scale``. Both precisions of one material share its (float64) top mode.
        """
        ks_shape = ks / 10.0 if ks_shape is None else ks_shape
        scene = load_scene(
            "press_sphere",
            {
                "mesh.params.subdivisions": subdivisions,
                "material.ks": ks,
                "material.ks_shape": ks_shape,
                "material.total_mass_kg": total_mass_kg,
                "material.kd": PAPER_KD * damping_scale,
                "material.gamma": PAPER_GAMMA * damping_scale,
                "simulation.dtype": dtype,
            },
        )
        mesh = build_mesh(scene)
        model = build_model(scene, mesh)
        key = (subdivisions, ks, ks_shape, total_mass_kg, damping_scale)
        if key not in self._modes:
            self._modes[key] = top_mode(model if dtype == "float64" else model.replace(dtype="float64"))
        return Case(subdivisions, ks, ks_shape, total_mass_kg, dtype, model, self._modes[key], mesh.vertices)


@dataclass(frozen=True)
class Workload:
    """Piecewise-constant external forces: ``forces[k]`` (N, 3) N held for control period k."""

    name: str
    forces: tuple[FloatArray, ...]

    @property
    def periods(self) -> int:
        """Number of control periods."""
        return len(self.forces)

    @property
    def duration_s(self) -> float:
        """Simulated time, s."""
        return self.periods * CONTROL_S


def press_workload(case: Case, on_periods: int, off_periods: int, force_n: float = 1.0) -> Workload:
    """The paper's press-release: ``force_n * ks / PAPER_KS`` down on the top cap, then released."""
    model = case.model
    patch = cap_vertices(case.mesh_vertices, (0.0, 0.0, 1.0), 0.15)
    patch = patch[~model.pinned[patch]]
    on = np.zeros((model.n_vertices, 3))
    on[patch, 2] = -force_n * case.ks / PAPER_KS / len(patch)
    off = np.zeros_like(on)
    return Workload("press", (on,) * on_periods + (off,) * off_periods)


PROBE_DIRECTIONS = ((0.6, 0.0, 0.8), (-0.45, 0.55, 0.7))
"""Fixed probe sites of the reach workload: the vertices nearest these directions from the centroid."""

FRICTION_COEFFICIENT = 0.5
"""Of the reach workload's push probes."""


def reach_workload(
    case: Case, periods: int, max_force_n: float = 0.5, patch_radius_m: float = 0.015, seed: int = 0
) -> Workload:
    """A CavityReach-like episode: two push probes with fixed seeded actions, one per control period.

    Each probe's action (normal, two tangential components, uniform in [-1, 1]) becomes a force of at
    most ``max_force_n * ks / PAPER_KS`` as the env's ``push`` mode maps it, spread over the probe's
    patch of ``patch_radius_m``.
    """
    model = case.model
    rest = model.rest_positions.astype(np.float64)
    centre = rest.mean(axis=0)
    radial = (rest - centre) / np.linalg.norm(rest - centre, axis=1, keepdims=True)
    sites = np.array(
        [[int(np.argmax(radial @ (np.asarray(d) / np.linalg.norm(d)))) for d in PROBE_DIRECTIONS]]
    )
    frames = probe_forces.contact_frames(probe_forces.rest_normals(model), sites)  # (1, K, 3, 3)
    weights = probe_forces.patch_weights(model, sites, patch_radius_m)  # (1, K, N)
    rng = np.random.default_rng(seed)
    forces = []
    for _ in range(periods):
        action = rng.uniform(-1.0, 1.0, size=(1, sites.shape[1] * 3))
        f_probe = probe_forces.action_to_forces(
            frames,
            action,
            mode="push",
            max_force_n=max_force_n * case.ks / PAPER_KS,
            friction_coefficient=FRICTION_COEFFICIENT,
        )
        forces.append(probe_forces.vertex_forces(weights, f_probe)[0])
    return Workload("reach", tuple(forces))
