"""SAC + HER beside PPO on the sphere reach scene: three training seeds, the 100 test episodes.

    python -m benchmarks.agents.sac_her           # trains what is missing under runs/sac_her, then reports
    python -m benchmarks.agents.sac_her --quick   # about a minute: 2 seeds of 300 steps, 5 test episodes

Each seed is one ``python -m agents.sac_her`` process (the hyper-parameters of ``scenarios/zoo/sac.yml``,
one torch thread), at most ``--jobs`` at a time; a seed whose run folder already holds a model is not
trained again. Each final model is then evaluated by :func:`agents.evaluate.evaluate` on the test
episodes (cached beside the run as ``test_eval.json``), and ``sac_her.md``, ``sac_her.json`` and
``sac_her_curve.png`` are written: per seed and mean ± 95 % t-interval over the seeds, PPO's sphere row
of ``benchmarks/results/agents.json`` beside it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.agents.compare import (
    fmt_reached,
    plot_curves,
    ppo_entry,
    ppo_stats,
    seed_stats,
    summary_cells,
)
from benchmarks.common import (
    RESULTS,
    ROOT,
    add_output_args,
    command_line,
    describe_machine,
    load_average,
    log,
    markdown_table,
    output_dir,
    write_text,
)

SCENARIO = "sphere"
TIMESTEPS = 15_000
"""Env steps per seed: measured to fit three seeds, two at a time, in 35 minutes on the 2 shared cores."""
EVAL_FREQ = 1500
"""Env steps between the periodic validation evaluations (the learning curve)."""


def train_missing(runs: Path, seeds: Sequence[int], timesteps: int, eval_freq: int, jobs: int) -> list[int]:
    """Train every seed without a ``model.zip`` under ``runs``, ``jobs`` processes at a time; returns the
    seeds trained."""
    todo = [s for s in seeds if not (runs / SCENARIO / f"seed{s}" / "model.zip").exists()]
    trained = list(todo)
    running: list[tuple[int, subprocess.Popen[bytes]]] = []
    while todo or running:
        while todo and len(running) < jobs:
            seed = todo.pop(0)
            cmd = [sys.executable, "-m", "agents.sac_her", "--scenario", SCENARIO, "--seed", str(seed)]
            cmd += ["--timesteps", str(timesteps), "--eval-freq", str(eval_freq), "--out-dir", str(runs)]
            cmd += ["--force"]
            log(f"training seed {seed}: {' '.join(cmd[1:])}")
            running.append((seed, subprocess.Popen(cmd, cwd=ROOT)))
        time.sleep(1.0)
        for item in list(running):
            seed, proc = item
            if proc.poll() is not None:
                running.remove(item)
                if proc.returncode != 0:
                    raise SystemExit(f"seed {seed}: agents.sac_her exited with status {proc.returncode}")
                log(f"seed {seed} done")
    return trained


def test_eval(run: Path, episodes: int) -> dict[str, Any]:
    """The final model's test evaluation (cached in ``test_eval.json`` beside it, keyed by episodes)."""
    from agents.evaluate import TEST_SEED, evaluate

    cache = run / "test_eval.json"
    model_time = (run / "model.zip").stat().st_mtime
    if cache.exists():
        cached = json.loads(cache.read_text())
        if cached.get("episodes") == episodes and cached.get("model_mtime") == model_time:
            return dict(cached["summary"])
    summary, _ = evaluate(f"sac:{run}", SCENARIO, episodes, TEST_SEED)
    cache.write_text(json.dumps({"episodes": episodes, "model_mtime": model_time, "summary": summary}) + "\n")
    return summary


def seed_result(run: Path, episodes: int) -> dict[str, Any]:
    """One seed: its metadata, its test evaluation and its learning curve."""
    from agents.curves import read_curve, wall_to_success

    meta = json.loads((run / "metadata.json").read_text())
    curve = read_curve(run / "eval_curve.csv")
    return {
        "seed": meta["seed"],
        "run": str(run.relative_to(ROOT)) if run.is_relative_to(ROOT) else str(run),
        "timesteps": meta["timesteps"],
        "train_wall_s": meta["train_wall_s"],
        "eval_wall_s": meta["eval_wall_s"],
        "cpu_s": meta["cpu_s"],
        "env_steps_per_s": meta["env_steps_per_s"],
        "wall_to_success_s": wall_to_success(curve),
        "test": test_eval(run, episodes),
        "curve": curve,
    }


def training_span_s(runs: Sequence[Path]) -> float:
    """Wall-clock seconds from the first run's start to the last run's end (their ``metadata.json``)."""
    from datetime import datetime

    starts, ends = [], []
    for run in runs:
        meta = json.loads((run / "metadata.json").read_text())
        end = datetime.strptime(meta["finished"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
        starts.append(end - meta["wall_s"])
        ends.append(end)
    return max(ends) - min(starts)


RUN_KEYS = ("train_wall_s", "cpu_s", "env_steps_per_s")
"""Per-seed training figures summarised over the seeds."""


def summary_rows(seeds: list[dict[str, Any]], ppo: dict[str, Any] | None) -> tuple[list[list[str]], dict]:
    """The table's rows (per seed, SAC + HER mean, PPO) and the numbers behind the mean row."""
    rows = []
    for s in seeds:
        t = s["test"]
        reached = s["wall_to_success_s"]
        rows.append(
            [
                f"SAC + HER seed {s['seed']}",
                f"{t['success_rate'] * 100:.0f} %",
                f"{t['goal_error_mm']:.3f}",
                f"{t['effort']:.3f}",
                f"{s['timesteps']:,}",
                f"{s['train_wall_s']:.0f} s ({s['cpu_s']:.0f} CPU s)",
                f"{s['env_steps_per_s']:.0f}",
                "not reached" if reached is None else f"{reached:.0f} s",
            ]
        )
    stats = seed_stats([s["test"] for s in seeds], seeds, RUN_KEYS)
    rows.append(
        [
            *summary_cells(f"**SAC + HER ({len(seeds)} seeds)**", stats, *_budget(seeds, stats)),
            fmt_reached([s["wall_to_success_s"] for s in seeds]),
        ]
    )
    if ppo is not None:
        runs = ppo["ppo"]
        p = ppo_stats(ppo)
        rows.append(
            [
                *summary_cells(f"PPO ({len(runs)} seeds, agents.md)", p, *_budget(runs, p)),
                fmt_reached([r.get("wall_to_success_s") for r in runs]),
            ]
        )
        stats["ppo"] = p  # type: ignore[assignment]
    return rows, stats


def _budget(
    runs: Sequence[dict[str, Any]], stats: dict[str, tuple[float, float]]
) -> tuple[float, float, float]:
    """Env steps per seed, mean training wall-clock and CPU seconds (the summary row's budget cells)."""
    return float(runs[0]["timesteps"]), stats["train_wall_s"][0], stats["cpu_s"][0]


HEADER = [
    "policy",
    "test success",
    "final goal error (mm)",
    "effort",
    "env steps / seed",
    "training wall-clock / seed",
    "env-steps/s",
    "wall-clock to 80 % validation success",
]


def plot(seeds: list[dict[str, Any]], ppo: dict[str, Any] | None, path: Path) -> None:
    """Validation success against env steps and against training wall-clock, per seed and mean; PPO's
    curves from its run folders when they are on this machine."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.curves import read_curve

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    plot_curves(axes, [s["curve"] for s in seeds], f"SAC + HER ({len(seeds)} seeds)", color="C0", alpha=0.8)
    if ppo is not None:
        paths = [ROOT / r["run"] / "eval_curve.csv" for r in ppo["ppo"]]
        curves = [read_curve(p) for p in paths if p.exists()]
        plot_curves(axes, curves, f"PPO ({len(ppo['ppo'])} seeds, agents.md)", color="C1", alpha=0.6)
    xlabels = ("env steps (log scale; the untrained point at 0 left out)", "training wall-clock (s)")
    for ax, xlabel in zip(axes, xlabels, strict=True):
        ax.axhline(80, color="grey", ls="--", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("validation success (40 episodes, %)")
        ax.set_ylim(0, 100)
    axes[0].legend(fontsize=8)
    axes[0].set_xscale("log")
    fig.suptitle(f"{SCENARIO}: SAC + HER against PPO, periodic validation evaluations")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    log(f"wrote {path}")


def main(argv: Sequence[str] | None = None) -> int:
    """Train the missing seeds, evaluate the final models, write the results."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.sac_her", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "2 seeds of 300 env steps, 5 test episodes (about a minute)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    parser.add_argument("--timesteps", type=int, default=TIMESTEPS, help="env steps per seed")
    parser.add_argument("--jobs", type=int, default=2, help="training processes at a time (default 2)")
    parser.add_argument("--episodes", type=int, default=100, help="test episodes per model (default 100)")
    parser.add_argument("--runs", type=Path, default=None, help="run folders (default runs/sac_her)")
    args = parser.parse_args(argv)
    out = output_dir(args, RESULTS, "sac_her")
    if args.quick:
        args.seeds, args.timesteps, args.episodes = args.seeds[:2], 300, 5
    eval_freq = 150 if args.quick else EVAL_FREQ
    runs = args.runs or (out / "runs" if args.quick else ROOT / "runs" / "sac_her")
    load_start = load_average()
    trained = train_missing(runs, args.seeds, args.timesteps, eval_freq, args.jobs)
    loads = runs / "training_load.json"
    if trained:  # the load the training met, kept for a report made later from the same runs
        record_load = {"seeds": trained, "start": list(load_start), "end": list(load_average())}
        loads.write_text(json.dumps(record_load) + "\n")
    import torch

    torch.set_num_threads(1)
    seeds = [seed_result(runs / SCENARIO / f"seed{s}", args.episodes) for s in args.seeds]
    ppo = ppo_entry(SCENARIO)
    rows, stats = summary_rows(seeds, ppo)
    span = training_span_s([runs / SCENARIO / f"seed{s}" for s in args.seeds])
    plot(seeds, ppo, out / "sac_her_curve.png")
    from agents.sac_her import hyperparameters

    params = hyperparameters(SCENARIO)
    shown = {k: v for k, v in params.items() if k not in ("env_id", "n_timesteps")}
    lines = [
        f"# SAC + HER beside PPO: {SCENARIO}",
        "",
        f"Command: `{command_line('benchmarks.agents.sac_her', argv)}`  ",
        f"Machine: {describe_machine(load_start)}; torch {torch.__version__}, 1 thread per training process,"
        f" {args.jobs} training processes at a time.",
        "",
        *(
            [
                "Load average (1, 5, 15 min) while seeds {} trained: {} at the start, {} at the end.".format(
                    ", ".join(map(str, t["seeds"])),
                    ", ".join(f"{x:.1f}" for x in t["start"]),
                    ", ".join(f"{x:.1f}" for x in t["end"]),
                ),
                "",
            ]
            if loads.exists() and (t := json.loads(loads.read_text()))
            else []
        ),
        f"CPU budget: {args.timesteps:,} env steps per seed (one gradient step per env step, one torch"
        f" thread), {len(args.seeds)} seeds, at most {args.jobs} training processes at a time on the 2 shared"
        " cores, sized from a measured short run to finish within 35 minutes. From the first seed's start"
        f" to the last seed's end the training took {span / 60:.1f} minutes of wall-clock (periodic"
        " evaluations included)"
        + (f"; seeds {', '.join(map(str, trained))} trained in this invocation." if trained else ".")
        + (
            f" Seeds {', '.join(map(str, args.seeds[: args.jobs]))} trained side by side, then"
            f" {', '.join(map(str, args.seeds[args.jobs :]))} as process slots freed (beside the other"
            " engineers' jobs), so a seed's wall-clock and env-steps/s depend on how many ran at once; its"
            " CPU seconds are the comparable cost."
            if len(args.seeds) > args.jobs
            else ""
        ),
        "",
        f"Hyper-parameters: `scenarios/zoo/sac.yml`, entry `{params['env_id']}` (rl-zoo3's file), its"
        f" `n_timesteps` replaced by the budget above: `{json.dumps(shown)}`. Observations normalised"
        " (`VecNormalize`, rewards not), saved with the model.",
        "",
        f"Every final model is evaluated on the same {args.episodes} test episodes as PPO (reset seeds"
        " 2000000 + i) by `agents.evaluate`, acting deterministically; the learning curves and the"
        " wall-clock to 80 % come from the periodic evaluations on the first 40 validation episodes"
        f" (seeds 1000000 + i, every {eval_freq:,} env steps). Success: the sphere's criterion"
        " (benchmarks/results/agents.md). Mean rows: mean over training seeds ± 95 % t-interval over the"
        " seeds. Wall-clock: training only (periodic evaluations excluded), with the process's CPU seconds;"
        " env-steps/s = env steps over that wall-clock. PPO's row is the committed one of"
        " benchmarks/results/agents.md (200k steps, 16 native envs, trained on the same kind of shared"
        " machine on another day: its wall-clock is not measured beside these).",
        "",
        *markdown_table(HEADER, rows),
        "",
        "![learning curves](sac_her_curve.png)",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    write_text(out / "sac_her.md", text)
    record = {
        "scenario": SCENARIO,
        "command": command_line("benchmarks.agents.sac_her", argv),
        "timesteps": args.timesteps,
        "seeds_trained_here": trained,
        "training_span_s": round(span, 1),
        "jobs": args.jobs,
        "episodes": args.episodes,
        "hyperparameters": shown,
        "sac_her": [{k: v for k, v in s.items() if k != "curve"} for s in seeds],
        "sac_her_mean_ci95": {k: v for k, v in stats.items() if k != "ppo"},
        "ppo_mean_ci95": stats.get("ppo"),
    }
    write_text(out / "sac_her.json", json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
