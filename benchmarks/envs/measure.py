"""Build, warm up and measure configurations: whole episodes in interleaved rounds, memory per env."""

from __future__ import annotations

import tracemalloc
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.common import Trial, interleave, log
from benchmarks.envs.runners import BUILDERS, Runner, SceneInfo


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
    cpu_env_steps_per_s: float
    """env-steps per CPU second of this process (best round; SubprocVecEnv's workers not counted)."""
    mem_per_env_kib: float
    mem_method: str


ROW_FIELDS = tuple(Row.__dataclass_fields__)


@dataclass
class Live:
    """A built configuration awaiting its timed rounds."""

    info: SceneInfo
    config: str
    num_envs: int
    runner: Runner
    trial: Trial
    """One timed run: whole episodes of every env from a fresh reset (the reset untimed)."""
    steps: int
    """Control steps of one timed run."""
    mem_per_env_kib: float
    mem_method: str


def _peak_rss_kib(pids: Sequence[int]) -> float:
    total = 0.0
    for pid in pids:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                total += float(line.split()[1])
    return total


def build(info: SceneInfo, config: str, n: int, episodes: int = 1) -> Live:
    """Build one configuration, warm it up with one timed run's worth of steps, measure its memory."""
    in_process = config != "subproc"
    if in_process:
        tracemalloc.start()
    log(f"  {info.name:8s} {config:11s} B={n:<4d} building")
    runner = BUILDERS[config](info.name, n)
    runner.reset()
    steps = episodes * info.max_steps
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (steps, n, info.action_dim)).astype(np.float32)

    def run() -> None:
        for a in actions:
            runner.step(a)

    run()  # warm-up (compilation, caches), its autoresets included
    if in_process:
        mem = tracemalloc.get_traced_memory()[1] / 1024 / n
        tracemalloc.stop()
        method = "tracemalloc peak"
    else:
        mem = _peak_rss_kib(runner.pids) / n
        method = "worker VmHWM"
    # an episode boundary before each timed run: every timed run includes its autoresets
    trial = Trial(run, units=steps * n, prepare=runner.reset)
    return Live(info, config, n, runner, trial, steps, mem, method)


def measure(lives: Sequence[Live], rounds: int, beside: Sequence[Trial] = ()) -> list[Row]:
    """Time ``rounds`` interleaved rounds of every configuration (and the ``beside`` trials, once per
    round too), close the configurations, and return their rows."""
    label = ", ".join(dict.fromkeys(live.info.name for live in lives))
    interleave(
        [*(live.trial for live in lives), *beside],
        rounds,
        after_round=lambda r: log(f"  {label} round {r + 1}/{rounds} timed"),
    )
    rows = []
    for live in lives:
        live.runner.close()
        t = live.trial.timing
        rows.append(
            Row(
                scenario=live.info.name,
                config=live.config,
                num_envs=live.num_envs,
                processes=live.num_envs if live.config == "subproc" else 1,
                repeats=t.repeats,
                env_steps=live.steps * live.num_envs * t.repeats,
                best_env_steps_per_s=t.rate,
                median_env_steps_per_s=t.median_rate,
                cpu_env_steps_per_s=t.cpu_rate,
                mem_per_env_kib=live.mem_per_env_kib,
                mem_method=live.mem_method,
            )
        )
        log(
            f"  {live.info.name:8s} {live.config:11s} B={live.num_envs:<4d} {t.rate:9.0f} env-steps/s"
            f" (median {t.median_rate:.0f}, CPU {t.cpu_rate:.0f}; {t.repeats} x {live.steps} steps)"
            f" {live.mem_per_env_kib:8.0f} KiB/env"
        )
    return rows


def plan(sizes: Sequence[int], wide_from: int) -> list[tuple[str, int]]:
    """The (config, B) pairs of the throughput study; the fast and float32 variants from ``wide_from``."""
    # SubprocVecEnv runs one worker process per env: 2 workers use the 2 cores; more only oversubscribe
    # them (and each worker is a whole interpreter with torch, ~0.4 GB).
    pairs: list[tuple[str, int]] = [("single", 1), ("subproc", 2)]
    pairs += [("dummy", n) for n in sizes]
    pairs += [("native", n) for n in sizes]
    pairs += [("native+sb3", n) for n in sizes if n > 1]
    pairs += [("native-fast", n) for n in sizes if n >= wide_from]
    pairs += [("native-f32", n) for n in sizes if n >= wide_from]
    return pairs


def rate(rows: Sequence[Row], scenario: str, config: str, n: int) -> float | None:
    """The best env-steps/s of one configuration, None if not measured."""
    row = next((r for r in rows if (r.scenario, r.config, r.num_envs) == (scenario, config, n)), None)
    return None if row is None else row.best_env_steps_per_s
