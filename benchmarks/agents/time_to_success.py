"""Time to 80 % success on the default scene, on the machine's two cores.

    python -m benchmarks.agents.time_to_success          # 3 seeds: benchmarks/results/time_to_success.*
    python -m benchmarks.agents.time_to_success --quick  # seconds: 1 seed, a few hundred env steps

The learner is the fastest of the baselines to a given success (see ``shac.md``): the first-order
learner of :mod:`agents.shac`, with torch and the physics kernels on both cores. Each seed trains
with a validation evaluation (40 episodes, seeds 1000000 + i) every ``eval_every`` env steps and stops
at the first one at or above 80 % (``ShacConfig.stop_at``), or at the budget. The clock runs from the
start of training (the env's construction and kernel compilation before it) to that stop, periodic
evaluations included: a learner has to evaluate to know it is there. The stopped policy then runs the
100 test episodes (seeds 2000000 + i): a validation pass picked as the first above a level overstates
the policy a little, and the test says by how much.

Target: every seed at 80 % within 2 minutes of wall-clock, and its policy at 80 % on the test episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from agents.curves import SUCCESS_TARGET
from benchmarks.agents.compare import fmt_pct, mean_ci
from benchmarks.agents.shac import SHOWN_CONFIG
from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    describe_machine,
    load_average,
    log,
    markdown_table,
    output_dir,
    write_text,
)

LEVEL = SUCCESS_TARGET
"""The success rate to reach (the PPO table's)."""
TARGET_S = 120.0
"""Wall-clock in which every seed should reach it, s."""
THREADS = 2
"""torch and numba threads: the two cores."""
BUDGET = {"env_steps": 30_000, "eval_every": 1_000}
"""The cap on a seed's training (about 3x the env steps the learner took to its plateau) and how often
it validates."""
TEST_EPISODES = 100


def run_seed(scenario: str, seed: int, quick: bool) -> dict[str, Any]:
    """Train one seed to the level (or the budget), then test the stopped policy."""
    from agents.envs import make_env
    from agents.evaluate import TEST_SEED, aggregate
    from agents.shac import ShacConfig, config_dict, train, validate

    overrides: dict[str, Any] = dict(BUDGET)
    if quick:
        overrides = {"env_steps": 320, "eval_every": 160, "eval_episodes": 3, "num_envs": 8}
    config = replace(ShacConfig(scenario=scenario, seed=seed, stop_at=LEVEL), **overrides)
    env = make_env(scenario)
    log(
        f"{scenario} seed {seed}: training to {LEVEL:.0%} validation success"
        f" (at most {config.env_steps} env steps)"
    )
    start = time.perf_counter()
    trained = train(config, env, log)
    wall = time.perf_counter() - start
    reached = bool(trained.curve) and trained.curve[-1]["success_rate"] >= LEVEL
    test = aggregate(
        validate(trained.policy, env, 3 if quick else TEST_EPISODES, TEST_SEED),
        scenario,
        "shac",
        TEST_SEED,
        0.0,
    )
    env.close()
    log(
        f"{scenario} seed {seed}: {'reached' if reached else 'did not reach'} {LEVEL:.0%} in {wall:.0f} s;"
        f" test success {test['success_rate']:.0%}"
    )
    return {
        "seed": seed,
        "config": config_dict(config),
        "reached": reached,
        "wall_s": wall,
        "train_wall_s": trained.train_wall_s,
        "train_cpu_s": trained.train_cpu_s,
        "env_steps": trained.env_steps,
        "validation_success": trained.curve[-1]["success_rate"] if trained.curve else None,
        "test": test,
        "curve": trained.curve,
    }


def verdict(seeds: Sequence[dict[str, Any]]) -> str:
    """Met, or what missed it."""
    slow = [s["seed"] for s in seeds if not s["reached"] or s["wall_s"] > TARGET_S]
    weak = [s["seed"] for s in seeds if s["test"]["success_rate"] < LEVEL]
    if not slow and not weak:
        return "met"
    parts = []
    if slow:
        parts.append(
            f"seed(s) {', '.join(map(str, slow))} not at {LEVEL:.0%} validation within {TARGET_S:.0f} s"
        )
    if weak:
        parts.append(f"seed(s) {', '.join(map(str, weak))} below {LEVEL:.0%} on the test episodes")
    return "missed: " + "; ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    """Run every seed, print the table and write ``time_to_success.md`` and ``.json``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.time_to_success", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "1 seed, a few hundred env steps, 3 test episodes (seconds)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="learner seeds (0..9)")
    args = parser.parse_args(argv)
    import numba
    import torch

    import cavity_env  # noqa: F401  (registers the ids)
    from cavity_env.scene import DEFAULT_SCENARIO

    torch.set_num_threads(THREADS)
    numba.set_num_threads(min(THREADS, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    load_start = load_average()
    out = output_dir(args, RESULTS, "time_to_success")
    seeds = [
        run_seed(DEFAULT_SCENARIO, s, args.quick) for s in (args.seeds[:1] if args.quick else args.seeds)
    ]
    header = [
        "seed",
        f"reached {LEVEL:.0%} (validation)",
        "wall-clock (evaluations included)",
        "training wall-clock (CPU s)",
        "env steps",
        "validation success at the stop",
        "test success of that policy",
        "final goal error (mm)",
    ]
    rows = [
        [
            str(s["seed"]),
            "yes" if s["reached"] else "no (budget spent)",
            f"{s['wall_s']:.0f} s",
            f"{s['train_wall_s']:.0f} s ({s['train_cpu_s']:.0f})",
            f"{s['env_steps']:,}",
            f"{s['validation_success']:.0%}" if s["validation_success"] is not None else "-",
            f"{s['test']['success_rate']:.0%}",
            f"{s['test']['goal_error_mm']:.3f}",
        ]
        for s in seeds
    ]
    test = mean_ci([s["test"]["success_rate"] for s in seeds])
    wall = mean_ci([s["wall_s"] for s in seeds])
    first = seeds[0]["config"]
    lines = [
        f"# Time to {LEVEL:.0%} success on {DEFAULT_SCENARIO}",
        "",
        f"Command: `{command_line('benchmarks.agents.time_to_success', argv)}`  ",
        f"Machine: {describe_machine(load_start)}; torch {torch.__version__}, {THREADS} threads for torch and"
        " the kernels.",
        "",
        "Learner: the first-order learner (`agents/shac.py`, backpropagation through one control period of"
        " the physics on the torch backend), "
        + ", ".join(f"{k} = {first[k]}" for k in SHOWN_CONFIG)
        + f"; at most {first['env_steps']:,} env steps per seed, a validation evaluation of"
        f" {first['eval_episodes']} episodes every {first['eval_every']:,}, stopping at the first at or above"
        f" {LEVEL:.0%}. Wall-clock from the start of training to that stop, evaluations included (building"
        " the env and loading the compiled kernels come before it); the stopped policy then runs the"
        f" {3 if args.quick else TEST_EPISODES} test episodes, acting deterministically.",
        "",
        *markdown_table(header, rows),
        "",
        f"Mean over the seeds: {wall[0]:.0f} ± {wall[1]:.0f} s of wall-clock, test success {fmt_pct(*test)}"
        " (95 % t-intervals).",
        "",
        f"Target: every seed at {LEVEL:.0%} within {TARGET_S:.0f} s, its policy at {LEVEL:.0%} on the test"
        f" episodes: {verdict(seeds)}.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    write_text(out / "time_to_success.md", text)
    record = {"command": command_line("benchmarks.agents.time_to_success", argv), "seeds": seeds}
    write_text(out / "time_to_success.json", json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
