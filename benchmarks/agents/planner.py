"""The gradient planner against the least-squares expert on ``CavityReach-v0`` (the sphere scene).

    python -m benchmarks.agents.planner                 # 10 episodes; writes benchmarks/results/planner.md
    python -m benchmarks.agents.planner --quick         # seconds: 2 episodes, 0.05 s goal settling

For each seeded episode both planners plan from the first observation (the expert of
:mod:`agents.expert`: finite-difference linearisation, bounded least squares and shooting, on the numba
kernel; the planner of :mod:`agents.gradient_planner`: L-BFGS-B on the autograd gradient of the settled
marker error, on the torch backend in float64, CPU), then the env holds the planned action for the
whole episode and reports success and the final RMS marker error. Planning wall time is per episode,
measured in this one run, on the same machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    describe_machine,
    fmt_g,
    load_average,
    log,
    markdown_section,
    output_dir,
    write_text,
)


def main(argv: Sequence[str] | None = None) -> int:
    """Plan, roll out, print the table and write ``planner.md``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.planner", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "2 episodes with a 0.05 s goal settling (seconds)")
    parser.add_argument("--episodes", type=int, default=10, help="seeded episodes (default 10)")
    args = parser.parse_args(argv)
    import gymnasium as gym
    import torch

    import cavity_env  # noqa: F401  (registers the ids)
    from agents.expert import Expert
    from agents.gradient_planner import GradientPlanner

    torch.set_num_threads(1)  # measured faster on this project's loaded 2-core machines
    load_start = load_average()
    episodes = 2 if args.quick else args.episodes
    overrides = {"goal.settle_time_s": 0.05} if args.quick else {}
    out = output_dir(args, RESULTS, "planner")
    env = gym.make("CavityReach-v0", overrides=overrides)  # with its time limit
    task = env.unwrapped.task  # type: ignore[attr-defined]
    planners: dict[str, Expert | GradientPlanner] = {
        "expert (least squares)": Expert(task),
        "gradient (L-BFGS-B, torch)": GradientPlanner(task),
    }
    results: dict[str, list[tuple[bool, float, float, float]]] = {name: [] for name in planners}
    for seed in range(episodes):
        for name, planner in planners.items():
            obs, _ = env.reset(seed=seed)
            t0 = time.perf_counter()
            plan = planner.plan(obs["observation"], obs["desired_goal"])
            wall = time.perf_counter() - t0
            action = plan.action.astype(np.float32)
            truncated = terminated = False
            info: dict[str, Any] = {}
            while not (terminated or truncated):
                obs, _, terminated, truncated, info = env.step(action)
            results[name].append(
                (bool(info["is_success"]), float(info["goal_error_m"]), plan.predicted_error_m, wall)
            )
            log(f"  seed {seed} {name}: error {float(info['goal_error_m']) * 1e3:.3f} mm, {wall:.2f} s")
    rows = []
    for name, res in results.items():
        errors = [r[1] for r in res]
        rows.append(
            [
                name,
                f"{sum(r[0] for r in res)}/{len(res)}",
                fmt_g(statistics.median(errors) * 1e3),
                fmt_g(max(errors) * 1e3),
                fmt_g(statistics.median(r[2] for r in res) * 1e3),
                fmt_g(statistics.median(r[3] for r in res)),
            ]
        )
    threshold = task.scene.goal.success_threshold_m
    lines = [
        "# Gradient planner against the least-squares expert, CavityReach-v0 (sphere)",
        "",
        f"Command: `{command_line('benchmarks.agents.planner', argv)}`  ",
        f"Machine: {describe_machine(load_start)}; torch {torch.__version__}, 1 CPU thread.",
        "",
        f"{episodes} seeded episodes (seeds 0-{episodes - 1}); each planner plans once from the first"
        " observation and the env holds its action for the episode. Success: the env's own (RMS marker"
        f" error below {threshold * 1e3:g} mm, held). Errors are the env's final RMS marker error; predicted"
        " is the planner's own settled error; wall is planning time per episode.",
        "",
        *markdown_section(
            "Results",
            [
                "planner",
                "success",
                "median error (mm)",
                "worst error (mm)",
                "predicted (mm)",
                "plan wall (s)",
            ],
            rows,
        ),
    ]
    text = "\n".join(lines)
    print(text)
    write_text(out / "planner.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
