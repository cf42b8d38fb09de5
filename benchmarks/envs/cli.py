"""The ``python -m benchmarks.envs`` command: the throughput study, or with ``--single`` the single env."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    describe_machine,
    load_average,
    log,
    output_dir,
    write_csv,
    write_text,
)
from benchmarks.envs import report, single
from benchmarks.envs.ceiling import Ceiling, CeilingResult
from benchmarks.envs.layer_profile import profile_native
from benchmarks.envs.measure import ROW_FIELDS, Row, build, measure, plan
from benchmarks.envs.runners import SceneInfo


@dataclass(frozen=True)
class Plan:
    """The sizes of one run."""

    scenarios: tuple[str, ...]
    sizes: tuple[int, ...]
    """Batch sizes B of the throughput study."""
    wide_from: int
    """Smallest B of the fast and float32 variants."""
    rounds: int
    ceiling_envs: int
    """B of the physics ceiling and of the profile."""
    single_rounds: int
    single_episodes: int
    """Episodes per timed round of the single-env study."""


FULL = Plan(("sphere", "stomach"), (1, 16, 64, 256), 64, 5, 64, 7, 8)
QUICK = Plan(("sphere",), (1, 2), 2, 1, 4, 2, 1)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.envs", description=__doc__)
    add_output_args(p, RESULTS, "tiny sizes and one round (seconds)")
    p.add_argument(
        "--single",
        action="store_true",
        help="only the single-env study (sphere and stomach): envs_single.md and envs_single.csv",
    )
    p.add_argument("--scenarios", nargs="+", default=None, help="scene names (default: sphere stomach)")
    p.add_argument("--sizes", nargs="+", type=int, default=None, help="batch sizes B (default: 1 16 64 256)")
    p.add_argument(
        "--name", default=None, help="stem of the results files (default: envs, or envs_single with --single)"
    )
    return p


def throughput(
    plan_: Plan, infos: dict[str, SceneInfo]
) -> tuple[list[Row], dict[str, CeilingResult], dict[str, float]]:
    """The throughput study: per scenario every configuration and the ceiling in interleaved rounds,
    then the profile of the native env on the first scenario."""
    rows: list[Row] = []
    ceilings: dict[str, CeilingResult] = {}
    for name, info in infos.items():
        log(f"{name}:")
        ceiling = Ceiling(name, plan_.ceiling_envs)
        lives = [build(info, config, n) for config, n in plan(plan_.sizes, plan_.wide_from)]
        rows += measure(lives, plan_.rounds, ceiling.trials)
        ceilings[name] = ceiling.result()
        log(
            f"  physics ceiling {ceilings[name].env_steps_per_s:,.0f} env-steps/s at B = {plan_.ceiling_envs}"
        )
    log(f"profiling the native env at B = {plan_.ceiling_envs}")
    profile = profile_native(next(iter(infos.values())), plan_.ceiling_envs)
    return rows, ceilings, profile


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print the tables, write the results."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    plan_ = QUICK if args.quick else FULL
    if args.sizes:
        if min(args.sizes) < 1:
            print(
                f"python -m benchmarks.envs: error: --sizes {args.sizes}: each must be >= 1", file=sys.stderr
            )
            return 2
        plan_ = replace(plan_, sizes=tuple(args.sizes), wide_from=max(args.sizes))
    scenarios = args.scenarios or (single.SCENARIOS if args.single else plan_.scenarios)
    load_start = load_average()
    started = time.perf_counter()
    out = output_dir(args, RESULTS, "envs")
    infos = {name: SceneInfo.load(name) for name in scenarios}
    if args.single:
        rows = single.run_single(list(infos.values()), plan_.single_rounds, plan_.single_episodes)
        title, stem = "Single env: CavityReach-v0 steps per second", "envs_single"
        method = (
            f'Method: `benchmarks/envs/single.py`: one `gym.make("CavityReach-v0", scenario=...)` env per'
            " scene, random actions in [-1, 1] drawn before timing;"
            f" {plan_.single_rounds} interleaved rounds, each timing {plan_.single_episodes} whole"
            " episode(s) of every scene in turn (resets on episode end inside the timed window); best"
            " round, median round, and CPU time of the process."
        )
        body = single.single_table(rows, infos)
    else:
        rows, ceilings, profile = throughput(plan_, infos)
        title, stem = "Env throughput", "envs"
        method = (
            "Method: see `benchmarks/envs/__init__.py` (random actions, whole episodes with their resets;"
            f" {plan_.rounds} round(s), each timing one episode of every configuration in turn, best round"
            " reported; memory by tracemalloc for in-process configs, worker peak RSS for SubprocVecEnv)."
        )
        body = [
            *report.tables(rows, ceilings, infos),
            *report.targets(rows, scenarios[0]),
            *report.why(rows, ceilings, profile, infos, plan_.ceiling_envs),
        ]
    header = [
        f"Command: `{command_line('benchmarks.envs', argv)}` ({time.perf_counter() - started:.0f} s).",
        "",
        f"Machine: {describe_machine(load_start)}.",
        "",
        method,
    ]
    stem = args.name or stem
    text = "\n".join([f"# {title}", "", *header, "", *body, ""])
    print(text)
    write_text(out / f"{stem}.md", text)
    write_csv(out / f"{stem}.csv", (asdict(r) for r in rows), ROW_FIELDS, decimals=1)
    return 0
