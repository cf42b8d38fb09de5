"""The measured grid (backend x integrator x mesh x batch), compile times and the side studies."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field

import numba
import numpy as np

from benchmarks.common import ROOT, has_mujoco, log, sized_best_of
from benchmarks.physics.cases import (
    DT_REPORT,
    Row,
    Runner,
    call_per_step_runner,
    kernel_runner,
    mujoco_runner,
    simulator_runner,
    sphere,
    start_state,
)
from cavity_env.physics import INTEGRATORS, Model, Simulator, kernels, stable_dt, top_mode

KERNEL = ("explicit_euler", "semi_implicit_euler", "rk4")
"""The schemes with a fused kernel."""

NUMPY_ONLY = ("implicit_euler", "adaptive_rk")
"""Schemes on the NumPy reference only (measured once registered in INTEGRATORS)."""

SLOW_CALL_S = 3.0
"""A warm-up call slower than this is the only measurement (NumPy at 10242 x 64)."""

MUJOCO_PAIRS = (("euler", "semi_implicit_euler"), ("rk4", "rk4"))
"""MuJoCo's integrators and ours they run beside (MuJoCo's Euler is semi-implicit)."""


@dataclass
class Grid:
    """What one run measures."""

    subdivisions: tuple[int, ...]
    batches: tuple[int, ...]
    budget_s: float
    """Wall time one timed call aims at, s."""
    repeats: int
    side_subdivisions: int = 3
    """Mesh of the side studies (3: 642 vertices)."""


@dataclass
class Measured:
    """The rows of a run and what the report needs beside them."""

    rows: list[Row] = field(default_factory=list)
    stable_1ms: dict[tuple[int, str], bool] = field(default_factory=dict)
    """(vertices, integrator) -> whether 1 ms is within the stable-step estimate."""
    skipped: list[str] = field(default_factory=list)
    """Integrators of :data:`NUMPY_ONLY` not registered when this ran."""
    mujoco: bool = True
    """False if MuJoCo was not importable (its rows are missing)."""


def _timed(run: Runner, grid: Grid, repeats: int | None = None, retry: bool = False) -> tuple[float, ...]:
    t = sized_best_of(run, grid.budget_s, repeats or grid.repeats, retry=retry, slow_call_s=SLOW_CALL_S)
    return t.best_s * 1e6, t.median_s * 1e6, t.cpu_s * 1e6


def measure(grid: Grid) -> Measured:
    """Every backend x integrator x mesh x batch of the grid."""
    out = Measured(mujoco=has_mujoco())
    numpy_only = [name for name in NUMPY_ONLY if name in INTEGRATORS]
    out.skipped = [n for n in NUMPY_ONLY if n not in INTEGRATORS]
    rows = out.rows
    for sub in grid.subdivisions:
        models = {dt: sphere(sub, dt) for dt in ("float64", "float32")}
        m64 = models["float64"]
        n = m64.n_vertices
        mode = top_mode(m64)
        dts = {name: min(DT_REPORT, 0.5 * stable_dt(m64, name, mode)) for name in KERNEL}
        for name in (*KERNEL, "implicit_euler"):
            if name in INTEGRATORS:
                out.stable_1ms[(n, name)] = stable_dt(m64, name, mode) >= DT_REPORT
        for batch in grid.batches:
            for integ in KERNEL:
                for dtype, model in models.items():
                    log(f"kernel {integ} {dtype} N={n} B={batch}")
                    best, med, cpu = _timed(kernel_runner(model, batch, integ, dts[integ]), grid, retry=True)
                    layout = kernels.layout(model, batch)[0] if batch > 1 else "scalar"
                    serial = batch == 1 or numba.get_num_threads() == 1
                    cpu = cpu if serial else math.nan  # the thread clock misses the other threads
                    rows.append(Row("numba", integ, dtype, n, batch, dts[integ], best, med, cpu, layout))
                log(f"numpy {integ} N={n} B={batch}")
                best, med, cpu = _timed(
                    simulator_runner(m64, batch, integ, dts[integ], "numpy"), grid, max(2, grid.repeats - 2)
                )
                rows.append(Row("numpy", integ, "float64", n, batch, dts[integ], best, med, cpu))
            for integ in numpy_only:
                rows.append(_numpy_only(rows, m64, batch, integ, grid))
        if out.mujoco:
            for integ, ours in MUJOCO_PAIRS:
                log(f"mujoco {integ} N={n}")
                run, diverged = mujoco_runner(m64, f"mujoco_{integ}", dts[ours])
                best, med, cpu = _timed(run, grid)
                note = "diverged" if diverged() else ""
                rows.append(Row("mujoco", integ, "float64", n, 1, dts[ours], best, med, cpu, note=note))
    return out


def _numpy_only(rows: list[Row], model: Model, batch: int, integ: str, grid: Grid) -> Row:
    """One row of an integrator without a kernel at dt = 1 ms; a failing solver is a result."""
    n = model.n_vertices
    smaller = [r for r in rows if (r.integrator, r.vertices) == (integ, n) and math.isfinite(r.best_us)]
    if smaller and smaller[-1].best_us * 1e-6 * batch / smaller[-1].batch > 10 * SLOW_CALL_S:
        # one NumPy call would take minutes (its environments run one after another)
        guess = smaller[-1].best_us * batch / smaller[-1].batch
        note = f"not timed: ~{guess * 1e-6:.0f} s/step from B = {smaller[-1].batch}, linear in B"
        return Row("numpy", integ, "float64", n, batch, DT_REPORT, math.nan, math.nan, note=note)
    log(f"numpy {integ} N={n} B={batch}")
    try:
        best, med, cpu = _timed(simulator_runner(model, batch, integ, DT_REPORT, "numpy"), grid, 2)
    except Exception as exc:  # a solver that fails is a result, not a crash of the benchmark
        note = f"{type(exc).__name__}: {exc}"[:80]
        return Row("numpy", integ, "float64", n, batch, DT_REPORT, math.nan, math.nan, note=note)
    return Row("numpy", integ, "float64", n, batch, DT_REPORT, best, med, cpu)


COMPILE_SCRIPT = """\
import sys, time; t = time.perf_counter()
from benchmarks.physics.cases import kernel_runner, sphere
for dt in sys.argv[1].split(","):
    for b in map(int, sys.argv[2].split(",")): kernel_runner(sphere(1, dt), b, "rk4", 1e-4)(1)
print(time.perf_counter() - t)
"""
"""The first kernel calls of a fresh process, for the precisions and batch sizes in its arguments."""

COMPILED = (("float64", "float32"), (1, 5, 64))
"""Precisions and batch sizes of the compile measurement: scalar (B = 1, 5) and lanes (B = 64) layouts."""


def compile_times(
    cold: bool = True, compiled: tuple[tuple[str, ...], tuple[int, ...]] = COMPILED
) -> dict[str, float]:
    """Seconds of the first kernel calls in a fresh process: ``cold`` (an empty numba cache, then
    ``cached`` from it) or ``cached`` only (numba's usual cache: run it after the kernels have run)."""
    args = [",".join(compiled[0]), ",".join(map(str, compiled[1]))]
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache} if cold else dict(os.environ)
        for name in ("cold", "cached") if cold else ("cached",):
            res = subprocess.run(
                [sys.executable, "-c", COMPILE_SCRIPT, *args],
                env=env,
                cwd=ROOT,
                capture_output=True,
                text=True,
                check=True,
            )
            out[name] = float(res.stdout.strip().splitlines()[-1])
    return out


def side_studies(grid: Grid) -> tuple[int, dict[str, float]]:
    """Denormals, per-call overhead and one-thread throughput on the grid's side mesh, RK4, float64:
    its vertex count and CPU microseconds per step of each case."""
    model = sphere(grid.side_subdivisions)
    prepared = Simulator(model, dt_s=1e-4, backend="numba").prepared
    out: dict[str, float] = {}
    x0, v0 = start_state(model, 1)
    for label, scale in (("start state", 1.0), ("velocities ~1e-310 (decayed towards rest)", 1e-308)):
        for ftz in (True, False):
            x = model.rest_positions[None] + (x0 - model.rest_positions[None]) * scale
            v = v0 * scale

            def run(steps: int, x: np.ndarray = x, v: np.ndarray = v, ftz: bool = ftz) -> None:
                xs, vs = x.copy(), v.copy()
                kernels.advance(prepared, xs, vs, None, 1e-4, steps, "rk4", flush_denormals=ftz)

            out[f"B = 1, {label}, flush_denormals={ftz}"] = _timed(run, grid)[2]
    out["B = 1, Simulator.advance(substeps=1), one call per step"] = _timed(
        call_per_step_runner(model, "rk4", 1e-4), grid
    )[2]
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one_thread = kernel_runner(model, 64, "rk4", 1e-4)
        out["B = 64 on 1 thread, per environment"] = _timed(one_thread, grid, retry=True)[2] / 64
    finally:
        numba.set_num_threads(threads)
    return model.n_vertices, out
