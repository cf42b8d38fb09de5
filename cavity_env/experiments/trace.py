"""A press-release run's set-up and its recorded trace: the data both the run and its summary read.

:mod:`cavity_env.experiments.press_release` fills them; :mod:`cavity_env.experiments.summary` reduces a
trace to the figures of the reproduction table.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.physics import Model

PLAIN = "plain"
SHAPE_PRESERVING = "shape_preserving"
VARIANTS = (PLAIN, SHAPE_PRESERVING)
"""The two models of the paper's figure 2: (a) without and (b) with shape-preserving springs."""


@dataclass(frozen=True, eq=False)
class PressSetup:
    """Everything one press-release run needs, derived from a scene."""

    name: str
    """Scene name."""
    model: Model
    """The scene's model (its own terms; :meth:`model_for` toggles the shape springs)."""
    patch: IntArray
    """Free vertices under the press, (P,), int64."""
    direction: FloatArray
    """Unit press direction, (3,)."""
    force_n: float
    """Total press force, N (``[press] force_n``, or the pressure times the patch's area)."""
    press_s: float
    duration_s: float
    dt_s: float
    record_every_s: float
    integrator: str
    backend: str
    """The backend that runs ("numpy" until the fast kernel exists, else the scene's)."""
    options: Mapping[str, Any]
    """Integrator options from the scene."""
    patch_force_n: FloatArray | None = None
    """Press force on each patch vertex, (P,), N; None: ``force_n / P`` each (``[press] load =
    "force"``)."""

    @property
    def press_steps(self) -> int:
        """Steps with the force on."""
        return max(1, round(self.press_s / self.dt_s))

    @property
    def total_steps(self) -> int:
        """Steps of the whole run."""
        return max(self.press_steps + 1, round(self.duration_s / self.dt_s))

    @property
    def record_steps(self) -> int:
        """Steps between two samples of the time series."""
        return max(1, round(self.record_every_s / self.dt_s))

    @property
    def release_s(self) -> float:
        """Time of release as simulated (a whole number of steps), s."""
        return self.press_steps * self.dt_s

    def f_ext(self) -> FloatArray:
        """Press forces (1, N, 3), N: ``force_n / P`` (or :attr:`patch_force_n`) along ``direction`` on
        each patch vertex."""
        f = np.zeros((1, self.model.n_vertices, 3), dtype=self.model.float_dtype)
        if self.patch_force_n is None:
            f[0, self.patch] = self.force_n / len(self.patch) * self.direction
        else:
            f[0, self.patch] = self.patch_force_n[:, None] * self.direction
        return f

    def model_for(self, variant: str) -> Model:
        """The model of ``variant``: the scene's terms with the shape-preserving springs on or off."""
        if variant not in VARIANTS:
            raise ValueError(f"variant {variant!r} is not one of {list(VARIANTS)}")
        return self.model.replace(terms=replace(self.model.terms, shape_springs=variant == SHAPE_PRESERVING))


@dataclass(frozen=True, eq=False)
class Trace:
    """Time series of one model through press and release; NaN after a divergence."""

    variant: str
    t_s: FloatArray
    """Sample times, (T,), s."""
    shape_error: FloatArray
    """RMS displacement from rest over the bounding radius, (T,)."""
    volume_ratio: FloatArray
    """Enclosed volume over rest volume, (T,)."""
    dent_depth_m: FloatArray
    """Mean displacement of the patch vertices along the press direction, (T,), m."""
    kinetic_energy_j: FloatArray
    """(T,), J."""
    potential_energy_j: FloatArray
    """Elastic energy of the terms that are on, (T,), J."""
    momentum_kg_m_s: FloatArray
    """Linear momentum, (T, 3), kg m/s."""
    snapshot_t_s: FloatArray
    """Times of the stored shapes, (S,), s."""
    snapshots_m: FloatArray
    """Vertex positions at ``snapshot_t_s``, (S, N, 3), m."""
    unstable_at_s: float | None
    """First sample time at which the divergence guard fired or a solver gave up, s (None if stable)."""
    failure: str | None
    """What ended the run early (None if stable)."""
    wall_s: float
    """Wall-clock time of the run, s."""
    positions_m: FloatArray | None = None
    """Vertex positions at every sample, (T, N, 3), m (only when asked for)."""

    @property
    def energy_j(self) -> FloatArray:
        """Kinetic plus potential energy, (T,), J."""
        return self.kinetic_energy_j + self.potential_energy_j

    @property
    def stable(self) -> bool:
        """True if the run never diverged."""
        return self.unstable_at_s is None
