"""Workloads, timed runs, errors and stability bisection for the speed/accuracy study (``tradeoff.py``).

A *case* is one sphere model (mesh resolution, stiffness, mass, precision) built through the scene
layer from ``scenarios/press_sphere.toml``. A *workload* is a piecewise-constant schedule of external
forces over control periods of ``CONTROL_S``:

- ``press``: the paper's experiment - a force spread evenly over the top cap, on for a while, then off;
- ``reach``: a CavityReach-like episode - two probes at fixed sites pushing with fixed, seeded actions
  that change every control period; their forces are spread by the env's smooth patch kernel.

Every physics step divides the control period, so force changes fall on step boundaries and each
scheme keeps its order across them. A run samples the positions at the end of each control period;
its error is measured against a converged reference run on the same mesh.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cavity_env.mesh import cap_vertices
from cavity_env.physics import Model, State, stable_dt, step, top_mode, total_energy, unstable_mask
from cavity_env.physics.adaptive import StepLimitError
from cavity_env.physics.implicit import SolverError
from cavity_env.physics.integrators import INTEGRATORS, make_integrator
from cavity_env.physics.model import FloatArray
from cavity_env.physics.stability import TopMode
from cavity_env.scene import build_mesh, build_model, load_scene

CONTROL_S = 0.02
"""Control period of both workloads, s (the default CavityReach scene's: 2 ms x 10 substeps)."""

FRACTIONS = {
    "explicit_euler": (1.5, 1.0, 0.9, 0.5, 0.25, 0.1, 0.05),
    "semi_implicit_euler": (1.5, 1.0, 0.9, 0.5, 0.25, 0.1, 0.05),
    "rk4": (1.5, 1.2, 1.0, 0.9, 0.5, 0.25, 0.1),
}
"""Physics steps of the explicit schemes, as fractions of each one's own stable-step estimate."""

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
    mesh_vertices: Any = field(repr=False)
    """Rest vertices of the mesh, (N, 3), m (for selections)."""

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return self.model.n_vertices

    def estimate_s(self, integrator: str) -> float:
        """The model's stable-step estimate for ``integrator``, s."""
        return stable_dt(self.model, integrator, self.mode)


_MODES: dict[tuple[float, ...], TopMode] = {}


def make_case(
    subdivisions: int,
    ks: float = PAPER_KS,
    ks_shape: float | None = None,
    total_mass_kg: float = 0.1,
    dtype: str = "float64",
    mode: TopMode | None = None,
    damping_scale: float = 1.0,
) -> Case:
    """The press_sphere scene at ``subdivisions`` with the given material.

    ks_shape = ks / 10 by default; kd and gamma are the paper's (0.05, 0.02 N s/m) times
    ``damping_scale``.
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
    if mode is None:
        # top_mode's sparse eigen-solve takes minutes at 10242 vertices on a loaded machine: once per model
        mode = _MODES[key] if key in _MODES else top_mode(model)
    _MODES[key] = mode
    return Case(subdivisions, ks, ks_shape, total_mass_kg, dtype, model, mode, mesh.vertices)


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


def _wendland_c2(r: FloatArray) -> FloatArray:
    # The env's patch kernel (cavity_env.envs.probes.wendland_c2), repeated so this study needs only
    # the physics and scene layers.
    s = np.clip(1.0 - r, 0.0, None)
    return s**4 * (4.0 * r + 1.0)


def reach_workload(
    case: Case, periods: int, max_force_n: float = 0.5, patch_radius_m: float = 0.015, seed: int = 0
) -> Workload:
    """A CavityReach-like episode: two push probes with fixed seeded actions, one per control period.

    Each action is a normal push in [0, max_force_n * ks / PAPER_KS] plus a tangential part inside the
    friction cone (mu = 0.5), as the env's ``push`` mode maps actions in [-1, 1].
    """
    model = case.model
    rest = model.rest_positions.astype(np.float64)
    centre = rest.mean(axis=0)
    radial = (rest - centre) / np.linalg.norm(rest - centre, axis=1, keepdims=True)
    sites = [int(np.argmax(radial @ (np.asarray(d) / np.linalg.norm(d)))) for d in PROBE_DIRECTIONS]
    weights = []
    for s in sites:
        w = _wendland_c2(np.linalg.norm(rest - rest[s], axis=1) / patch_radius_m)
        w = np.where(model.pinned, 0.0, w * model.mass.astype(np.float64))  # area-weighted, as the env
        weights.append(w / w.sum())
    normal = radial[sites]
    t1 = np.cross(normal, np.array([0.0, 0.0, 1.0]))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normal, t1)
    rng = np.random.default_rng(seed)
    f_max = max_force_n * case.ks / PAPER_KS
    forces = []
    for _ in range(periods):
        a = rng.uniform(-1.0, 1.0, size=(len(sites), 3))
        f_n = f_max * np.clip(a[:, 0], 0.0, None)
        t = a[:, 1:] / np.maximum(np.linalg.norm(a[:, 1:], axis=1), 1.0)[:, None]
        f_probe = -f_n[:, None] * normal + 0.5 * f_n[:, None] * (t[:, :1] * t1 + t[:, 1:] * t2)
        forces.append(sum(w[:, None] * f for w, f in zip(weights, f_probe, strict=True)))
    return Workload("reach", tuple(forces))


@dataclass
class RunResult:
    """Positions sampled at the end of each control period, and what the run cost."""

    samples: FloatArray
    """Positions (S, N, 3), float64, m; S < periods if the run diverged."""
    wall_s: float
    """Wall time of the stepping, s."""
    unstable: bool
    """True if the guard flagged the state, or the integrator gave up (solver / step limit)."""
    note: str = ""
    """Why the run stopped early, if it did."""
    evaluations: int = 0
    """Force evaluations (adaptive_rk only)."""
    skipped: bool = False
    """True if the run was stopped because it was projected to exceed its time budget."""
    cpu_s: float = math.nan
    """CPU time of this process during the stepping, s (robust to time-sharing on a loaded machine)."""


def substeps_for(dt_s: float) -> int:
    """Steps per control period for a requested step: the fewest with ``CONTROL_S / n <= dt_s``."""
    return max(1, math.ceil(CONTROL_S / dt_s * (1.0 - 1e-12)))


REPEAT_BELOW_S = 0.3
"""Runs faster than this are repeated (three times in all) and the best time kept: the machine is shared."""


def run(
    case: Case,
    workload: Workload,
    integrator: str,
    substeps: int,
    options: dict[str, Any] | None = None,
    backend: str = "auto",
    budget_s: float = math.inf,
) -> RunResult:
    """Run ``workload`` with ``substeps`` steps of ``integrator`` per control period.

    A run projected (from its first second) to take longer than ``budget_s`` is stopped and marked
    ``skipped``: the grid is sized to a wall-time budget, not to every combination. Short runs are
    repeated and timed by their best pass (the trajectory is deterministic, so every pass is the same).
    """
    result = _run_once(case, workload, integrator, substeps, options, backend, budget_s)
    for _ in range(2):
        if result.wall_s >= REPEAT_BELOW_S or result.skipped:
            break
        again = _run_once(case, workload, integrator, substeps, options, backend, budget_s)
        result.wall_s = min(result.wall_s, again.wall_s)
        result.cpu_s = min(result.cpu_s, again.cpu_s)
    return result


def _run_once(
    case: Case,
    workload: Workload,
    integrator: str,
    substeps: int,
    options: dict[str, Any] | None,
    backend: str,
    budget_s: float,
) -> RunResult:
    model = case.model
    dt = CONTROL_S / substeps
    info = INTEGRATORS[integrator]
    # Stateful integrators (adaptive step memory and statistics) run as one instance for the whole run.
    stateful = not info.kernel or backend == "numpy"
    integ: Any = make_integrator(integrator, **(options or {})) if stateful else integrator
    if integrator == "adaptive_rk":
        dt, substeps = CONTROL_S, 1  # it subdivides each control period itself
    state = model.state()
    fdt = model.float_dtype
    forces = [np.ascontiguousarray(f[None], dtype=fdt) for f in workload.forces]
    samples = []
    unstable, skipped, note = False, False, ""
    elapsed = cpu = 0.0  # time in step() only: the guard and the sampling are the study's, not the run's
    for f in forces:
        start, cpu_start = time.perf_counter(), time.process_time()
        try:
            with np.errstate(all="ignore"):
                state = step(model, state, f, dt, substeps=substeps, integrator=integ, backend=backend)
        except (StepLimitError, SolverError) as err:
            unstable, note = True, f"{type(err).__name__}"
            break
        finally:
            elapsed += time.perf_counter() - start
            cpu += time.process_time() - cpu_start
        if unstable_mask(model, state.x, state.v)[0]:
            unstable, note = True, "guard"
            break
        samples.append(state.x[0].astype(np.float64))
        # Projected from CPU time: on a shared machine wall time would skip runs for others' load.
        projected = cpu / len(samples) * workload.periods
        if cpu > 1.0 and projected > budget_s and len(samples) < workload.periods:
            note, skipped = f"skipped: projected {projected:.0f} s", True
            break
    evals = integ.total_stats.evaluations if integrator == "adaptive_rk" else 0
    shape = (0, model.n_vertices, 3)
    stacked = np.stack(samples) if samples else np.zeros(shape)
    return RunResult(stacked, elapsed, unstable, note, evals, skipped, cpu)


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel scheme in both precisions before any timing."""
    for dtype in ("float64", "float32"):
        case = make_case(1, dtype=dtype)
        f = np.zeros((1, case.n_vertices, 3), dtype=case.model.float_dtype)
        for name in ("explicit_euler", "semi_implicit_euler", "rk4"):
            for force in (None, f):
                step(case.model, case.model.state(), force, 1e-4, substeps=2, integrator=name)


def trajectory_error(result: RunResult, reference: RunResult, rest: FloatArray) -> float:
    """Largest RMS vertex distance to the reference over the samples, over the reference's largest RMS
    displacement from rest (so 0.01 = 1 % of the motion); ``inf`` if the run diverged."""
    if result.unstable or len(result.samples) != len(reference.samples):
        return math.inf
    diff = np.sqrt(np.mean(np.sum((result.samples - reference.samples) ** 2, axis=2), axis=1))
    motion = np.sqrt(np.mean(np.sum((reference.samples - rest) ** 2, axis=2), axis=1))
    return float(np.max(diff) / np.max(motion))


# ---------------------------------------------------------------------------------------------------
# Stability limits by bisection

PERTURBATION_M = 1e-6
"""Random initial displacement of the bisection runs, m: small, so the model stays linear about rest."""

LIMIT_STEPS = 2000
"""Steps of each bisection trial."""

BLOWUP_ENERGY_FACTOR = 100.0
"""A trial is unstable when its energy ends above this multiple of the initial energy (or non-finite)."""


def perturbed_state(model: Model, seed: int = 0) -> State:
    """Rest plus a seeded random displacement of ``PERTURBATION_M`` at free vertices, zero velocity."""
    rng = np.random.default_rng(seed)
    state = model.state()
    d = rng.standard_normal(state.x.shape) * PERTURBATION_M
    d[:, model.pinned] = 0.0
    state.x = (state.x + d).astype(model.float_dtype)
    return state


def diverges(advance: Callable[[int], tuple[FloatArray, FloatArray]], model: Model, steps: int) -> bool:
    """True if ``advance(steps)`` -> (x, v) ends non-finite, flagged by the guard, or with energy x100."""
    x0 = perturbed_state(model)
    e0 = float(total_energy(model, x0.x.astype(np.float64), x0.v.astype(np.float64))[0])
    with np.errstate(all="ignore"):
        x, v = advance(steps)
        if unstable_mask(model, x, v)[0]:
            return True
        e = float(total_energy(model, x.astype(np.float64), v.astype(np.float64))[0])
    return not (math.isfinite(e) and e <= BLOWUP_ENERGY_FACTOR * e0)


def ours_advance(
    model: Model, integrator: str, dt_s: float
) -> Callable[[int], tuple[FloatArray, FloatArray]]:
    """A ``steps -> (x, v)`` runner of our integrator from the perturbed state (kernel where it exists)."""

    def advance(steps: int) -> tuple[FloatArray, FloatArray]:
        state = perturbed_state(model)
        try:
            out = step(model, state, None, dt_s, substeps=steps, integrator=integrator)
        except (StepLimitError, SolverError):
            nan = np.full_like(state.x, np.nan)
            return nan, nan
        return out.x, out.v

    return advance


def bisect_limit(
    is_unstable: Callable[[float], bool], guess_s: float, rel_tol: float = 0.01, max_factor: float = 1e4
) -> tuple[float, float]:
    """Bracket ``[stable, unstable]`` steps around ``guess_s`` and halve it (in log) to ``rel_tol``.

    Returns ``(largest stable, smallest unstable)`` found; the second is ``inf`` when nothing up to
    ``max_factor * guess_s`` diverged, the first 0 when nothing down to ``guess_s / max_factor`` held.
    """
    lo, hi = guess_s, guess_s
    if is_unstable(guess_s):
        while is_unstable(lo):
            lo /= 1.5
            if lo < guess_s / max_factor:
                return 0.0, lo * 1.5
        hi = lo * 1.5
    else:
        while not is_unstable(hi):
            hi *= 1.5
            if hi > guess_s * max_factor:
                return hi, math.inf
        lo = hi / 1.5
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if is_unstable(mid) else (mid, hi)
    return lo, hi
