"""The success criterion of every goal scene: how big its goals are, and what reaching them takes.

    python -m benchmarks.agents.goals            # 50 test episodes per scene; benchmarks/results/goals.md
    python -m benchmarks.agents.goals --quick    # seconds: the sphere, 2 episodes, 0.05 s goal settling

Per scene, on the test seeds (:data:`agents.evaluate.TEST_SEED` on): the criterion (RMS marker error
below ``success_threshold_m`` and, where set, below ``success_fraction`` of the goal's own RMS
displacement; goals under ``min_goal_m`` drawn again), the goals' RMS displacement (percentiles, as
the scene draws them), how many first draws fall under ``min_goal_m`` (drawn again) or under the
threshold (reached by staying at rest under the threshold alone), and the success rates of the
scene's expert (the least-squares expert for force probes, the scripted one for tools) and of doing
nothing, under the scene's criterion and under the threshold alone.
"""

from __future__ import annotations

import argparse
import sys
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
    markdown_table,
    output_dir,
    write_csv,
    write_text,
)

QUICK = {"goal.settle_time_s": 0.05}


def goal_sizes(scenario: str, seeds: Sequence[int], overrides: dict[str, Any]) -> np.ndarray:
    """RMS marker displacement (m) of the goal each seed's reset draws, under ``overrides``."""
    from agents.envs import make_env

    env = make_env(scenario, overrides=overrides)
    task = env.unwrapped.task  # type: ignore[attr-defined]
    sizes = [float(task.goal_size_m(env.reset(seed=s)[0]["desired_goal"])) for s in seeds]
    env.close()
    return np.array(sizes)


def scene_row(scenario: str, episodes: int, overrides: dict[str, Any]) -> dict[str, Any]:
    """Every number of one scene's row."""
    from agents.evaluate import TEST_SEED, eval_seeds, evaluate
    from cavity_env.scene import load_scene

    goal = load_scene(scenario, overrides).goal
    seeds = eval_seeds(episodes, TEST_SEED)
    drawn = goal_sizes(scenario, seeds, overrides)
    first = goal_sizes(scenario, seeds, {**overrides, "goal.min_goal_m": 0.0}) if goal.min_goal_m else drawn
    row: dict[str, Any] = {
        "scenario": scenario,
        "threshold_mm": goal.success_threshold_m * 1e3,
        "fraction": goal.success_fraction,
        "min_goal_mm": goal.min_goal_m * 1e3,
        "goal_p5_mm": float(np.percentile(drawn, 5)) * 1e3,
        "goal_p50_mm": float(np.percentile(drawn, 50)) * 1e3,
        "goal_p95_mm": float(np.percentile(drawn, 95)) * 1e3,
        "redrawn": float(np.mean(first < goal.min_goal_m)),
        "free_at_rest_threshold_only": float(np.mean(first < goal.success_threshold_m)),
    }
    for policy in ("expert", "zero"):
        log(f"  {scenario}: {policy}, {episodes} test episodes")
        summary, results = evaluate(policy, scenario, episodes, TEST_SEED, overrides=overrides)
        errors = np.array([e.goal_error_m for e in results])
        row[f"{policy}_success"] = summary["success_rate"]
        row[f"{policy}_success_threshold_only"] = float(np.mean(errors < goal.success_threshold_m))
        row[f"{policy}_median_error_mm"] = float(np.median(errors)) * 1e3
    return row


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print, and write ``goals.md`` and ``goals.csv``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.goals", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "the sphere, 2 episodes, 0.05 s goal settling (seconds)")
    parser.add_argument("--episodes", type=int, default=50, help="test episodes per scene (default 50)")
    parser.add_argument("--scenarios", nargs="+", help="scenes (default: every reach and tool scene)")
    args = parser.parse_args(argv)
    from cavity_env import RL_SCENES, TOOL_SCENES

    load_start = load_average()
    out = output_dir(args, RESULTS, "goals")
    scenarios = ["sphere"] if args.quick else (args.scenarios or [*RL_SCENES, *TOOL_SCENES])
    episodes = 2 if args.quick else args.episodes
    overrides = QUICK if args.quick else {}
    rows = [scene_row(s, episodes, overrides) for s in scenarios]

    def pct(value: float) -> str:
        return f"{value:.0%}"

    table = markdown_table(
        [
            "scene",
            "criterion: error below",
            "goals drawn again",
            "goal RMS displacement p5 / p50 / p95 (mm)",
            "free at rest (threshold alone)",
            "expert",
            "expert (threshold alone)",
            "expert median error (mm)",
            "at rest",
        ],
        [
            [
                r["scenario"],
                f"{fmt_g(r['threshold_mm'])} mm"
                + (f" and {r['fraction']:g} x the goal" if r["fraction"] else "")
                + (f"; goals under {fmt_g(r['min_goal_mm'])} mm drawn again" if r["min_goal_mm"] else ""),
                pct(r["redrawn"]),
                " / ".join(fmt_g(r[k]) for k in ("goal_p5_mm", "goal_p50_mm", "goal_p95_mm")),
                pct(r["free_at_rest_threshold_only"]),
                pct(r["expert_success"]),
                pct(r["expert_success_threshold_only"]),
                fmt_g(r["expert_median_error_mm"]),
                pct(r["zero_success"]),
            ]
            for r in rows
        ],
    )
    text = "\n".join(
        [
            "# Goals and the success criterion, per scene",
            "",
            f"Command: `{command_line('benchmarks.agents.goals', argv)}`  ",
            f"Machine: {describe_machine(load_start)}.",
            "",
            f"{episodes} test episodes per scene (reset seeds from the test set). *Goals drawn again*: first"
            " draws under the scene's least goal displacement. *Free at rest (threshold alone)*: first"
            " draws that the threshold alone would count as reached by doing nothing. *Expert*: the scene's"
            " expert (least-squares for force probes, scripted for tools) at the episode's last step, under"
            " the scene's criterion and under the threshold alone; *at rest*: the zero action under the"
            " scene's criterion.",
            "",
            *table,
            "",
        ]
    )
    print(text)
    write_text(out / "goals.md", text)
    write_csv(out / "goals.csv", rows, list(rows[0]), decimals=4)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
