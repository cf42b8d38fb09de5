"""The same cavity model in MuJoCo, for side-by-side speed, stable-step and accuracy comparisons.

The one MuJoCo builder of the benchmarks (the physics and tradeoff studies both use it). MuJoCo is in
the ``bench`` extra: import this module only when :func:`benchmarks.common.machine.has_mujoco` is true.

MuJoCo's 2D mesh flex has no edge stiffness, so the exact equivalent (see ``shared/MEASURED.md``) is a
1D ``flexcomp type="direct"``: its points are the mesh vertices, its elements the unique edges with
``<edge stiffness=ks damping=kd/>``; contacts and gravity are off; pinned vertices are flexcomp pins.
Each free vertex becomes a body with three slide joints whose stiffness is ``ks_shape`` (spring
reference 0 = the initial position: eq. 3's virtual node) and whose damping is ``gamma`` (eq. 1's node
damping); the lumped masses are copied onto the bodies. :func:`check_forces` holds MuJoCo's passive
force against our NumPy reference on a random state. Eq. 3's own damping ``kd_shape`` would become
isotropic joint damping here; the study's material has ``kd_shape = 0``, so the models are the same.

MuJoCo resets a diverging simulation silently (``mjWARN_BADQACC``, positions zeroed), so divergence is
read from ``data.warning`` as well as from non-finite values and the energy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from benchmarks.common.timing import Stopwatch, Timing, Trial, interleave
from cavity_env.physics import Model, total_energy, total_force
from cavity_env.physics.model import FloatArray, IntArray

INTEGRATORS = {
    "mujoco_euler": mujoco.mjtIntegrator.mjINT_EULER,
    "mujoco_rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "mujoco_implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
"""MuJoCo integrators of the comparison. Its Euler is semi-implicit with implicit joint damping."""


def quiet_warnings() -> None:
    """Keep MuJoCo's divergence warnings off stdout (the tables go there); ``data.warning`` keeps them."""
    mujoco.set_mju_user_warning(lambda message: None)


@dataclass
class MujocoCavity:
    """A compiled MuJoCo model of a :class:`Model` and the index maps between the two."""

    model: Any
    data: Any
    free: IntArray
    """Our indices of the free (unpinned) vertices, (F,)."""
    dofs: IntArray
    """MuJoCo dof index of each free vertex's x, y, z, (F * 3,)."""
    qpos: IntArray
    """MuJoCo qpos index of each free vertex's x, y, z, (F * 3,)."""
    rest: FloatArray
    """Rest positions of the free vertices, (F, 3), m."""

    def set_integrator(self, name: str, dt_s: float) -> None:
        """Select one of :data:`INTEGRATORS` and the time step."""
        self.model.opt.integrator = INTEGRATORS[name]
        self.model.opt.timestep = dt_s

    def reset(self, x: FloatArray | None = None, v: FloatArray | None = None) -> None:
        """Back to rest (or to positions ``x`` and velocities ``v``, (N, 3) each; pinned rows ignored)
        with cleared warnings."""
        mujoco.mj_resetData(self.model, self.data)
        if x is not None:
            self.data.qpos[self.qpos] = (x[self.free] - self.rest).ravel()
        if v is not None:
            self.data.qvel[self.dofs] = v[self.free].ravel()
        mujoco.mj_forward(self.model, self.data)

    def step(self, steps: int) -> None:
        """``steps`` calls of ``mj_step``."""
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)

    def set_force(self, f: FloatArray) -> None:
        """External forces (N, 3), N, on the free vertices."""
        self.data.qfrc_applied[self.dofs] = f[self.free].ravel()

    def positions(self, n_vertices: int, pinned_rest: FloatArray) -> FloatArray:
        """All vertex positions (N, 3), m (pinned ones at rest)."""
        x = pinned_rest.copy()
        x[self.free] = self.rest + self.data.qpos[self.qpos].reshape(-1, 3)
        return x

    def diverged(self) -> bool:
        """True on a bad-acceleration warning (MuJoCo then resets silently) or a non-finite state."""
        bad = self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
        return bool(bad or not np.all(np.isfinite(self.data.qpos)) or not np.all(np.isfinite(self.data.qvel)))

    def energy(self, model: Model) -> float:
        """Total energy of the state, J, evaluated by our diagnostics (the same model's energy)."""
        rest = model.rest_positions.astype(np.float64)
        x = self.positions(model.n_vertices, rest)
        v = np.zeros_like(x)
        v[self.free] = self.data.qvel[self.dofs].reshape(-1, 3)
        return float(total_energy(model, x[None], v[None])[0])


def build(model: Model) -> MujocoCavity:
    """The MuJoCo equivalent of ``model`` (surface and shape springs, node damping; nothing else)."""
    if model.terms.gravity or model.terms.volume:
        raise ValueError("mujoco_cavity: gravity and volume terms have no equivalent here")
    if model.kd_shape != 0.0 and model.terms.shape_springs:
        raise ValueError("mujoco_cavity: kd_shape != 0 would be isotropic in MuJoCo, not along dx")
    rest = model.rest_positions.astype(np.float64)
    points = " ".join(f"{c:.17g}" for c in rest.ravel())
    elements = " ".join(str(int(i)) for i in model.edges.ravel())
    pinned = np.flatnonzero(model.pinned)
    pin = f'<pin id="{" ".join(str(int(i)) for i in pinned)}"/>' if pinned.size else ""
    ks = model.ks if model.terms.surface_springs else 0.0
    kd = model.kd if model.terms.surface_springs else 0.0
    xml = f"""<mujoco>
  <option timestep="0.001" gravity="0 0 0"><flag contact="disable"/></option>
  <worldbody>
    <flexcomp name="cavity" type="direct" dim="1" point="{points}" element="{elements}"
              mass="{float(model.mass.sum())!r}" radius="0.001">
      <edge stiffness="{ks!r}" damping="{kd!r}"/>
      <contact contype="0" conaffinity="0"/>
      {pin}
    </flexcomp>
  </worldbody>
</mujoco>"""
    mj = mujoco.MjModel.from_xml_string(xml)
    free = np.flatnonzero(~model.pinned)
    body = mj.flex_vertbodyid[free]
    jnt = mj.body_jntadr[body]
    if np.any(mj.body_jntnum[body] != 3):
        raise RuntimeError("mujoco_cavity: expected three slide joints per free vertex")
    dofs = (mj.jnt_dofadr[jnt][:, None] + np.arange(3)).ravel()
    qpos = (mj.jnt_qposadr[jnt][:, None] + np.arange(3)).ravel()
    mj.body_mass[body] = model.mass[free]
    mj.jnt_stiffness[:] = model.ks_shape if model.terms.shape_springs else 0.0
    mj.qpos_spring[:] = 0.0
    mj.dof_damping[:] = model.gamma if model.terms.node_damping else 0.0
    data = mujoco.MjData(mj)
    mujoco.mj_setConst(mj, data)
    return MujocoCavity(mj, data, free, dofs, qpos, rest[free])


def check_forces(model: Model, cavity: MujocoCavity, seed: int = 0) -> float:
    """Largest difference of MuJoCo's passive force to ours on a random state, relative to our largest."""
    rng = np.random.default_rng(seed)
    n = model.n_vertices
    dx = rng.standard_normal((n, 3)) * 1e-3 * model.bounding_radius
    v = rng.standard_normal((n, 3)) * 1e-2
    dx[model.pinned] = 0.0
    v[model.pinned] = 0.0
    x = model.rest_positions.astype(np.float64) + dx
    cavity.reset(x, v)
    ours = total_force(model.replace(dtype="float64"), x[None], v[None])[0][cavity.free]
    theirs = cavity.data.qfrc_passive[cavity.dofs].reshape(-1, 3)
    cavity.reset()
    return float(np.max(np.abs(theirs - ours)) / np.max(np.abs(ours)))


def run_schedule(
    model: Model, cavity: MujocoCavity, forces: tuple[FloatArray, ...], substeps: int
) -> tuple[list[FloatArray], float, float, bool]:
    """Step ``substeps`` times per control period under each force; (samples, wall s, CPU s, diverged).

    The times count ``mj_step`` calls only, as the study times our physics calls only.
    """
    cavity.reset()
    rest = model.rest_positions.astype(np.float64)
    samples: list[FloatArray] = []
    clock = Stopwatch()
    for f in forces:
        cavity.set_force(f)
        with clock:
            cavity.step(substeps)
        if cavity.diverged():
            return samples, clock.wall_s, clock.cpu_s, True
        samples.append(cavity.positions(model.n_vertices, rest))
    return samples, clock.wall_s, clock.cpu_s, False


def time_per_step(cavity: MujocoCavity, steps: int, repeats: int = 3) -> Timing:
    """Seconds per ``mj_step`` from rest, best of ``repeats`` runs of ``steps`` steps (resets untimed)."""
    trial = Trial(lambda: cavity.step(steps), steps, prepare=cavity.reset)
    return interleave([trial], repeats)[0]


def diverges(model: Model, cavity: MujocoCavity, x0: FloatArray, steps: int, energy_factor: float) -> bool:
    """True if ``steps`` steps from positions ``x0`` warn, go non-finite, or end with energy x factor."""
    cavity.reset(x0)
    e0 = cavity.energy(model)
    cavity.step(steps)
    if cavity.diverged():
        return True
    with np.errstate(all="ignore"):  # a blown-up but finite state may overflow the energy: unstable
        e = cavity.energy(model)
    return not (math.isfinite(e) and e <= energy_factor * e0)
