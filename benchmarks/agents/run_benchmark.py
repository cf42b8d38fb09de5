"""Fill the agents results table: train PPO on every scene for several seeds, then report.

    python -m benchmarks.agents.run_benchmark                      # every scene, seeds 0 1 2
    python -m benchmarks.agents.run_benchmark --scenarios sphere --seeds 0 1 2 3

Each run is ``python -m agents.train --scenario NAME --seed S`` with the scene's shipped
hyper-parameters (``scenarios/agents/<scene>.toml``, whose ``total_timesteps`` is the budget),
in its own process, one after another. Finished runs are kept and skipped, so an interrupted
benchmark resumes (and two invocations with different ``--scenarios`` can share the work). Then
``python -m agents.report`` evaluates everything on the fixed evaluation seeds and writes
``benchmarks/results/agents.md``, ``agents.json`` and ``agents_curve.png``.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from agents.config import load_config

SCENARIOS = ("sphere", "stomach", "colon", "balloon")
ROOT = Path(__file__).resolve().parents[2]


HEADER = """# Baseline agents: results

Made by `python -m benchmarks.agents.run_benchmark --scenarios {scenarios} --seeds {seeds}` on {date}
({machine}, {cpus} cores shared with other engineers' jobs, CPU only). PPO budgets, env steps per seed
(`total_timesteps` in `scenarios/agents/<scene>.toml`): {budgets}.

Every policy is evaluated on the same {episodes} episodes (reset seeds 1000000 + i). Success: the goal
is reached at the episode's last step. Goal error: RMS marker error at the last step. Effort: mean over
steps of mean_k (|F_k| / max_force_n)^2. Steps to success: first step within the goal, over the
episodes that reached it. Episodes to success: training episodes until a periodic evaluation (40
episodes) first reached 80 % success. PPO: mean over training seeds ± 95 % t-interval over the
seeds. References: mean ± 95 % interval over the evaluation episodes. Wall-clock: training only
(periodic evaluations excluded), mean per seed, with the run's CPU seconds (user + system) beside it;
env-steps/s = env steps over that wall-clock time."""


def header(scenarios: list[str], seeds: list[int], episodes: int) -> str:
    """The text above the tables: how the numbers were made."""
    return HEADER.format(
        scenarios=" ".join(scenarios),
        seeds=" ".join(map(str, seeds)),
        date=time.strftime("%Y-%m-%d"),
        machine=platform.machine(),
        cpus=os.cpu_count(),
        budgets=", ".join(f"{s} {load_config(s).total_timesteps:,}" for s in scenarios),
        episodes=episodes,
    )


def main(argv: list[str] | None = None) -> int:
    """Train what is missing, then write the report; returns the exit status."""
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.run_benchmark", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    p.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    p.add_argument("--runs", type=Path, default=Path("runs/agents"))
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per policy")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    p.add_argument("--report-only", action="store_true", help="skip training, only report")
    args = p.parse_args(argv)
    if not args.report_only:
        for name in args.scenarios:
            for seed in args.seeds:
                if (args.runs / name / f"seed{seed}" / "metadata.json").exists():
                    print(f"{name} seed {seed}: done, skipped", flush=True)
                    continue
                cmd = [sys.executable, "-m", "agents.train", "--scenario", name, "--seed", str(seed)]
                cmd += ["--out-dir", str(args.runs), "--force"]
                print(" ".join(cmd[1:]), flush=True)
                subprocess.run(cmd, cwd=ROOT, check=True)
    report = [
        sys.executable,
        "-m",
        "agents.report",
        "--runs",
        str(args.runs),
        "--episodes",
        str(args.episodes),
    ]
    report += ["--out", str(args.out), "--scenarios", *args.scenarios]
    report += ["--header", header(args.scenarios, args.seeds, args.episodes)]
    return subprocess.run(report, cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main())
