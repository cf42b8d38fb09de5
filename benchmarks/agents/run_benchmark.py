"""Fill the agents results table: train PPO on every scene for several seeds, then report.

    python -m benchmarks.agents.run_benchmark                      # every scene, seeds 0 1 2
    python -m benchmarks.agents.run_benchmark --scenarios sphere --seeds 0 1 2 3
    python -m benchmarks.agents.run_benchmark --quick              # seconds: sphere, one tiny run

Each run is ``python -m agents.train --scenario NAME --seed S`` with the scene's shipped
hyper-parameters (``scenarios/agents/<scene>.toml``, whose ``total_timesteps`` is the budget),
in its own process, one after another. Finished runs are kept and skipped, so an interrupted
benchmark resumes (and two invocations with different ``--scenarios`` can share the work). Then
``python -m agents.report`` evaluates everything on the fixed test seeds and writes
``benchmarks/results/agents.md``, ``agents.json`` and ``agents_curve.png``.

``--quick`` trains one seed on ``sphere`` for a few hundred steps (:data:`QUICK_TRAIN`) and evaluates
on a few episodes, with its runs and report in a temporary folder (or ``--out``); its two commands run
in this process (torch and SB3 imported once), with the same arguments.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from agents.config import load_config
from benchmarks.common import RESULTS, ROOT, add_output_args, log, output_dir

SCENARIOS = ("sphere", "stomach", "colon", "balloon")

QUICK_TRAIN = (
    "--timesteps=256",
    "--set=n_envs=2",
    "--set=n_steps=64",
    "--set=batch_size=64",
    "--set=n_epochs=1",
    "--set=eval_freq=128",
    "--set=eval_episodes=2",
    "--set=checkpoint_freq=128",
    "--no-progress",
)
"""``agents.train`` arguments of the quick run: a few hundred PPO steps."""


HEADER = """# Baseline agents: results

Made by `python -m benchmarks.agents.run_benchmark --scenarios {scenarios} --seeds {seeds}` on {date}
({machine}, {cpus} cores shared with other engineers' jobs, CPU only). PPO budgets, env steps per seed
(`total_timesteps` in `scenarios/agents/<scene>.toml`): {budgets}.

Every policy is evaluated on the same {episodes} test episodes (reset seeds 2000000 + i; the periodic
evaluations during training, and so the learning curves, use the disjoint validation seeds 1000000 + i).
Success: the goal is reached at the episode's last step, under the scene's criterion (RMS marker error
below its threshold and below its fraction of the goal's own size; benchmarks/results/goals.md).
Goal error: RMS marker error at the last step. Effort: mean over
steps of mean_k (|F_k| / max_force_n)^2. Steps to success: first step within the goal, over the
episodes that reached it. Episodes to success: training episodes until a periodic evaluation (40
validation episodes) first reached 80 % success. PPO: mean over training seeds ± 95 % t-interval over the
seeds. References: mean ± 95 % interval over the evaluation episodes. Wall-clock: training only
(periodic evaluations excluded), mean per seed, with the run's CPU seconds (user + system) beside it;
env-steps/s = env steps over that wall-clock time."""


def header(scenarios: list[str], seeds: list[int], episodes: int, quick: bool = False) -> str:
    """The text above the tables: how the numbers were made."""
    text = HEADER.format(
        scenarios=" ".join(scenarios),
        seeds=" ".join(map(str, seeds)),
        date=time.strftime("%Y-%m-%d"),
        machine=platform.machine(),
        cpus=os.cpu_count(),
        budgets=", ".join(f"{s} {load_config(s).total_timesteps:,}" for s in scenarios),
        episodes=episodes,
    )
    if quick:
        text += f"\n\n**A --quick smoke run**: {' '.join(QUICK_TRAIN)} instead of those budgets."
    return text


def run_module(module: str, argv: list[str], in_process: bool) -> int:
    """``python -m module argv``: a process of its own, or ``module.main(argv)`` here."""
    log(f"python -m {module} {' '.join(argv)}")
    if in_process:
        return int(importlib.import_module(module).main(argv))
    return subprocess.run([sys.executable, "-m", module, *argv], cwd=ROOT).returncode


def main(argv: Sequence[str] | None = None) -> int:
    """Train what is missing, then write the report; returns the exit status."""
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.run_benchmark", description=(__doc__ or "").split("\n\n")[0]
    )
    add_output_args(p, RESULTS, "sphere, seed 0, 256 PPO steps, 2 evaluation episodes")
    p.add_argument("--scenarios", nargs="*", default=None, help="default: every scene (quick: sphere)")
    p.add_argument("--seeds", nargs="*", type=int, default=None, help="default: 0 1 2 (quick: 0)")
    p.add_argument(
        "--runs", type=Path, default=None, help="runs folder (default runs/agents; quick: in --out)"
    )
    p.add_argument("--episodes", type=int, default=None, help="evaluation episodes per policy (default 100)")
    p.add_argument("--report-only", action="store_true", help="skip training, only report")
    args = p.parse_args(argv)
    out = output_dir(args, RESULTS, "agents")
    args.scenarios = args.scenarios or (["sphere"] if args.quick else list(SCENARIOS))
    args.seeds = args.seeds if args.seeds is not None else ([0] if args.quick else [0, 1, 2])
    args.runs = args.runs or (out / "runs" if args.quick else Path("runs/agents"))
    args.episodes = args.episodes or (2 if args.quick else 100)
    if not args.report_only:
        for name in args.scenarios:
            for seed in args.seeds:
                if (args.runs / name / f"seed{seed}" / "metadata.json").exists():
                    log(f"{name} seed {seed}: done, skipped")
                    continue
                train = ["--scenario", name, "--seed", str(seed), "--out-dir", str(args.runs), "--force"]
                code = run_module("agents.train", [*train, *(QUICK_TRAIN if args.quick else ())], args.quick)
                if code != 0:
                    return code
    report = ["--runs", str(args.runs), "--episodes", str(args.episodes), "--out", str(out)]
    report += [
        "--scenarios",
        *args.scenarios,
        "--header",
        header(args.scenarios, args.seeds, args.episodes, args.quick),
    ]
    return run_module("agents.report", report, args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
