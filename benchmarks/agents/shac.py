"""The first-order policy learner (short-horizon backpropagation through the physics) beside PPO.

    python -m benchmarks.agents.shac          # sphere, stomach, 3 seeds each: benchmarks/results/shac.*
    python -m benchmarks.agents.shac --quick  # seconds: 1 sphere seed, a few hundred env steps

For each scene and learner seed, :func:`agents.shac.train` trains a policy (torch on one CPU thread)
with a periodic evaluation on the validation seeds every ``eval_every`` env steps (the learning curve,
as PPO's), then the trained policy runs the test episodes (:data:`agents.evaluate.TEST_SEED`) through
the evaluation loop of :mod:`agents.evaluate` (deterministic actions, the env's own success at the
episode's last step). PPO's row is read from ``benchmarks/results/agents.json`` (its own run, made by
``benchmarks.agents.run_benchmark``); with ``--ppo-runs`` (the PPO run folders,
``<dir>/<scene>/seed<k>/eval_curve.csv``) PPO's wall-clock to the same success levels comes from its
learning curves too.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.curves import SUCCESS_TARGET
from benchmarks.agents.compare import (
    TEST_KEYS,
    fmt_reached,
    plot_curves,
    ppo_entry,
    ppo_stats,
    seed_stats,
    summary_cells,
)
from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    describe_machine,
    load_average,
    log,
    markdown_table,
    output_dir,
    write_csv,
    write_text,
)

SCENE_CONFIGS: dict[str, dict[str, Any]] = {
    "sphere": {"env_steps": 20_000, "eval_every": 2_000},
    "stomach": {"env_steps": 12_000, "eval_every": 1_200},
}
"""Per-scene overrides of :class:`agents.shac.ShacConfig` (the budgets fit ~25 min on one core)."""

TEST_EPISODES = 100
"""Test episodes per trained policy (as the PPO table)."""

TARGET = SUCCESS_TARGET
"""Success rate whose first validation evaluation counts as "to success" (as the PPO table)."""

SHOWN_CONFIG = (
    "num_envs",
    "horizon",
    "episode_steps",
    "learning_rate",
    "lr_final_fraction",
    "hidden",
    "dtype",
)
"""The learner's settings that a results page states."""


def ppo_summary(
    agents_json: Path, scenario: str, runs: Path | None, levels: Sequence[float]
) -> dict[str, Any]:
    """PPO's row for ``scenario`` from the agents benchmark's JSON; wall-clock to ``levels`` from its
    curves where ``runs`` holds them."""
    from agents.curves import read_curve, wall_to_success

    entry = ppo_entry(scenario, agents_json)
    if entry is None:
        return {}
    seeds = entry["ppo"]
    stats = ppo_stats(entry)
    out: dict[str, Any] = {
        "seeds": len(seeds),
        **{key: mean for key, (mean, _) in stats.items()},
        **{f"{key}_t95": stats[key][1] for key in TEST_KEYS},
        "env_steps": int(np.mean([s["timesteps"] for s in seeds])),
        "wall_to_level_s": {},
    }
    for level in levels:
        walls: list[float | None] = [None] * len(seeds)
        if runs is not None:
            for i, s in enumerate(seeds):
                curve = runs / scenario / f"seed{s['seed']}" / "eval_curve.csv"
                walls[i] = wall_to_success(read_curve(curve), level) if curve.exists() else None
            out["wall_to_level_s"][f"{level:g}"] = walls
        elif level == TARGET:
            out["wall_to_level_s"][f"{level:g}"] = [s["wall_to_success_s"] for s in seeds]
    return out


def run_scenario(
    scenario: str, seeds: Sequence[int], quick: bool, dtype: str
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Train and test every seed on ``scenario``: (per-seed results, curve rows)."""
    from agents.envs import make_env
    from agents.evaluate import TEST_SEED, aggregate
    from agents.shac import ShacConfig, config_dict, train, validate

    overrides = dict(SCENE_CONFIGS.get(scenario, {}))
    if quick:
        overrides = {"env_steps": 320, "eval_every": 160, "eval_episodes": 3, "num_envs": 8}
    env = make_env(scenario)
    results, rows = [], []
    test_episodes = 3 if quick else TEST_EPISODES
    for seed in seeds:
        config = replace(ShacConfig(scenario=scenario, seed=seed, dtype=dtype), **overrides)
        log(f"{scenario} seed {seed}: training {config.env_steps} env steps ({config})")
        trained = train(config, env, log)
        test = aggregate(
            validate(trained.policy, env, test_episodes, TEST_SEED), scenario, "shac", TEST_SEED, 0.0
        )
        log(
            f"{scenario} seed {seed}: test success {test['success_rate']:.0%}, error"
            f" {test['goal_error_mm']:.3f} mm, {trained.train_wall_s:.0f} s training"
        )
        results.append(
            {
                "seed": seed,
                "config": config_dict(config),
                "test": test,
                "env_steps": trained.env_steps,
                "episodes": trained.episodes,
                "updates": trained.updates,
                "train_wall_s": trained.train_wall_s,
                "train_cpu_s": trained.train_cpu_s,
                "curve": trained.curve,
                "final_loss": float(np.mean(trained.losses[-20:])),
            }
        )
        rows += [{"scenario": scenario, "seed": seed, **row} for row in trained.curve]
    env.close()
    return results, rows


def scenario_table(scenario: str, runs: list[dict[str, Any]], ppo: dict[str, Any]) -> list[str]:
    """The Markdown table of one scene: the learner's seeds summarised, PPO beside it."""
    from agents.curves import wall_to_success

    level = ppo.get("success_rate")
    header = [
        "learner",
        "test success",
        "final goal error (mm)",
        "effort",
        "env steps / seed",
        "training wall-clock / seed",
        "env-steps/s",
        f"wall-clock to {TARGET:.0%} (validation)",
        "wall-clock to PPO's final success" + (f" ({level:.0%})" if level is not None else ""),
    ]
    stats = seed_stats([r["test"] for r in runs], runs, ("train_wall_s", "train_cpu_s", "env_steps"))
    rows = [
        [
            *summary_cells(
                f"first-order (APG, {len(runs)} seeds)",
                stats,
                stats["env_steps"][0],
                stats["train_wall_s"][0],
                stats["train_cpu_s"][0],
            ),
            fmt_reached([wall_to_success(r["curve"], TARGET) for r in runs]),
            "-" if level is None else fmt_reached([wall_to_success(r["curve"], level) for r in runs]),
        ]
    ]
    if ppo:
        to_level = ppo["wall_to_level_s"]
        p = {key: (ppo[key], ppo.get(f"{key}_t95", 0.0)) for key in TEST_KEYS}
        rows.append(
            [
                *summary_cells(
                    f"PPO ({ppo['seeds']} seeds, agents.json)",
                    p,
                    ppo["env_steps"],
                    ppo["train_wall_s"],
                    ppo["cpu_s"],
                ),
                fmt_reached(to_level.get(f"{TARGET:g}")),
                fmt_reached(to_level.get(f"{level:g}")),
            ]
        )
    return [f"### {scenario}", "", *markdown_table(header, rows), ""]


def plot(results: dict[str, list[dict[str, Any]]], ppo_runs: Path | None, path: Path) -> None:
    """Validation success against env steps and against training wall-clock, per scene; PPO's curves
    beside where their run folders are given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.curves import read_curve

    fig, axes = plt.subplots(len(results), 2, figsize=(10, 3.0 * len(results)), squeeze=False)
    for row, (scenario, runs) in zip(axes, results.items(), strict=True):
        ppo_curves = []
        if ppo_runs is not None:
            ppo_curves = [read_curve(p) for p in sorted((ppo_runs / scenario).glob("seed*/eval_curve.csv"))]
        plot_curves(row, [r["curve"] for r in runs], "first-order (APG)", color="tab:red", alpha=0.8)
        plot_curves(row, ppo_curves, "PPO", color="tab:blue", alpha=0.6)
        for ax, key, label in (
            (row[0], "timesteps", "env steps"),
            (row[1], "wall_s", "training wall-clock (s)"),
        ):
            ax.set_xscale("symlog", linthresh=1000 if key == "timesteps" else 10)
            ax.set_xlabel(f"{label} (log)")
            ax.set_ylabel("validation success (%)")
            ax.set_title(f"{scenario}: one line per seed")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    log(f"wrote {path}")


def main(argv: Sequence[str] | None = None) -> int:
    """Train, test, print the tables and write ``shac.md``, ``shac.json``, ``shac.csv``, ``shac.png``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.shac", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "1 sphere seed, a few hundred env steps, 3 episodes (seconds)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENE_CONFIGS), help="reach scenes")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="learner seeds (0..9)")
    parser.add_argument(
        "--dtype", default="float32", choices=("float32", "float64"), help="rollout precision"
    )
    parser.add_argument(
        "--ppo-runs", type=Path, default=None, help="PPO run folders (<dir>/<scene>/seed<k>), for its curves"
    )
    args = parser.parse_args(argv)
    import torch

    import cavity_env  # noqa: F401  (registers the ids)

    torch.set_num_threads(1)
    load_start = load_average()
    out = output_dir(args, RESULTS, "shac")
    scenarios = ["sphere"] if args.quick else args.scenarios
    seeds = [0] if args.quick else args.seeds
    results: dict[str, list[dict[str, Any]]] = {}
    ppo: dict[str, dict[str, Any]] = {}
    rows: list[dict[str, Any]] = []
    for scenario in scenarios:
        results[scenario], curve_rows = run_scenario(scenario, seeds, args.quick, args.dtype)
        rows += curve_rows
        ppo_level = ppo_summary(RESULTS / "agents.json", scenario, None, []).get("success_rate")
        levels = [TARGET] if ppo_level is None else [TARGET, ppo_level]
        ppo[scenario] = ppo_summary(RESULTS / "agents.json", scenario, args.ppo_runs, levels)
    first = results[scenarios[0]][0]["config"]
    budgets = ", ".join(f"{s} {results[s][0]['config']['env_steps']:,}" for s in scenarios)
    lines = [
        "# First-order policy learner (short-horizon backpropagation through the physics) beside PPO",
        "",
        f"Command: `{command_line('benchmarks.agents.shac', argv)}`  ",
        f"Machine: {describe_machine(load_start)}; torch {torch.__version__}, 1 CPU thread (the learner's"
        " whole run on one core).",
        "",
        "Learner (`agents/shac.py`): an MLP policy trained by Adam on the autograd gradient of the reach"
        " task's reward terms (goal distance and effort), backpropagated through windows of"
        f" {first['horizon']} control period(s) of the scene's own physics on the torch backend"
        f" ({first['dtype']}); no critic (APG). "
        + ", ".join(f"{k} = {first[k]}" for k in SHOWN_CONFIG)
        + f". Budgets, env control steps simulated per seed: {budgets} (one env step is the scene's"
        " `[simulation] substeps` RK4 steps: 10 on the sphere, 12 on the stomach).",
        "",
        "Success: the env's own criterion at the episode's last step, on"
        f" {3 if args.quick else TEST_EPISODES} test episodes (reset seeds 2000000 + i), deterministic"
        " actions; ± is the 95 % t-interval over"
        ' the learner seeds. Curves and "wall-clock to" columns: validation evaluations (40 episodes,'
        " seeds 1000000 + i) every `eval_every` env steps, training wall-clock only (evaluations"
        " excluded), first evaluation at or above the level; mean over the seeds that reached it. PPO's"
        " row is from `benchmarks/results/agents.json` (`agents.md`): its own run, on the same kind of"
        " shared machine but at another time and load, so wall-clock ratios are indicative."
        + (
            " PPO's wall-clock to its own final success comes from its validation curves."
            if args.ppo_runs is not None
            else ""
        ),
        "",
    ]
    for scenario in scenarios:
        lines += scenario_table(scenario, results[scenario], ppo[scenario])
    lines.append("Learning curves: `shac.png` (validation success against env steps and wall-clock).")
    text = "\n".join(lines) + "\n"
    print(text)
    write_text(out / "shac.md", text)
    from agents.curves import CURVE_FIELDS

    write_csv(out / "shac.csv", rows, ("scenario", "seed", *CURVE_FIELDS), decimals=6)
    log(f"wrote {out / 'shac.csv'}")
    record = {"command": command_line("benchmarks.agents.shac", argv), "results": results, "ppo": ppo}
    write_text(out / "shac.json", json.dumps(record, indent=1) + "\n")
    plot(results, args.ppo_runs, out / "shac.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
