"""Env throughput: the native vector env against the single env and SB3's DummyVecEnv / SubprocVecEnv.

Run from the repository root::

    python -m benchmarks.bench_envs            # ~10 min; writes benchmarks/results/envs.{md,csv}
    python -m benchmarks.bench_envs --quick    # B = 1 and 16, one repeat; prints only

For each scenario (the default ``sphere`` and ``stomach``) and batch size B in 1, 16, 64, 256 it
counts env-steps per second of:

* ``single``: one ``gym.make("CavityReach-v0")`` env in a plain loop (B = 1 only);
* ``dummy``: SB3 ``DummyVecEnv`` of B single envs (one process, one physics call per env);
* ``subproc``: SB3 ``SubprocVecEnv`` of 2 single envs, one worker process each (one per core);
* ``native``: :class:`~cavity_env.envs.vector.CavityReachVectorEnv` (one physics call for all B);
* ``native+sb3``: the same through the SB3 adapter (``agents/sb3_vec.py``), what training uses;
* ``native-fast``: the native env with the scene override ``simulation.preset = "fast"`` (semi-implicit
  Euler near its stable step), B >= 64: what a cheaper integrator buys (not the default scene).
* ``native-f32``: the native env with the scene override ``simulation.dtype = "float32"`` (the same RK4
  steps in single precision), B >= 64: what half the bytes and twice the SIMD lanes buy.

Random uniform actions in [-1, 1] (drawn before timing), whole episodes from a fresh reset, so each
timed window contains the autoresets in their true proportion (every env resets once per
``[episode] max_steps`` steps; a reset settles the new goal, ``settle_steps`` physics steps). Each
configuration of a scenario is built and warmed up (kernel compilation or cache load) first; then
``ROUNDS`` rounds each time one whole episode of every configuration in turn with
``time.perf_counter``, so a drift of the shared machine's speed (up to 2x between minutes on the
machine these results come from) touches every configuration alike. The table gives the best round
(the least disturbed), the CSV the median too. Compare ratios within one run.

Memory per env: for in-process configurations the ``tracemalloc`` peak (NumPy reports its buffers to
it) from construction through the first reset and one episode, over B. It counts the env's own
arrays (meshes, models, batches, kernel scratch) and excludes the interpreter, imported libraries and
compiled code, which every process pays once. For ``subproc`` it is the workers' peak RSS
(``VmHWM`` in ``/proc/<pid>/status``) over B: each worker is a whole Python process with its own
libraries, which is the real cost of that design.

The physics ceiling: the batched kernel alone at B = 64 (control substeps plus the reset's settling,
per env-step, each in its own precision), timed once per round beside the envs; the native env cannot
beat it, and the gap is the per-step overhead around it.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import platform
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the env does no BLAS work worth threads

import gymnasium as gym
import numba
import numpy as np

import cavity_env  # noqa: F401  (registers the ids)
from benchmarks.machine import cpu_model

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
SCENARIOS = ("sphere", "stomach")
SIZES = (1, 16, 64, 256)
TARGET_RATIO = 5.0  # native at B = 64 over SubprocVecEnv (2 processes)
TARGET_RATE = 10_000.0  # env-steps/s, default scenario, native, 2 cores
ROUNDS = 5  # timed episodes per configuration, interleaved across configurations


def log(msg: str) -> None:
    """Progress on stderr (the tables go to stdout)."""
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Row:
    """One measured configuration."""

    scenario: str
    config: str
    num_envs: int
    processes: int
    repeats: int
    env_steps: int
    best_env_steps_per_s: float
    median_env_steps_per_s: float
    mem_per_env_kib: float
    mem_method: str


@dataclass
class Runner:
    """A vector of B envs behind one interface (whatever the implementation)."""

    reset: Callable[[], Any]
    """Start every env's episode (seeded)."""
    step: Callable[[np.ndarray], Any]
    """Step all envs with actions (B, A), resetting ended ones."""
    close: Callable[[], Any]
    """Release the envs."""
    pids: tuple[int, ...] = ()
    """Worker processes, if any (their memory is measured by RSS)."""


def _single(scenario: str, n: int) -> Runner:
    env = gym.make("CavityReach-v0", scenario=scenario)

    def step(actions: np.ndarray) -> None:
        _, _, terminated, truncated, _ = env.step(actions[0])
        if terminated or truncated:
            env.reset()

    return Runner(lambda: env.reset(seed=0), step, env.close)


def _sb3(vec: Any, pids: tuple[int, ...] = ()) -> Runner:
    def reset() -> None:
        vec.seed(0)
        vec.reset()

    return Runner(reset, vec.step, vec.close, pids)


def _dummy(scenario: str, n: int) -> Runner:
    from stable_baselines3.common.vec_env import DummyVecEnv

    return _sb3(DummyVecEnv([_EnvFactory(scenario) for _ in range(n)]))


def _subproc(scenario: str, n: int) -> Runner:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = SubprocVecEnv([_EnvFactory(scenario) for _ in range(n)])
    return _sb3(vec, tuple(int(p.pid) for p in vec.processes))


class _EnvFactory:
    """A picklable env constructor (SubprocVecEnv sends it to its workers)."""

    def __init__(self, scenario: str) -> None:
        self.scenario = scenario

    def __call__(self) -> gym.Env:
        return gym.make("CavityReach-v0", scenario=self.scenario)


def _native(scenario: str, n: int) -> Runner:
    vec = gym.make_vec(
        "CavityReach-v0", num_envs=n, vectorization_mode="vector_entry_point", scenario=scenario
    )
    return Runner(lambda: vec.reset(seed=0), vec.step, vec.close)


def _native_sb3(scenario: str, n: int) -> Runner:
    from agents.sb3_vec import make_sb3_vec_env

    return _sb3(make_sb3_vec_env(scenario, num_envs=n, seed=0, monitor=False))


def _native_fast(scenario: str, n: int) -> Runner:
    return _native_overridden(scenario, n, {"simulation.preset": "fast"})


def _native_f32(scenario: str, n: int) -> Runner:
    return _native_overridden(scenario, n, {"simulation.dtype": "float32"})


def _native_overridden(scenario: str, n: int, overrides: dict[str, Any]) -> Runner:
    vec = gym.make_vec(
        "CavityReach-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        **overrides,
    )
    return Runner(lambda: vec.reset(seed=0), vec.step, vec.close)


BUILDERS: dict[str, Callable[[str, int], Runner]] = {
    "single": _single,
    "dummy": _dummy,
    "subproc": _subproc,
    "native": _native,
    "native+sb3": _native_sb3,
    "native-fast": _native_fast,
    "native-f32": _native_f32,
}


def episode_steps(scenario: str) -> tuple[int, int, int, int]:
    """``(max_steps, action_dim, substeps, settle_steps)`` of a scenario."""
    from cavity_env.envs.reach import load_task

    task = load_task(scenario)
    return task.scene.episode.max_steps, task.action_dim, task.scene.simulation.substeps, task.settle_steps


def _peak_rss_kib(pids: list[int]) -> float:
    total = 0.0
    for pid in pids:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                total += float(line.split()[1])
    return total


@dataclass
class _Live:
    """A built configuration awaiting its timed episodes."""

    config: str
    num_envs: int
    runner: Runner
    actions: np.ndarray
    mem_per_env_kib: float
    mem_method: str
    rates: list[float]


def _build(scenario: str, config: str, n: int) -> _Live:
    """Build one configuration, warm it up with one episode and measure its memory per env."""
    max_steps, action_dim, _, _ = episode_steps(scenario)
    in_process = config != "subproc"
    if in_process:
        tracemalloc.start()
    log(f"  {scenario:8s} {config:11s} B={n:<4d} building")
    runner = BUILDERS[config](scenario, n)
    runner.reset()
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (max_steps, n, action_dim)).astype(np.float32)
    for a in actions:  # warm-up: one episode (compilation, caches), its autoreset included
        runner.step(a)
    if in_process:
        mem = tracemalloc.get_traced_memory()[1] / 1024 / n
        tracemalloc.stop()
        method = "tracemalloc peak"
    else:
        mem = _peak_rss_kib(list(runner.pids)) / n
        method = "worker VmHWM"
    return _Live(config, n, runner, actions, mem, method, [])


def measure(scenario: str, pairs: list[tuple[str, int]], quick: bool) -> tuple[list[Row], dict[str, float]]:
    """Time whole episodes of every configuration of a scenario, interleaved; memory as the docstring says.

    All configurations are built first; then each round runs one episode of every configuration in
    turn, and the physics ceiling once, so a drift in the shared machine's speed touches all of them
    alike and the ratios of their best rounds compare like with like. Returns the rows and the
    ceiling (:class:`Ceiling`).
    """
    max_steps = episode_steps(scenario)[0]
    ceiling = Ceiling(scenario)
    live = [_build(scenario, config, n) for config, n in pairs]
    rounds = 1 if quick else ROUNDS
    for r in range(rounds):
        for item in live:
            item.runner.reset()  # an episode boundary: every timed episode includes its reset
            t0 = time.perf_counter()
            for a in item.actions:
                item.runner.step(a)
            item.rates.append(max_steps * item.num_envs / (time.perf_counter() - t0))
        ceiling.time()
        log(f"  {scenario:8s} round {r + 1}/{rounds} timed")
    rows = []
    for item in live:
        item.runner.close()
        rows.append(
            Row(
                scenario=scenario,
                config=item.config,
                num_envs=item.num_envs,
                processes=item.num_envs if item.config == "subproc" else 1,
                repeats=len(item.rates),
                env_steps=max_steps * item.num_envs * len(item.rates),
                best_env_steps_per_s=max(item.rates),
                median_env_steps_per_s=statistics.median(item.rates),
                mem_per_env_kib=item.mem_per_env_kib,
                mem_method=item.mem_method,
            )
        )
        log(
            f"  {scenario:8s} {item.config:11s} B={item.num_envs:<4d} {max(item.rates):9.0f} env-steps/s"
            f" (median {statistics.median(item.rates):.0f}, {len(item.rates)} x {max_steps} steps)"
            f" {item.mem_per_env_kib:8.0f} KiB/env"
        )
    return rows, ceiling.result()


class Ceiling:
    """The batched kernel alone at B = n: its rates and the env-steps/s they allow with resets.

    Control steps run in the model's dtype; goal settling in ``[goal] settle_dtype``: each is timed on
    its own model, and one env-step costs its substeps plus ``settle_steps / max_steps`` settle steps.
    :meth:`time` runs once per round of :func:`measure`, beside the envs; the best round counts.
    """

    def __init__(self, scenario: str, n: int = 64) -> None:
        from cavity_env.envs import core
        from cavity_env.envs.reach import load_task

        self.task = task = load_task(scenario)
        self.n = n
        batch = core.new_batch(task, n)
        core.reset(task, batch, list(range(n)), [np.random.default_rng(b) for b in range(n)])
        self.states = ((task.model, batch.physics), (task.settle_model, task.settle_model.state(n)))
        self.force = np.random.default_rng(0).normal(0.0, 1e-3, batch.physics.x.shape)
        self.best = [math.inf, math.inf]  # seconds per env-substep: control, settling
        for model, state in self.states:  # compile or load from the cache
            self._run(model, state)

    def _run(self, model: Any, state: Any) -> None:
        from cavity_env.physics import step

        sim = self.task.scene.simulation
        step(model, state, self.force, sim.dt_s, substeps=sim.substeps, integrator=sim.integrator)

    def time(self, repeats: int = 3) -> None:
        """Time both kernels, best of ``repeats`` calls each, and keep the best so far."""
        substeps = self.task.scene.simulation.substeps
        for k, (model, state) in enumerate(self.states):
            for _ in range(repeats):
                t0 = time.perf_counter()
                self._run(model, state)
                self.best[k] = min(self.best[k], (time.perf_counter() - t0) / (self.n * substeps))

    def result(self) -> dict[str, float]:
        """Rates from the best timings: env-substeps/s of each kernel, env-steps/s, settling's share."""
        control, settle = self.best
        sim, max_steps = self.task.scene.simulation, self.task.scene.episode.max_steps
        per_env_step = control * sim.substeps + settle * self.task.settle_steps / max_steps
        return {
            "env_substeps_per_s": 1.0 / control,
            "settle_substeps_per_s": 1.0 / settle,
            "env_steps_per_s": 1.0 / per_env_step,
            "settle_share": settle * self.task.settle_steps / max_steps / per_env_step,
        }


PROFILE_GROUPS: tuple[tuple[str, tuple[tuple[str, str, str | None], ...]], ...] = (
    ("physics kernel, control steps", (("physics/simulate.py", "step", "step_batch"),)),
    ("goal settling at resets (kernel and guard)", (("envs/goals.py", "settle", None),)),
    ("state summary (guard and diagnostics, one compiled pass)", (("envs/core.py", "summarize", None),)),
)
"""Where a native step's time goes: the cumulative time of these (file, function, caller or None)
entries, which do not nest in one another; the rest is the envs code and the NumPy calls it makes."""


def profile_native(scenario: str, n: int = 64) -> dict[str, float]:
    """Shares of one native episode's time (its reset included) by :data:`PROFILE_GROUPS`; the rest: envs."""
    import cProfile
    import pstats

    vec = gym.make_vec(
        "CavityReach-v0", num_envs=n, vectorization_mode="vector_entry_point", scenario=scenario
    )
    max_steps, action_dim, _, _ = episode_steps(scenario)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (max_steps, n, action_dim)).astype(np.float32)
    vec.reset(seed=0)
    for a in actions:
        vec.step(a)
    vec.reset(seed=0)
    profiler = cProfile.Profile()
    profiler.enable()
    for a in actions:
        vec.step(a)
    profiler.disable()
    # {(file, line, name): (cc, nc, tottime, cumtime, callers)}; the attribute is untyped in typeshed
    stats: Any = getattr(pstats.Stats(profiler), "stats")  # noqa: B009
    total = sum(v[2] for v in stats.values())
    shares = dict.fromkeys([g for g, _ in PROFILE_GROUPS], 0.0)
    for (file, _, name), v in stats.items():
        for group, keys in PROFILE_GROUPS:
            for f, fn, caller in keys:
                if not (file.endswith(f) and name == fn):
                    continue
                if caller is None:
                    shares[group] += v[3] / total
                else:  # only the time spent under calls from ``caller``: v[4] = {caller: (cc, nc, tt, ct)}
                    shares[group] += sum(c[3] for (_, _, cn), c in v[4].items() if cn == caller) / total
    shares["NumPy and Python in envs/ (task, core, vector env)"] = 1.0 - sum(shares.values())
    vec.close()
    return shares


def plan(quick: bool) -> list[tuple[str, int]]:
    """The (config, B) pairs to measure."""
    sizes = (1, 16) if quick else SIZES
    # SubprocVecEnv runs one worker process per env: 2 workers use the 2 cores; more only oversubscribe
    # them (and each worker is a whole interpreter with torch, ~0.4 GB).
    pairs: list[tuple[str, int]] = [("single", 1), ("subproc", 2)]
    pairs += [("dummy", n) for n in sizes]
    pairs += [("native", n) for n in sizes]
    pairs += [("native+sb3", n) for n in sizes if n > 1]
    pairs += [("native-fast", n) for n in sizes if n >= 64]
    pairs += [("native-f32", n) for n in sizes if n >= 64]
    return pairs


def _rate(rows: list[Row], scenario: str, config: str, n: int) -> float | None:
    row = next((r for r in rows if (r.scenario, r.config, r.num_envs) == (scenario, config, n)), None)
    return None if row is None else row.best_env_steps_per_s


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:,.0f}"


def tables(rows: list[Row], ceilings: dict[str, dict[str, float]]) -> list[str]:
    """Markdown: per scenario, env-steps/s by config and B, ratios, memory; then the targets."""
    out: list[str] = []
    sizes = sorted({r.num_envs for r in rows if r.config in ("native", "dummy")})
    for scenario in dict.fromkeys(r.scenario for r in rows):
        sub2 = _rate(rows, scenario, "subproc", 2)
        max_steps, _, substeps, settle = episode_steps(scenario)
        out += [
            f"### {scenario} ({max_steps}-step episodes, {substeps} substeps per step,"
            f" {settle}-step settle per reset)",
            "",
            "env-steps/s (best round); in brackets: over SubprocVecEnv (2 processes) and over DummyVecEnv at"
            " the same B",
            "",
            "| config | " + " | ".join(f"B = {n}" for n in sizes) + " |",
            "|---|" + "---|" * len(sizes),
        ]
        single = _rate(rows, scenario, "single", 1)
        out.append(f"| single env | {_fmt(single)} |" + " |" * (len(sizes) - 1))
        subs = sorted({r.num_envs for r in rows if r.scenario == scenario and r.config == "subproc"})
        for p in subs:
            out.append(
                f"| SubprocVecEnv, {p} processes | {_fmt(_rate(rows, scenario, 'subproc', p))} (B = {p}) |"
                + " |" * (len(sizes) - 1)
            )
        for config, label in (
            ("dummy", "DummyVecEnv"),
            ("native", "native vector env"),
            ("native+sb3", "native + SB3 adapter"),
            ("native-fast", "native, `simulation.preset = fast` (not the default scene)"),
            ("native-f32", "native, `simulation.dtype = float32` (not the default scene)"),
        ):
            cells = []
            for n in sizes:
                rate = _rate(rows, scenario, config, n)
                cell = _fmt(rate)
                if config != "dummy" and rate is not None:
                    dummy = _rate(rows, scenario, "dummy", n)
                    parts = [
                        f"{rate / sub2:.1f}x sub" if sub2 else "",
                        f"{rate / dummy:.1f}x dummy" if dummy else "",
                    ]
                    cell += " (" + ", ".join(p for p in parts if p) + ")"
                cells.append(cell)
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        ceiling = ceilings.get(scenario)
        if ceiling:
            native64 = _rate(rows, scenario, "native", 64)
            share = (
                f"; the native env at B = 64 runs at {native64 / ceiling['env_steps_per_s']:.0%} of it"
                if native64
                else ""
            )
            out += [
                "",
                f"Physics ceiling (kernel alone, B = 64): {ceiling['env_substeps_per_s']:,.0f}"
                f" env-substeps/s for control steps and {ceiling['settle_substeps_per_s']:,.0f} for goal"
                f" settling = {ceiling['env_steps_per_s']:,.0f} env-steps/s with {substeps} substeps per step"
                f" and the reset's {settle} settle steps spread over {max_steps} steps{share}.",
            ]
        out += [
            "",
            "Memory per env (KiB): peak over B; *marginal* = (peak at the largest B - peak at the smallest)"
            " / (B difference), the cost of one more env once the one-time construction peak is paid",
            "",
            "| config | " + " | ".join(f"B = {n}" for n in sizes) + " | marginal | method |",
            "|---|" + "---|" * (len(sizes) + 2),
        ]
        for config in ("single", "dummy", "native", "native+sb3", "subproc"):
            got = {r.num_envs: r for r in rows if r.scenario == scenario and r.config == config}
            if not got:
                continue
            method = next(iter(got.values())).mem_method
            if config in ("single", "subproc"):
                cells = [" ".join(f"{r.mem_per_env_kib:,.0f} (B = {n})" for n, r in got.items())] + [""] * (
                    len(sizes) - 1
                )
                marginal = "-"
            else:
                cells = [f"{got[n].mem_per_env_kib:,.0f}" if n in got else "-" for n in sizes]
                lo, hi = min(got), max(got)
                peak = {n: r.mem_per_env_kib * n for n, r in got.items()}
                marginal = f"{(peak[hi] - peak[lo]) / (hi - lo):,.0f}" if hi > lo else "-"
            out.append(f"| {config} | " + " | ".join(cells) + f" | {marginal} | {method} |")
        out.append("")
    return out


def why(rows: list[Row], ceilings: dict[str, dict[str, float]], profile: dict[str, float]) -> list[str]:
    """What bounds the native env: the physics ceiling, the profile, the reset's share."""
    scenario = SCENARIOS[0] if SCENARIOS[0] in ceilings else next(iter(ceilings))
    max_steps, _, substeps, settle = episode_steps(scenario)
    c = ceilings[scenario]
    native = _rate(rows, scenario, "native", 64)
    from cavity_env.envs.reach import load_task

    task = load_task(scenario)
    integrator, dtype = task.scene.simulation.integrator, task.model.dtype
    settle_dtype = task.settle_model.dtype
    out = [
        "",
        "## Why",
        "",
        f"* The native env is bound by the physics. On {scenario} one env-step is {substeps} {integrator}"
        f" substeps in {dtype}, and each reset settles the new goal for {settle} substeps"
        f" ({settle / max_steps:g} per step over a {max_steps}-step episode) in {settle_dtype}"
        " (`[goal] settle_dtype`), which the kernel"
        f" runs {c['settle_substeps_per_s'] / c['env_substeps_per_s']:.1f}x as fast: settling is"
        f" {c['settle_share']:.0%} of the physics. The kernel alone allows {c['env_steps_per_s']:,.0f}"
        " env-steps/s at B = 64 in this run",
    ]
    if native:
        out[-1] += f", and the native env reaches {native / c['env_steps_per_s']:.0%} of that."
    if profile:
        parts = ", ".join(f"{name} {share:.0%}" for name, share in profile.items())
        out.append(
            f"* Profile of one native episode at B = 64 on {scenario} (cProfile, cumulative time): {parts}."
        )
    sub = _rate(rows, scenario, "subproc", 2)
    if native and sub:
        out.append(
            f"* Against SubprocVecEnv (2 processes, {sub:,.0f} env-steps/s): both use the two cores. The"
            " native env makes one kernel call per control step for all envs, in the across-env SIMD layout"
            " (from 32 envs: 2 threads x 16 lanes), and one compiled pass for the guard and diagnostics;"
            " each SubprocVecEnv worker steps one env in the scalar layout and adds per-env Python, pickling"
            " and IPC. At B = 16 the native env runs the scalar layout too (8 envs per thread), so its gain"
            " there is the per-env overhead alone."
        )
    for name, ceiling in ceilings.items():
        sub_n = _rate(rows, name, "subproc", 2)
        if not sub_n:
            continue
        bound = ceiling["env_steps_per_s"] / sub_n
        verdict = (
            "room for the 5x target"
            if bound >= TARGET_RATIO
            else f"so no env-side change reaches {TARGET_RATIO:g}x there; only cheaper physics can"
        )
        line = (
            f"* The ceiling against the ratio target: on {name} the kernel alone allows"
            f" {ceiling['env_steps_per_s']:,.0f} env-steps/s at B = 64, {bound:.1f}x SubprocVecEnv,"
            f" {verdict}."
        )
        f32 = _rate(rows, name, "native-f32", 64)
        if f32:
            line += (
                f" The same scene in float32 (`simulation.dtype`) runs {f32:,.0f} at B = 64"
                f" ({f32 / sub_n:.1f}x SubprocVecEnv)."
            )
        out.append(line)
    fast = [r for r in rows if r.scenario == scenario and r.config == "native-fast"]
    if fast and native:
        top = max(fast, key=lambda r: r.best_env_steps_per_s)
        out.append(
            f"* The `fast` preset (semi-implicit Euler near its stable step; not the default scene) reached"
            f" {top.best_env_steps_per_s:,.0f} env-steps/s (B = {top.num_envs}),"
            f" {top.best_env_steps_per_s / native:.1f}x the default at B = 64: its step is cheaper, but it"
            " also takes more, shorter steps per control period and per goal settling."
        )
    return out


def targets(rows: list[Row]) -> list[str]:
    """The two targets with measured values and verdicts."""
    lines = ["## Targets", "", "| target | measured | verdict |", "|---|---|---|"]
    for scenario in dict.fromkeys(r.scenario for r in rows):
        native, sub = _rate(rows, scenario, "native", 64), _rate(rows, scenario, "subproc", 2)
        if native and sub:
            ratio = native / sub
            verdict = "met" if ratio >= TARGET_RATIO else f"missed by {TARGET_RATIO / ratio:.2f}x"
            lines.append(
                f"| {scenario}: native B = 64 >= {TARGET_RATIO:g}x SubprocVecEnv (2 processes) |"
                f" {native:,.0f} / {sub:,.0f} = {ratio:.1f}x | {verdict} |"
            )
    best = max(
        (r.best_env_steps_per_s for r in rows if r.scenario == SCENARIOS[0] and r.config == "native"),
        default=None,
    )
    if best is not None:
        verdict = "met" if best >= TARGET_RATE else f"missed by {TARGET_RATE / best:.2f}x"
        lines.append(
            f"| {SCENARIOS[0]}: native >= {TARGET_RATE:,.0f} env-steps/s (best B) | {best:,.0f} | {verdict} |"
        )
    return lines


def write(rows: list[Row], ceilings: dict[str, dict[str, float]], header: list[str], tail: list[str]) -> None:
    """benchmarks/results/envs.md and envs.csv."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    with open(RESULTS / "envs.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(asdict(rows[0])))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: round(v, 1) if isinstance(v, float) else v for k, v in asdict(r).items()})
    md = ["# Env throughput", "", *header, "", *tables(rows, ceilings), *targets(rows), *tail, ""]
    (RESULTS / "envs.md").write_text("\n".join(md))


def main(argv: list[str] | None = None) -> int:
    """Measure, print the tables, write the results (unless --quick)."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_envs", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="B = 1 and 16, one repeat, no results files")
    p.add_argument(
        "--scenarios", nargs="+", default=list(SCENARIOS), help="scene names (default: %(default)s)"
    )
    args = p.parse_args(argv)
    load_start = os.getloadavg()
    cores = len(os.sched_getaffinity(0))
    started = time.perf_counter()
    rows: list[Row] = []
    ceilings: dict[str, dict[str, float]] = {}
    for scenario in args.scenarios:
        log(f"{scenario}:")
        measured, ceilings[scenario] = measure(scenario, plan(args.quick), args.quick)
        rows += measured
        log(f"  physics ceiling {ceilings[scenario]['env_steps_per_s']:,.0f} env-steps/s at B = 64")
    log("profiling the native env at B = 64")
    profile = profile_native(args.scenarios[0])
    load_end = os.getloadavg()
    cmd = "python -m benchmarks.bench_envs" + (" --quick" if args.quick else "")
    if args.scenarios != list(SCENARIOS):
        cmd += " --scenarios " + " ".join(args.scenarios)
    header = [
        f"Command: `{cmd}` ({time.perf_counter() - started:.0f} s).",
        "",
        f"Machine: {cores} CPUs (nproc), {cpu_model()}; numba {numba.__version__} with"
        f" {numba.get_num_threads()} threads ({numba.threading_layer()}); NumPy {np.__version__}; Python"
        f" {platform.python_version()}. Load average (1, 5, 15 min) at the start"
        f" {', '.join(f'{x:.1f}' for x in load_start)}, at the end {', '.join(f'{x:.1f}' for x in load_end)}"
        f" (a load above {cores} means other jobs shared these cores: absolute rates are low, ratios hold).",
        "",
        "Method: see the docstring of `benchmarks/bench_envs.py` (random actions, whole episodes with their"
        f" resets; {1 if args.quick else ROUNDS} round(s), each timing one episode of every configuration in"
        " turn, best round"
        " reported; memory by tracemalloc for in-process configs, worker peak RSS for SubprocVecEnv).",
    ]
    tail = why(rows, ceilings, profile)
    lines = ["# Env throughput", "", *header, "", *tables(rows, ceilings), *targets(rows), *tail]
    print("\n".join(lines))
    if not args.quick:
        write(rows, ceilings, header, tail)
        log(f"wrote {RESULTS / 'envs.md'} and envs.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
