"""SAC + HER beside PPO on one RL scene (the sphere by default): three training seeds, the 100 test episodes.

    python -m benchmarks.agents.sac_her                       # the sphere: trains what is missing, reports
    python -m benchmarks.agents.sac_her --scenario stomach    # another scene (:data:`SCENARIOS`)
    python -m benchmarks.agents.sac_her --quick               # about a minute: 2 seeds of 300 steps, 5 tests

Each seed is one ``python -m agents.sac_her`` process (the hyper-parameters of ``scenarios/zoo/sac.yml``
for the scene's env id, one torch thread), at most ``--jobs`` at a time, in
``runs/sac_her/<scene>/seed<S>``; a seed whose run folder already holds a model is not trained again.
Each final model is then evaluated by :func:`agents.evaluate.evaluate` on the test episodes (cached
beside the run as ``test_eval.json``), and ``<stem>.md``, ``<stem>.json`` and ``<stem>_curve.png`` are
written (:func:`result_stem`: ``sac_her`` for the sphere, ``sac_her_<scene>`` for the others): per seed
and mean ± 95 % t-interval over the seeds, PPO's row of the scene beside it where one is committed
(:func:`ppo_results`).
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
    AGENTS_JSON,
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

DEFAULT_SCENARIO = "sphere"
"""The scene whose results keep the plain names (``sac_her.md``, ...)."""
TIMESTEPS = {
    "sphere": 15_000,
    "stomach": 15_000,
    "colon": 15_000,
    "balloon": 15_000,
    "sphere_tool": 9_000,
    "stomach_tools": 5_000,
    "stomach_plane": 4_000,
}
"""Env steps per seed of each scene: sized to fit three seeds, two at a time, in 35 minutes on the 2 shared
cores (about 700 CPU s per seed, periodic evaluations included; the sphere's 15k-step seeds took 397). The
training's CPU seconds per 1,000 env steps, measured in 300-step runs of the shipped ``sac.yml`` numbers
(one process, one torch thread; the gradient steps dominate and grow with the observation's size): sphere
25, stomach 28, colon 27, balloon 25 (observations of 210-306 numbers); sphere_tool 67, stomach_tools 113,
stomach_plane 143 (1,677-3,489 numbers). The tool scenes' budgets are a few hundred episodes or fewer: a
smoke-sized comparison unless ``--timesteps`` is raised."""
SCENARIOS = tuple(TIMESTEPS)
"""The scenes ``--scenario`` takes: the reach scenes of PPO's ``agents.md`` and the tool scenes."""
EVAL_FREQ = 1500
"""Env steps between the periodic validation evaluations (the learning curve)."""


def result_stem(scenario: str) -> str:
    """The results' file stem: ``sac_her`` for the sphere (the committed names), ``sac_her_<scene>`` else."""
    return "sac_her" if scenario == DEFAULT_SCENARIO else f"sac_her_{scenario}"


def ppo_results(scenario: str) -> Path:
    """The committed PPO results (``agents.json``) that may hold ``scenario``'s entry: the reach scenes'
    ``benchmarks/results/agents.json``, the tool scenes' ``benchmarks/results/agents_tools/agents.json``."""
    from cavity_env import TOOL_SCENES

    return RESULTS / "agents_tools" / "agents.json" if scenario in TOOL_SCENES else AGENTS_JSON


def train_missing(
    runs: Path, scenario: str, seeds: Sequence[int], timesteps: int, eval_freq: int, jobs: int
) -> list[int]:
    """Train every seed of ``scenario`` without a ``model.zip`` under ``runs``, ``jobs`` processes at a time;
    returns the seeds trained."""
    todo = [s for s in seeds if not (runs / scenario / f"seed{s}" / "model.zip").exists()]
    trained = list(todo)
    running: list[tuple[int, subprocess.Popen[bytes]]] = []
    while todo or running:
        while todo and len(running) < jobs:
            seed = todo.pop(0)
            cmd = [sys.executable, "-m", "agents.sac_her", "--scenario", scenario, "--seed", str(seed)]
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


def test_eval(run: Path, scenario: str, episodes: int) -> dict[str, Any]:
    """The final model's test evaluation (cached in ``test_eval.json`` beside it, keyed by episodes)."""
    from agents.evaluate import TEST_SEED, evaluate

    cache = run / "test_eval.json"
    model_time = (run / "model.zip").stat().st_mtime
    if cache.exists():
        cached = json.loads(cache.read_text())
        if cached.get("episodes") == episodes and cached.get("model_mtime") == model_time:
            return dict(cached["summary"])
    summary, _ = evaluate(f"sac:{run}", scenario, episodes, TEST_SEED)
    cache.write_text(json.dumps({"episodes": episodes, "model_mtime": model_time, "summary": summary}) + "\n")
    return summary


def seed_result(run: Path, scenario: str, episodes: int) -> dict[str, Any]:
    """One seed: its metadata, its test evaluation and its learning curve."""
    from agents.curves import read_curve, wall_to_success

    meta = json.loads((run / "metadata.json").read_text())
    curve = read_curve(run / "eval_curve.csv")
    return {
        "seed": meta["seed"],
        "run": str(_shown(run)),
        "timesteps": meta["timesteps"],
        "train_wall_s": meta["train_wall_s"],
        "eval_wall_s": meta["eval_wall_s"],
        "cpu_s": meta["cpu_s"],
        "env_steps_per_s": meta["env_steps_per_s"],
        "wall_to_success_s": wall_to_success(curve),
        "test": test_eval(run, scenario, episodes),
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


def plot(scenario: str, seeds: list[dict[str, Any]], ppo: dict[str, Any] | None, path: Path) -> None:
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
    against = " against PPO" if ppo is not None else ""
    fig.suptitle(f"{scenario}: SAC + HER{against}, periodic validation evaluations")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    log(f"wrote {path}")


def budget_note(scenario: str, timesteps: int, quick: bool) -> str:
    """How the per-seed budget was chosen, for the report: the scene's sized budget, or not."""
    if quick:
        return " (the --quick budget)"
    if timesteps == TIMESTEPS[scenario]:
        return ", sized from a measured short run to finish within 35 minutes"
    return f" (set on the command line; the budget sized for {scenario} is {TIMESTEPS[scenario]:,})"


def _shown(path: Path) -> Path:
    """``path`` relative to the checkout when inside it (as the reports name files)."""
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def ppo_note(scenario: str, ppo: dict[str, Any] | None) -> str:
    """Where the PPO row comes from and how it was trained, or that there is none, for the report."""
    source = _shown(ppo_results(scenario))
    if ppo is None:
        return f" No PPO row: {source} holds no {scenario} entry."
    from agents.config import load_config

    config = load_config(scenario)  # the committed runs' settings: scenarios/agents/<scene>.toml
    return (
        f" PPO's row is the committed one of {source.with_suffix('.md')} ({ppo['ppo'][0]['timesteps']:,}"
        f" steps, {config.n_envs} {config.vec_env} envs, trained on the same kind of shared machine on"
        " another day: its wall-clock is not measured beside these)."
    )


def load_record(runs: Path, scenario: str) -> Path:
    """The file keeping the load the training of ``scenario`` met (``runs/<scene>/training_load.json``;
    a sphere report of runs made before scenes were chosen reads ``runs/training_load.json``)."""
    path = runs / scenario / "training_load.json"
    legacy = runs / "training_load.json"
    return legacy if scenario == DEFAULT_SCENARIO and not path.exists() and legacy.exists() else path


def main(argv: Sequence[str] | None = None) -> int:
    """Train the missing seeds, evaluate the final models, write the results."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.sac_her", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "2 seeds of 300 env steps, 5 test episodes (about a minute)")
    parser.add_argument(
        "--scenario", default=DEFAULT_SCENARIO, choices=SCENARIOS, help="scene (default: %(default)s)"
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    parser.add_argument(
        "--timesteps", type=int, default=None, help="env steps per seed (default: the scene's, TIMESTEPS)"
    )
    parser.add_argument("--jobs", type=int, default=2, help="training processes at a time (default 2)")
    parser.add_argument("--episodes", type=int, default=100, help="test episodes per model (default 100)")
    parser.add_argument("--runs", type=Path, default=None, help="run folders (default runs/sac_her)")
    args = parser.parse_args(argv)
    scenario = args.scenario
    stem = result_stem(scenario)
    out = output_dir(args, RESULTS, stem)
    if args.timesteps is None:
        args.timesteps = TIMESTEPS[scenario]
    if args.quick:
        args.seeds, args.timesteps, args.episodes = args.seeds[:2], 300, 5
    eval_freq = 150 if args.quick else EVAL_FREQ
    runs = args.runs or (out / "runs" if args.quick else ROOT / "runs" / "sac_her")
    load_start = load_average()
    trained = train_missing(runs, scenario, args.seeds, args.timesteps, eval_freq, args.jobs)
    if trained:  # the load the training met, kept for a report made later from the same runs
        loads = runs / scenario / "training_load.json"
        record_load = {"seeds": trained, "start": list(load_start), "end": list(load_average())}
        loads.write_text(json.dumps(record_load) + "\n")
    import torch

    torch.set_num_threads(1)
    loads = load_record(runs, scenario)
    seeds = [seed_result(runs / scenario / f"seed{s}", scenario, args.episodes) for s in args.seeds]
    ppo = ppo_entry(scenario, ppo_results(scenario))
    rows, stats = summary_rows(seeds, ppo)
    span = training_span_s([runs / scenario / f"seed{s}" for s in args.seeds])
    plot(scenario, seeds, ppo, out / f"{stem}_curve.png")
    from agents.sac_her import hyperparameters

    params = hyperparameters(scenario)
    shown = {k: v for k, v in params.items() if k not in ("env_id", "n_timesteps")}
    criterion = _shown(ppo_results(scenario).with_suffix(".md")) if ppo else f"scenarios/{scenario}.toml"
    lines = [
        f"# SAC + HER beside PPO: {scenario}" if ppo else f"# SAC + HER: {scenario}",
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
        f" cores{budget_note(scenario, args.timesteps, args.quick)}. From the first seed's start"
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
        f" (seeds 1000000 + i, every {eval_freq:,} env steps). Success: the {scenario}'s criterion"
        f" ({criterion}). Mean rows: mean over training seeds ± 95 % t-interval over the"
        " seeds. Wall-clock: training only (periodic evaluations excluded), with the process's CPU seconds;"
        " env-steps/s = env steps over that wall-clock." + ppo_note(scenario, ppo),
        "",
        *markdown_table(HEADER, rows),
        "",
        f"![learning curves]({stem}_curve.png)",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    write_text(out / f"{stem}.md", text)
    record = {
        "scenario": scenario,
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
    write_text(out / f"{stem}.json", json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
