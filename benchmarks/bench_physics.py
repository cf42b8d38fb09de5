"""Physics speed: the numba kernel against the NumPy reference and MuJoCo, per integrator, mesh and batch.

Run from the repository root::

    python -m benchmarks.bench_physics            # ~10 min; writes benchmarks/results/physics.{md,csv}
    python -m benchmarks.bench_physics --quick    # 162 and 642 vertices, B = 1 and 16; prints only

Icospheres of radius 5 cm (subdivisions 2-5 = 162-10242 vertices), 0.1 kg, the default material of
:class:`~cavity_env.physics.Model`. Times are ``time.perf_counter`` over whole calls, the best (and the
median, in the CSV) of several repeats from the same perturbed start state; the machine is shared and
noisy, so compare ratios taken in this one run. Fixed-step schemes are timed at a step they are stable
at (their cost does not depend on it); the real-time factor is quoted for dt = 1 ms and the table says
whether 1 ms itself is stable. Implicit Euler and the adaptive pair are timed at dt = 1 ms, where their
cost does depend on the step. MuJoCo runs the same mesh as a 1D ``flexcomp type="direct"`` (see
``shared/MEASURED.md``), one environment, at the same step; ``data.warning`` is checked for divergence.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numba
import numpy as np

from benchmarks.machine import cpu_model
from cavity_env.physics import INTEGRATORS, Model, State, kernels, simulate, stable_dt, top_mode

KERNEL = ("explicit_euler", "semi_implicit_euler", "rk4")
NUMPY_ONLY = ("implicit_euler", "adaptive_rk")  # measured once registered in INTEGRATORS
ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
DT_REPORT = 1e-3  # s, the step of the real-time factor
TARGET_RK4_US = 25.0  # one RK4 step, 642 vertices, B = 1
TARGET_BATCH_RATE = 80_000.0  # env-substeps/s, RK4, 642 vertices, B = 64
SLOW_CALL_S = 3.0  # a warm-up call slower than this is the only measurement (NumPy at 10242 x 64)


def log(msg: str) -> None:
    """Progress on stderr (the tables go to stdout)."""
    print(msg, file=sys.stderr, flush=True)


def sphere(subdivisions: int, dtype: str = "float64") -> Model:
    """The benchmark cavity: icosphere, radius 5 cm, 0.1 kg, default material."""
    try:
        from cavity_env.mesh import build_topology, icosphere

        return Model.from_topology(build_topology(icosphere(subdivisions, 0.05), 0.1), dtype=dtype)
    except ImportError:  # the same mesh straight from trimesh, uniform masses
        import trimesh

        mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.05)
        p, e = np.asarray(mesh.vertices), np.asarray(mesh.edges_unique)
        topo = SimpleNamespace(
            vertices=p,
            faces=np.asarray(mesh.faces),
            edges=e,
            rest_length=np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1),
            mass=np.full(len(p), 0.1 / len(p)),
            pinned=np.zeros(len(p), dtype=bool),
        )
        return Model.from_topology(topo, dtype=dtype)


def start_state(model: Model, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """Rest perturbed by 1 % of the radius, velocities ~1 cm/s (far from denormals)."""
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((batch, model.n_vertices, 3))
    x = model.rest_positions + 0.01 * model.bounding_radius * noise
    v = 0.01 * rng.standard_normal(x.shape)
    return x.astype(model.dtype), v.astype(model.dtype)


def timed(
    run: Callable[[int], None], budget_s: float, repeats: int, retry: bool = False
) -> tuple[float, float, float]:
    """(best, median, best CPU) seconds per step of ``run(steps)``, a repeat lasting ~``budget_s``.

    Wall time is ``time.perf_counter``. CPU time is the calling thread's (``time.thread_time``): on a
    loaded machine it still measures the work of a single-threaded run (a parallel run's other threads
    are not in it). The first call warms up (compiles); a very slow one (with ``retry``: slow twice, as
    a parallel call can stall while a thread waits for a CPU) is the measurement. The step count then
    grows until a call lasts half the budget, so that one stalled call does not size the run.
    """
    for _ in range(2 if retry else 1):
        t0, c0 = time.perf_counter(), time.thread_time()
        run(1)
        first, first_cpu = time.perf_counter() - t0, time.thread_time() - c0
        if first <= SLOW_CALL_S:
            break
    else:
        return first, first, first_cpu
    steps = 1
    while steps < 100_000:
        t0 = time.perf_counter()
        run(steps)
        if time.perf_counter() - t0 >= 0.5 * budget_s:
            break
        steps *= 4
    per, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.thread_time()
        run(steps)
        per.append((time.perf_counter() - t0) / steps)
        cpu.append((time.thread_time() - c0) / steps)
    return min(per), statistics.median(per), min(cpu)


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


def kernel_runner(model: Model, batch: int, integrator: str, dt: float, **kw: Any) -> Callable[[int], None]:
    """``run(steps)``: ``steps`` kernel steps in one call, in place, from the start state."""
    x0, v0 = start_state(model, batch)
    x, v = x0.copy(), v0.copy()

    def run(steps: int) -> None:
        x[...] = x0
        v[...] = v0
        kernels.advance(model, x, v, None, dt, steps, integrator, **kw)

    return run


def numpy_runner(model: Model, batch: int, integrator: str, dt: float) -> Callable[[int], None]:
    """``run(steps)``: the NumPy reference through ``simulate.step``."""
    x0, v0 = start_state(model, batch)

    def run(steps: int) -> None:
        simulate.step(model, State(x0, v0), None, dt, substeps=steps, integrator=integrator, backend="numpy")

    return run


def mujoco_runner(
    model: Model, integrator: str, dt: float
) -> tuple[Callable[[int], None], Callable[[], bool]]:
    """The same model in MuJoCo: flexcomp edge springs, slide-joint shape springs and node damping."""
    import mujoco

    rest = model.rest_positions.astype(np.float64)
    points = " ".join(f"{c:.17g}" for c in rest.ravel())
    elements = " ".join(str(int(i)) for i in model.edges.ravel())
    xml = f"""<mujoco><option timestep="{dt!r}" gravity="0 0 0"><flag contact="disable"/></option>
      <worldbody><flexcomp name="cavity" type="direct" dim="1" point="{points}" element="{elements}"
          mass="{float(model.mass.sum())!r}" radius="0.001">
        <edge stiffness="{model.ks!r}" damping="{model.kd!r}"/><contact contype="0" conaffinity="0"/>
      </flexcomp></worldbody></mujoco>"""
    mj = mujoco.MjModel.from_xml_string(xml)
    body = mj.flex_vertbodyid[np.arange(model.n_vertices)]
    mj.body_mass[body] = model.mass
    mj.jnt_stiffness[:] = model.ks_shape  # spring reference 0 = the initial position: eq. 3's virtual node
    mj.qpos_spring[:] = 0.0
    mj.dof_damping[:] = model.gamma  # eq. 1 node damping (kd_shape = 0 in this material)
    schemes = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4}
    mj.opt.integrator = schemes[integrator]
    data = mujoco.MjData(mj)
    mujoco.mj_setConst(mj, data)
    x0, v0 = start_state(model, 1)
    jnt = mj.body_jntadr[body]
    qpos = (mj.jnt_qposadr[jnt][:, None] + np.arange(3)).ravel()
    dofs = (mj.jnt_dofadr[jnt][:, None] + np.arange(3)).ravel()
    mujoco.set_mju_user_warning(lambda message: None)  # divergence is read from data.warning

    def run(steps: int) -> None:
        mujoco.mj_resetData(mj, data)
        data.qpos[qpos] = (x0[0] - rest).ravel()
        data.qvel[dofs] = v0[0].ravel()
        for _ in range(steps):
            mujoco.mj_step(mj, data)

    def diverged() -> bool:
        bad = data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
        return bool(bad or not np.all(np.isfinite(data.qpos)))

    return run, diverged


def compile_times() -> dict[str, float]:
    """Seconds of the first kernel calls in a fresh process: cold (empty numba cache), then cached."""
    code = (
        "import time; t = time.perf_counter()\n"
        "from benchmarks.bench_physics import sphere, kernel_runner\n"
        "for dt in ('float64', 'float32'):\n"
        "    for b in (1, 5, 64): kernel_runner(sphere(1, dt), b, 'rk4', 1e-4)(1)\n"
        "print(time.perf_counter() - t)\n"
    )
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for name in ("cold", "cached"):
            res = subprocess.run(
                [sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, check=True
            )
            out[name] = float(res.stdout.strip().splitlines()[-1])
    return out


def measure(
    subs: list[int], batches: list[int], budget: float, repeats: int
) -> tuple[list[Row], dict[str, Any]]:
    """Every backend x integrator x mesh x batch of the run."""
    rows: list[Row] = []
    numpy_only = [name for name in NUMPY_ONLY if name in INTEGRATORS]
    extra: dict[str, Any] = {"stable_1ms": {}, "skipped": [n for n in NUMPY_ONLY if n not in INTEGRATORS]}
    for sub in subs:
        models = {dt: sphere(sub, dt) for dt in ("float64", "float32")}
        m64 = models["float64"]
        n = m64.n_vertices
        mode = top_mode(m64)
        dts = {name: min(DT_REPORT, 0.5 * stable_dt(m64, name, mode)) for name in KERNEL}
        for name in (*KERNEL, "implicit_euler"):
            if name in INTEGRATORS:
                extra["stable_1ms"][(n, name)] = stable_dt(m64, name, mode) >= DT_REPORT
        for batch in batches:
            for integ in KERNEL:
                for dtype, model in models.items():
                    log(f"kernel {integ} {dtype} N={n} B={batch}")
                    run = kernel_runner(model, batch, integ, dts[integ])
                    best, med, cpu = timed(run, budget, repeats, retry=True)
                    layout = kernels.layout(model, batch)[0] if batch > 1 else "scalar"
                    serial = batch == 1 or numba.get_num_threads() == 1
                    cpu_us = cpu * 1e6 if serial else math.nan
                    rows.append(
                        Row(
                            "numba", integ, dtype, n, batch, dts[integ], best * 1e6, med * 1e6, cpu_us, layout
                        )
                    )
                log(f"numpy {integ} N={n} B={batch}")
                best, med, cpu = timed(
                    numpy_runner(m64, batch, integ, dts[integ]), budget, max(2, repeats - 2)
                )
                rows.append(
                    Row("numpy", integ, "float64", n, batch, dts[integ], best * 1e6, med * 1e6, cpu * 1e6)
                )
            for integ in numpy_only:
                smaller = [
                    r for r in rows if (r.integrator, r.vertices) == (integ, n) and math.isfinite(r.best_us)
                ]
                if smaller and smaller[-1].best_us * 1e-6 * batch / smaller[-1].batch > 10 * SLOW_CALL_S:
                    # one NumPy call would take minutes (its environments run one after another)
                    guess = smaller[-1].best_us * batch / smaller[-1].batch
                    note = f"not timed: ~{guess * 1e-6:.0f} s/step from B = {smaller[-1].batch}, linear in B"
                    rows.append(
                        Row("numpy", integ, "float64", n, batch, DT_REPORT, math.nan, math.nan, note=note)
                    )
                    continue
                log(f"numpy {integ} N={n} B={batch}")
                try:
                    best, med, cpu = timed(numpy_runner(m64, batch, integ, DT_REPORT), budget, 2)
                    rows.append(
                        Row("numpy", integ, "float64", n, batch, DT_REPORT, best * 1e6, med * 1e6, cpu * 1e6)
                    )
                except Exception as exc:  # a solver that fails is a result, not a crash of the benchmark
                    note = f"{type(exc).__name__}: {exc}"[:80]
                    rows.append(
                        Row("numpy", integ, "float64", n, batch, DT_REPORT, math.nan, math.nan, note=note)
                    )
        for integ, ours in (("euler", "semi_implicit_euler"), ("rk4", "rk4")):
            log(f"mujoco {integ} N={n}")
            run, diverged = mujoco_runner(m64, integ, dts[ours])
            best, med, cpu = timed(run, budget, repeats)
            note = "diverged" if diverged() else ""
            rows.append(
                Row("mujoco", integ, "float64", n, 1, dts[ours], best * 1e6, med * 1e6, cpu * 1e6, note=note)
            )
    return rows, extra


def side_studies(budget: float, repeats: int) -> dict[str, float]:
    """Denormals, per-call overhead and one-thread throughput; 642 vertices, RK4, float64."""
    model = sphere(3)
    out: dict[str, float] = {}
    x0, v0 = start_state(model, 1)
    for label, scale in (("start state", 1.0), ("velocities ~1e-310 (decayed towards rest)", 1e-308)):
        for ftz in (True, False):
            x = model.rest_positions[None] + (x0 - model.rest_positions[None]) * scale
            v = v0 * scale

            def run(steps: int, x: np.ndarray = x, v: np.ndarray = v, ftz: bool = ftz) -> None:
                xs, vs = x.copy(), v.copy()
                kernels.advance(model, xs, vs, None, 1e-4, steps, "rk4", flush_denormals=ftz)

            out[f"B = 1, {label}, flush_denormals={ftz}"] = timed(run, budget, repeats)[2] * 1e6
    state = State(*start_state(model, 1))

    def one_call(steps: int) -> None:
        for _ in range(steps):
            simulate.step(model, state, None, 1e-4, substeps=1, integrator="rk4", backend="numba")

    out["B = 1, simulate.step(substeps=1), one call per step"] = timed(one_call, budget, repeats)[2] * 1e6
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        run64 = kernel_runner(model, 64, "rk4", 1e-4)
        out["B = 64 on 1 thread, per environment"] = timed(run64, budget, repeats)[2] * 1e6 / 64
    finally:
        numba.set_num_threads(threads)
    return out


def machine(load_start: tuple[float, ...]) -> str:
    """nproc, CPU model, library versions, thread count and load averages."""
    cpu = cpu_model()
    load = os.getloadavg()
    return (
        f"{os.cpu_count()} CPUs (nproc), {cpu}; numba {numba.__version__} with {numba.get_num_threads()} "
        f"threads (threading layer {numba.threading_layer()}); NumPy {np.__version__}; Python "
        f"{platform.python_version()}; load average (1 min) {load_start[0]:.1f} at the start, {load[0]:.1f} "
        "at the end"
    )


def find(rows: list[Row], **key: Any) -> Row | None:
    """The first row whose fields equal ``key``."""
    return next((r for r in rows if all(getattr(r, k) == v for k, v in key.items())), None)


def _verdict(value: float, target: float, higher_is_better: bool) -> str:
    ratio = value / target if higher_is_better else target / value
    return "met" if ratio >= 1.0 else f"missed by {1.0 / ratio:.2f}x"


def _targets(rows: list[Row], side: dict[str, float]) -> list[str]:
    threads = numba.get_num_threads()
    lines = [
        "## Targets",
        "",
        "Wall time is what the targets name; on this shared machine it is inflated by the other jobs (see "
        "the load above), so the CPU time of the (single) computing thread is given beside it.",
        "",
        "| target | wall clock | CPU time | verdict (wall / CPU) |",
        "|---|---|---|---|",
    ]
    rk4 = find(rows, backend="numba", integrator="rk4", dtype="float64", vertices=642, batch=1)
    if rk4:
        lines.append(
            f"| one RK4 step, 642 vertices, B = 1: <= {TARGET_RK4_US:.0f} us | {rk4.best_us:.1f} us | "
            f"{rk4.cpu_us:.1f} us | {_verdict(rk4.best_us, TARGET_RK4_US, False)} / "
            f"{_verdict(rk4.cpu_us, TARGET_RK4_US, False)} |"
        )
    b64 = find(rows, backend="numba", integrator="rk4", dtype="float64", vertices=642, batch=64)
    per_env = side.get("B = 64 on 1 thread, per environment")
    if b64 and per_env:
        one = 1e6 / per_env
        lines.append(
            f"| RK4, 642 vertices, B = 64, {threads} threads: >= 80,000 env-substeps/s | "
            f"{b64.env_steps_per_s:,.0f} | one thread {one:,.0f}; x {threads} = {one * threads:,.0f} | "
            f"{_verdict(b64.env_steps_per_s, TARGET_BATCH_RATE, True)} / "
            f"{_verdict(one * threads, TARGET_BATCH_RATE, True)} |"
        )
    ones = [r for r in rows if (r.backend, r.integrator, r.dtype, r.batch) == ("numba", "rk4", "float64", 1)]
    if len(ones) >= 2:
        cells, verdicts = [], []
        for key in ("best_us", "cpu_us"):
            per = {r.vertices: getattr(r, key) / r.vertices for r in ones}
            ns = sorted(per)
            slope = math.log(per[ns[-1]] * ns[-1] / (per[ns[0]] * ns[0])) / math.log(ns[-1] / ns[0])
            text = ", ".join(f"{n}: {per[n] * 1e3:.0f}" for n in ns)
            cells.append(f"ns per vertex {text}; t ~ N^{slope:.2f}")
            verdicts.append("met" if slope <= 1.1 else f"missed (N^{slope:.2f})")
        lines.append(
            f"| cost linear in vertices (RK4, B = 1) | {cells[0]} | {cells[1]} | {' / '.join(verdicts)} |"
        )
    return [*lines, ""]


def _kernel_table(rows: list[Row], extra: dict[str, Any]) -> list[str]:
    lines = [
        "## Kernel against the NumPy reference (float64 unless marked)",
        "",
        "| vertices | batch | integrator | layout | kernel us/step | CPU us/step | env-steps/s | RTF @ 1 ms "
        "| 1 ms stable | kernel f32 us/step | f64 / f32 | NumPy us/step | kernel speed-up |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.backend != "numba" or r.dtype != "float64":
            continue
        key = {"integrator": r.integrator, "vertices": r.vertices, "batch": r.batch}
        f32 = find(rows, backend="numba", dtype="float32", **key)
        ref = find(rows, backend="numpy", **key)
        stable = "yes" if extra["stable_1ms"].get((r.vertices, r.integrator)) else "no"
        f32_us = f32.best_us if f32 else math.nan
        ref_us = ref.best_us if ref else math.nan
        lines.append(
            f"| {r.vertices} | {r.batch} | {r.integrator} | {r.layout} | {r.best_us:.1f} | {r.cpu_us:.1f} | "
            f"{r.env_steps_per_s:,.0f} | {r.rtf_1ms:.1f} | {stable} | {f32_us:.1f} | "
            f"{r.best_us / f32_us:.2f} | {ref_us:.0f} | {ref_us / r.best_us:.1f}x |"
        )
    return [*lines, ""]


def report(
    rows: list[Row],
    extra: dict[str, Any],
    side: dict[str, float],
    compile_s: dict[str, float],
    head: list[str],
) -> str:
    """The markdown results."""
    lines = [*head, *_targets(rows, side), "## Compile (first kernel calls in a fresh process)", ""]
    if compile_s:
        lines += [
            f"float64 + float32, scalar (B = 1, 5) and lanes (B = 64) layouts: cold (empty numba cache) "
            f"{compile_s['cold']:.1f} s, from the disk cache {compile_s['cached']:.2f} s.",
            "",
        ]
    else:
        lines += ["Not measured in this run.", ""]
    lines += _kernel_table(rows, extra)
    if extra["skipped"]:
        lines += [
            f"Not registered when this ran (measured once they are): {', '.join(extra['skipped'])}.",
            "",
        ]
    others = [r for r in rows if r.backend == "numpy" and r.integrator in NUMPY_ONLY]
    if others:
        lines += [
            "## Integrators without a kernel (NumPy, dt = 1 ms, default options)",
            "",
            "| vertices | batch | integrator | us/step | env-steps/s | RTF @ 1 ms | 1 ms stable | note |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in others:
            stable = {True: "yes", False: "no"}.get(
                extra["stable_1ms"].get((r.vertices, r.integrator)), "adaptive"
            )
            lines.append(
                f"| {r.vertices} | {r.batch} | {r.integrator} | {r.best_us:.0f} | {r.env_steps_per_s:,.1f} | "
                f"{r.rtf_1ms:.3f} | {stable} | {r.note} |"
            )
        lines.append("")
    lines += [
        "## MuJoCo, the same mesh as flexcomp edge springs, one environment",
        "",
        "| vertices | MuJoCo integrator | dt s | MuJoCo us/step | kernel us/step (B = 1) | kernel speed-up "
        "| note |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in (r for r in rows if r.backend == "mujoco"):
        ours_name = "semi_implicit_euler" if r.integrator == "euler" else "rk4"
        ours = find(
            rows, backend="numba", integrator=ours_name, dtype="float64", vertices=r.vertices, batch=1
        )
        ours_us = ours.best_us if ours else math.nan
        lines.append(
            f"| {r.vertices} | {r.integrator} | {r.dt_s:.2g} | {r.best_us:.1f} | {ours_us:.1f} "
            f"({ours_name}) | {r.best_us / ours_us:.1f}x | {r.note} |"
        )
    lines += [
        "",
        "MuJoCo's Euler is semi-implicit with implicit joint damping: set against our semi-implicit Euler.",
        "",
    ]
    if side:
        lines += [
            "## Denormals, call overhead, one thread (642 vertices, RK4, float64, CPU us per step)",
            "",
            "| case | us |",
        ]
        lines += ["|---|---|", *(f"| {k} | {v:.1f} |" for k, v in side.items()), ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    """Measure, print, and (full run) write the results."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="162 and 642 vertices, B = 1 and 16; writes nothing"
    )
    args = parser.parse_args(argv)
    load_start = os.getloadavg()
    subs, batches = ([2, 3], [1, 16]) if args.quick else ([2, 3, 4, 5], [1, 16, 64])
    budget, repeats = (0.03, 3) if args.quick else (0.1, 5)
    compile_s = {} if args.quick else compile_times()
    rows, extra = measure(subs, batches, budget, repeats)
    side = side_studies(budget, repeats)
    head = [
        "# Physics speed: numba kernel, NumPy reference, MuJoCo",
        "",
        f"Command: `python -m benchmarks.bench_physics{' --quick' if args.quick else ''}`  ",
        f"Machine: {machine(load_start)}.",
        "",
        "One step advances the whole batch by dt; us/step is the best wall time of several repeats (medians "
        "in the CSV); CPU us/step is the calling thread's CPU time, given for single-threaded runs only. "
        "RTF = simulated seconds per wall second of the whole batch at dt = 1 ms. Layouts: 'scalar' runs "
        "environments one by one (spread over threads), 'lanes' vectorises across environments "
        "(`cavity_env.physics.kernels`). The machine is shared: ratios within this run are what holds.",
        "",
    ]
    text = report(rows, extra, side, compile_s, head)
    print(text)
    if args.quick:
        return
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "physics.md").write_text(text)
    with open(RESULTS / "physics.csv", "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(
            ["backend", "integrator", "dtype", "vertices", "batch", "dt_s", "best_us_per_step",
             "median_us_per_step", "cpu_us_per_step", "env_steps_per_s", "rtf_at_1ms", "layout", "note"]
        )  # fmt: skip
        for r in rows:
            out.writerow(
                [r.backend, r.integrator, r.dtype, r.vertices, r.batch, f"{r.dt_s:.6g}", f"{r.best_us:.3f}",
                 f"{r.median_us:.3f}", f"{r.cpu_us:.3f}", f"{r.env_steps_per_s:.1f}", f"{r.rtf_1ms:.4f}",
                 r.layout, r.note]
            )  # fmt: skip
    log(f"wrote {RESULTS / 'physics.md'} and {RESULTS / 'physics.csv'}")


if __name__ == "__main__":
    main()
