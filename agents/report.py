"""The results table and learning curves of trained runs against the reference policies.

``python -m agents.report --runs runs/agents --episodes 100 --out benchmarks/results``:

* evaluates every run's final model (``<runs>/<scenario>/seed*/``) and the references (random,
  zero force, expert) on the same fixed test seeds (:data:`agents.evaluate.TEST_SEED`, never used in
  training or tuning; cached beside the runs as JSON);
* PPO rows: mean over training seeds of each seed's evaluation mean, with a 95 % confidence
  interval from Student's t over the seeds; reference rows (no training seed): mean over the
  evaluation episodes with a normal-approximation 95 % interval;
* episodes and wall-clock to success: training episodes and training wall-clock (evaluations
  excluded) until a periodic evaluation first reached ``--target`` success (mean over the seeds that
  reached it; "not reached" counts are stated);
* training cost per seed: wall-clock time (evaluations excluded), CPU time, env steps per second;
* across scenes (the protocol of rliable, Agarwal et al. 2021): the interquartile mean and the mean of
  the PPO runs' test success over every (scene, seed) run, with 95 % percentile intervals from a
  stratified bootstrap (runs resampled within each scene). Written here rather than taken from
  rliable 1.2: it imports ``arch`` 7.2, which fails to import beside pandas 3.1 (a TypeError from
  pandas' ``deprecate_kwarg``); the IQM itself is scipy's ``trim_mean`` with 25 % cut at each end,
  as rliable computes it;
* writes ``agents.md`` (the table), ``agents.json`` (every number) and ``agents_curve.png``
  (success rate and goal error against env steps, mean over seeds with a min-max band, and success
  rate against each seed's training wall-clock, from the
  periodic evaluations on the first ``eval_episodes`` validation seeds; the reference lines are on
  those same episodes).

Bad input (an unknown scene, a runs folder that is missing or a file, an output folder that is a file,
an episode count or target out of range) is one line on stderr and exit status 2, before anything runs.
"""

from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import ConfigError
from agents.curves import episodes_to_success, read_curve, wall_to_success
from agents.evaluate import MAX_EPISODES, TEST_SEED, VALIDATION_SEED, evaluate
from cavity_env.cli import USER_ERRORS, ArgumentParser, out_dir, report_error
from cavity_env.scene import load_scene
from cavity_env.scene.spec import NAME_PATTERN

PROG = "python -m agents.report"

REFERENCES = ("expert", "random", "zero")
SCENARIO_ORDER = ("sphere", "stomach", "colon", "balloon")


def t_ci95(values: Any) -> float:
    """Half-width of Student's t 95 % interval of the mean of a few values (0 for fewer than 2)."""
    from scipy.stats import t

    v = np.asarray(values, dtype=np.float64)
    if v.size < 2:
        return 0.0
    return float(t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


BOOTSTRAP_REPS = 5000
"""Resamples of the stratified bootstrap (rliable's default is 50,000; 5,000 puts the interval ends
within about 1 point of success rate of it here)."""


def iqm(scores: Any) -> float:
    """Interquartile mean: the mean of the middle 50 % of ``scores`` (25 % cut at each end)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(scores, dtype=np.float64), 0.25, axis=None))


def stratified_bootstrap_ci(
    groups: list[list[float]], statistic: Any, reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> tuple[float, float]:
    """95 % percentile interval of ``statistic`` of the pooled scores, resampling each group's scores
    with replacement within the group (the tasks are fixed, the runs are the sample)."""
    rng = np.random.default_rng(seed)
    values = np.empty(reps)
    arrays = [np.asarray(g, dtype=np.float64) for g in groups]
    for i in range(reps):
        values[i] = statistic(np.concatenate([a[rng.integers(0, a.size, a.size)] for a in arrays]))
    low, high = np.percentile(values, [2.5, 97.5])
    return float(low), float(high)


def aggregate(results: list[dict[str, Any]]) -> dict[str, Any] | None:
    """IQM and mean of the PPO runs' test success over every (scene, seed), with stratified bootstrap
    intervals; None with fewer than two scenes that have runs."""
    groups = {
        s["scenario"]: [float(r["eval"]["success_rate"]) for r in s["ppo"]] for s in results if s["ppo"]
    }
    if len(groups) < 2:
        return None
    pooled = [v for g in groups.values() for v in g]
    out: dict[str, Any] = {"scenes": list(groups), "runs": len(pooled), "bootstrap_reps": BOOTSTRAP_REPS}
    for name, statistic in (("iqm", iqm), ("mean", np.mean)):
        low, high = stratified_bootstrap_ci(list(groups.values()), statistic)
        out[name] = {"value": float(statistic(pooled)), "ci95": [low, high]}
    return out


def aggregate_markdown(agg: dict[str, Any]) -> list[str]:
    """The across-scenes table of :func:`aggregate`."""
    lines = [
        "### Across scenes",
        "",
        f"PPO's test success over all {agg['runs']} runs ({', '.join(agg['scenes'])}; every seed), with"
        f" 95 % stratified bootstrap intervals ({agg['bootstrap_reps']:,} resamples, runs resampled within"
        " each scene): the interquartile mean (the mean of the middle half of the runs) and the mean.",
        "",
        "| statistic | PPO success | 95 % interval |",
        "|---|---|---|",
    ]
    for name, title in (("iqm", "IQM"), ("mean", "mean")):
        v = agg[name]
        lines.append(
            f"| {title} | {100 * v['value']:.0f} % | {100 * v['ci95'][0]:.0f} – {100 * v['ci95'][1]:.0f} % |"
        )
    return [*lines, ""]


def cached_eval(
    path: Path, policy: str, scenario: str, episodes: int, refresh: bool, seed: int = TEST_SEED
) -> dict[str, Any]:
    """The evaluation stored at ``path`` (``summary`` and per-episode ``episodes``), or a fresh one."""
    if path.exists() and not refresh:
        stored: dict[str, Any] = json.loads(path.read_text())
        summary = stored.get("summary", {})
        if summary.get("episodes") == episodes and summary.get("seed") == seed:
            return stored
    which = "test" if seed == TEST_SEED else "validation"
    print(f"  evaluating {policy} on {scenario} ({episodes} {which} episodes)", file=sys.stderr, flush=True)
    summary, results = evaluate(policy, scenario, episodes, seed)
    stored = {"summary": summary, "episodes": [asdict(e) for e in results]}
    path.write_text(json.dumps(stored, indent=1) + "\n")
    return stored


def scenario_runs(runs_dir: Path, scenario: str) -> list[Path]:
    """Run folders of a scenario that finished (hold ``metadata.json``), by seed."""
    found = [p.parent for p in (runs_dir / scenario).glob("seed*/metadata.json")]
    return sorted(found, key=lambda p: int(p.name.removeprefix("seed")))


def summarize_scenario(
    runs_dir: Path, scenario: str, episodes: int, target: float, refresh: bool
) -> dict[str, Any]:
    """Every number of one scenario's rows."""
    runs = scenario_runs(runs_dir, scenario)
    (runs_dir / scenario).mkdir(parents=True, exist_ok=True)  # the references' cache lives there
    seeds: list[dict[str, Any]] = []
    for run in runs:
        meta = json.loads((run / "metadata.json").read_text())
        final = cached_eval(run / f"final_eval_{episodes}.json", f"ppo:{run}", scenario, episodes, refresh)
        curve_episodes = int(meta["eval_episodes"])
        curve = read_curve(run / "eval_curve.csv")
        seeds.append(
            {
                "seed": meta["seed"],
                "run": str(run),
                "eval": final["summary"],
                "curve_episodes": curve_episodes,
                "timesteps": meta["timesteps"],
                "train_wall_s": meta["train_wall_s"],
                "cpu_s": meta["cpu_s"],
                "env_steps_per_s": meta["env_steps_per_s"],
                "episodes_to_success": episodes_to_success(curve, target),
                "wall_to_success_s": wall_to_success(curve, target),
                "curve": curve,
            }
        )
    stored = {
        name: cached_eval(
            runs_dir / scenario / f"reference_{name}_{episodes}.json", name, scenario, episodes, refresh
        )
        for name in REFERENCES
    }
    # The curves' periodic evaluations run on the first eval_episodes validation seeds: so do their lines.
    n_curve = min((r["curve_episodes"] for r in seeds), default=min(episodes, 40))
    validation = {
        name: cached_eval(
            runs_dir / scenario / f"validation_{name}_{n_curve}.json",
            name,
            scenario,
            n_curve,
            refresh,
            VALIDATION_SEED,
        )
        for name in REFERENCES
    }
    return {
        "scenario": scenario,
        "episodes": episodes,
        "target": target,
        "ppo": seeds,
        "references": {name: e["summary"] for name, e in stored.items()},
        "curve_episodes": n_curve,
        "curve_references": {name: e["summary"] for name, e in validation.items()},
    }


def _pm(mean: float, half: float, digits: int, scale: float = 1.0, suffix: str = "") -> str:
    return f"{mean * scale:.{digits}f} ± {half * scale:.{digits}f}{suffix}"


def ppo_row(s: dict[str, Any]) -> dict[str, str]:
    """Table cells of the PPO row of a scenario (mean ± t-interval over seeds)."""
    evals = [r["eval"] for r in s["ppo"]]

    def col(key: str) -> tuple[float, float]:
        """Mean over seeds of ``key`` and its t half-width (NaN where no seed has a value)."""
        v = [e[key] for e in evals if e[key] is not None]
        return (float(np.mean(v)), t_ci95(v)) if v else (math.nan, 0.0)

    n = len(s["ppo"])

    def to_success(key: str, unit: str = "") -> str:
        """Mean over the seeds that reached the target of ``key``, saying how many did."""
        reached = [r[key] for r in s["ppo"] if r.get(key) is not None]
        if not reached:
            return f"not reached (0/{n})"
        return f"{np.mean(reached):.0f}{unit}" + (f" ({len(reached)}/{n} seeds)" if len(reached) < n else "")

    wall = [r["train_wall_s"] for r in s["ppo"]]
    cpu = [r["cpu_s"] for r in s["ppo"]]
    rate = [r["env_steps_per_s"] for r in s["ppo"]]
    return {
        "policy": f"PPO ({n} seeds)",
        "success": _pm(*col("success_rate"), 0, 100, " %"),
        "error": _pm(*col("goal_error_mm"), 3),
        "effort": _pm(*col("effort"), 3),
        "steps": _pm(*col("steps_to_success"), 1),
        "episodes": to_success("episodes_to_success"),
        "wall_to_success": to_success("wall_to_success_s", " s"),
        "budget": f"{int(np.mean([r['timesteps'] for r in s['ppo']])):,} steps",
        "wall": f"{np.mean(wall):.0f} s ({np.mean(cpu):.0f} CPU s)",
        "rate": f"{np.mean(rate):.0f}",
    }


def reference_row(name: str, e: dict[str, Any]) -> dict[str, str]:
    """Table cells of a reference policy (mean ± normal interval over evaluation episodes)."""
    steps = e["steps_to_success"]
    return {
        "policy": name,
        "success": _pm(e["success_rate"], e["success_rate_ci95"], 0, 100, " %"),
        "error": _pm(e["goal_error_mm"], e["goal_error_mm_ci95"], 3),
        "effort": f"{e['effort']:.3f}",
        "steps": "-" if steps is None else f"{steps:.1f}",
        "episodes": "-",
        "wall_to_success": "-",
        "budget": "-",
        "wall": "-",
        "rate": "-",
    }


COLUMNS = (
    ("policy", "policy"),
    ("success", "success rate"),
    ("error", "final goal error (mm)"),
    ("effort", "effort"),
    ("steps", "steps to success"),
    ("episodes", "episodes to success"),
    ("wall_to_success", "wall-clock to success"),
    ("budget", "training budget / seed"),
    ("wall", "training wall-clock / seed"),
    ("rate", "env-steps/s"),
)


def markdown(results: list[dict[str, Any]], header: str) -> str:
    """The results table of every scenario, in Markdown."""
    lines = [header, ""]
    for s in results:
        lines += [f"### {s['scenario']}", ""]
        lines.append("| " + " | ".join(title for _, title in COLUMNS) + " |")
        lines.append("|" + "---|" * len(COLUMNS))
        rows = ([ppo_row(s)] if s["ppo"] else []) + [reference_row(n, s["references"][n]) for n in REFERENCES]
        for row in rows:
            lines.append("| " + " | ".join(row[key] for key, _ in COLUMNS) + " |")
        lines.append("")
    agg = aggregate(results)
    if agg is not None:
        lines += aggregate_markdown(agg)
    return "\n".join(lines)


def plot_curves(results: list[dict[str, Any]], path: Path) -> None:
    """Success rate and goal error against env steps per scenario: seed mean, min-max band, references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    shown = [s for s in results if s["ppo"]]
    if not shown:
        return
    fig, axes = plt.subplots(len(shown), 3, figsize=(14, 2.8 * len(shown)), squeeze=False)
    colors = {"expert": "tab:green", "random": "tab:orange", "zero": "tab:gray"}
    for row, s in zip(axes, shown, strict=True):
        curves = [r["curve"] for r in s["ppo"]]
        grid = np.unique(np.concatenate([[c["timesteps"] for c in curve] for curve in curves]))
        for ax, key, scale, label in (
            (row[0], "success_rate", 100.0, "success rate (%)"),
            (row[1], "goal_error_mm", 1.0, "final goal error (mm)"),
        ):
            ys = np.array(
                [np.interp(grid, [c["timesteps"] for c in cv], [c[key] * scale for c in cv]) for cv in curves]
            )
            ax.plot(grid, ys.mean(axis=0), color="tab:blue", label=f"PPO (mean of {len(curves)} seeds)")
            ax.fill_between(
                grid, ys.min(axis=0), ys.max(axis=0), color="tab:blue", alpha=0.2, label="min-max"
            )
            for name in REFERENCES:
                value = s["curve_references"][name][key] * scale
                ax.axhline(value, color=colors[name], ls="--", lw=1, label=name)
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:g}k"))
            ax.set_xlabel("env steps")
            ax.set_ylabel(label)
            ax.set_title(f"{s['scenario']} ({s['curve_episodes']} validation episodes per point)")
            ax.grid(alpha=0.3)
        row[1].set_yscale("log")
        # wall-clock: each seed on its own clock (their evaluations fall at different times)
        for i, curve in enumerate(curves):
            row[2].plot(
                [c["wall_s"] for c in curve],
                [100.0 * c["success_rate"] for c in curve],
                color="tab:blue",
                alpha=0.45 + 0.55 * (i == 0),
                lw=1,
                label="PPO, one line per seed" if i == 0 else None,
            )
        row[2].axhline(
            100.0 * s["curve_references"]["expert"]["success_rate"], color=colors["expert"], ls="--", lw=1
        )
        row[2].set_xlabel("training wall-clock (s, evaluations excluded)")
        row[2].set_ylabel("success rate (%)")
        row[2].set_title(f"{s['scenario']}: against wall-clock")
        row[2].grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    axes[0][2].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _strip(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Results without the bulky per-row curves (kept in the runs) for ``agents.json``."""
    return [{**s, "ppo": [{k: v for k, v in r.items() if k != "curve"} for r in s["ppo"]]} for s in results]


def check_arguments(runs: Path, names: list[str], episodes: int, target: float) -> None:
    """Refuse bad arguments before any evaluation runs (ConfigError or SceneError, naming them)."""
    if not 1 <= episodes <= MAX_EPISODES:
        raise ConfigError(f"--episodes {episodes}: out of range; allowed: 1..{MAX_EPISODES}")
    if not 0.0 < target <= 1.0:
        raise ConfigError(f"--target {target:g}: out of range; allowed: > 0 and <= 1 (a success rate)")
    if not runs.is_dir():
        problem = "a file, not a folder" if runs.exists() else "no such folder"
        raise ConfigError(f"--runs {str(runs)!r}: {problem} (the folder of trained runs)")
    for name in names:
        if re.fullmatch(NAME_PATTERN, name) is None:  # it names a folder under --runs
            raise ConfigError(
                f"--scenarios {name!r}: not a scene name; allowed: text matching {NAME_PATTERN}"
            )
        load_scene(name)  # an unknown scene fails now, naming the available ones


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--runs", type=Path, default=Path("runs/agents"), help="folder of runs (default %(default)s)"
    )
    p.add_argument("--scenarios", nargs="*", help="scenarios (default: every one with runs)")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes (default %(default)s)")
    p.add_argument("--target", type=float, default=0.8, help="success rate for episodes-to-success")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results"), help="output folder")
    p.add_argument("--header", default="", help="text above the tables (budgets, machine, commands)")
    p.add_argument("--refresh", action="store_true", help="re-evaluate even where a cached result exists")
    args = p.parse_args(argv)
    try:
        names = args.scenarios or [n for n in SCENARIO_ORDER if (args.runs / n).is_dir()]
        check_arguments(args.runs, names, args.episodes, args.target)
        out = out_dir("--out", args.out)
        results = []
        for name in names:
            print(f"{name}:", file=sys.stderr, flush=True)
            results.append(summarize_scenario(args.runs, name, args.episodes, args.target, args.refresh))
    except USER_ERRORS as err:  # bad input; a bug keeps its traceback
        return report_error(PROG, err)
    table = markdown(results, args.header)
    (out / "agents.md").write_text(table + "\n")
    (out / "agents.json").write_text(json.dumps(_strip(results), indent=1) + "\n")
    agg = aggregate(results)
    if agg is not None:
        (out / "agents_aggregate.json").write_text(json.dumps(agg, indent=1) + "\n")
    plot_curves(results, out / "agents_curve.png")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
