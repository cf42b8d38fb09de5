"""The single env's overhead: one step's wall time minus its physics, this tree against a baseline commit.

``python -m benchmarks.envs.overhead --baseline 1a77890`` checks the baseline out into a git worktree
(kept under the system's temp folder, so its numba cache survives between runs) and runs the same
timing script in a subprocess of each tree, alternating trees round by round, so the shared machine's
drift hits both alike. Per tree and scene: one ``CavityReach-v0`` env stepped with a fixed action for a
long episode (no resets in the timed window), and the same state advanced and inspected by the physics
alone; the overhead is the difference. The table gives the best round of each (least disturbed).
Results: ``benchmarks/results/envs_overhead.{md,json}``; ``--quick`` compares this tree with itself in
seconds, into a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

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

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ("sphere", "stomach")

TIMING = r"""
import json, sys, time
import numpy as np
import gymnasium as gym
import cavity_env  # noqa: F401

scenario, steps = sys.argv[1], int(sys.argv[2])
env = gym.make("CavityReach-v0", scenario=scenario, **{"episode.max_steps": 10 * steps + 100}).unwrapped
env.reset(seed=0)
action = np.full(env.action_space.shape, 0.5, dtype=np.float32)
for _ in range(50):
    env.step(action)
t0, c0 = time.perf_counter(), time.process_time()
for _ in range(steps):
    env.step(action)
step_s, step_cpu = (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps

task, batch = env.task, env.batch
try:  # this tree's API
    from cavity_env.physics import Control
    from cavity_env.physics import probes as P

    forces = task.probe_forces(batch.frames, action[None].astype(np.float64))
    f_ext = P.vertex_forces(batch.weights, forces)

    def physics():
        new = task.simulator.advance(batch.physics, Control(f_ext))
        task.simulator.inspect(new)
except (ImportError, AttributeError):  # the baseline's API
    from cavity_env.envs import probes as P
    from cavity_env.envs.core import summarize
    from cavity_env.physics import step

    forces = P.action_to_forces(task.scene.probes, batch.frames, action[None].astype(np.float64))
    f_ext = P.vertex_forces(batch.weights, forces)
    sim = task.scene.simulation

    def physics():
        new = step(task.model, batch.physics, f_ext, sim.dt_s, substeps=sim.substeps,
                   integrator=sim.integrator, backend=sim.backend, options=sim.options)
        summarize(task, new)

for _ in range(50):
    physics()
t0, c0 = time.perf_counter(), time.process_time()
for _ in range(steps):
    physics()
phys_s, phys_cpu = (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps
print(json.dumps({"step_s": step_s, "step_cpu_s": step_cpu, "physics_s": phys_s, "physics_cpu_s": phys_cpu}))
"""


def baseline_tree(rev: str) -> Path:
    """A worktree of ``rev`` (created once, reused: its numba cache is then warm)."""
    sha = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True, capture_output=True, text=True
    ).stdout.strip()
    tree = Path(tempfile.gettempdir()) / f"cavity-env-baseline-{sha}"
    if not (tree / "cavity_env").is_dir():
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(tree), sha],
            check=True,
            capture_output=True,
        )
    return tree


def time_tree(tree: Path, scenario: str, steps: int) -> dict[str, float]:
    """One timing run of ``scenario`` in ``tree`` (a subprocess importing that tree's package)."""
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", TIMING, scenario, str(steps)],
        cwd=tree,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def run(trees: dict[str, Path], scenarios: Sequence[str], rounds: int, steps: int) -> dict[str, Any]:
    """Best round per tree and scene (trees alternate within each round)."""
    best: dict[str, dict[str, dict[str, float]]] = {name: {} for name in trees}
    for r in range(rounds):
        for scenario in scenarios:
            for name, tree in trees.items():
                got = time_tree(tree, scenario, steps)
                log(f"round {r + 1}/{rounds} {scenario:8s} {name:9s} step {got['step_s'] * 1e6:7.1f} us")
                old = best[name].get(scenario)
                if old is None or got["step_s"] - got["physics_s"] < old["step_s"] - old["physics_s"]:
                    best[name][scenario] = got
    return best


def table(best: dict[str, dict[str, dict[str, float]]], labels: dict[str, str]) -> list[str]:
    """Markdown rows: per scene and tree, step, physics and overhead per step; the overhead ratio."""
    rows = []
    names = list(best)
    for scenario in best[names[0]]:
        for name in names:
            r = best[name][scenario]
            rows.append(
                (
                    scenario,
                    labels[name],
                    f"{r['step_s'] * 1e6:.1f}",
                    f"{r['physics_s'] * 1e6:.1f}",
                    f"{(r['step_s'] - r['physics_s']) * 1e6:.1f}",
                    f"{(r['step_cpu_s'] - r['physics_cpu_s']) * 1e6:.1f}",
                    f"{1.0 / r['step_s']:,.0f}",
                )
            )
        if len(names) == 2:
            a, b = (best[n][scenario] for n in names)
            ratio = (a["step_s"] - a["physics_s"]) / (b["step_s"] - b["physics_s"])
            rows.append(
                (
                    scenario,
                    f"overhead {labels[names[0]]} / {labels[names[1]]}",
                    "",
                    "",
                    f"{ratio:.2f}x",
                    "",
                    "",
                )
            )
    header = ("scene", "tree", "step, µs", "physics, µs", "overhead, µs", "overhead CPU, µs", "steps/s")
    return list(markdown_table(header, rows))


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: see the module docstring."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.envs.overhead", description=__doc__)
    p.add_argument(
        "--baseline", default="1a77890", help="commit to compare with (default: before the reshape)"
    )
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=3000)
    add_output_args(p, RESULTS, "this tree against itself in seconds")
    args = p.parse_args(argv)
    out = output_dir(args, RESULTS, "overhead")
    load_start = load_average()
    scenarios: tuple[str, ...]
    if args.quick:
        trees, labels = {"before": ROOT, "after": ROOT}, {"before": "this tree", "after": "this tree"}
        scenarios, rounds, steps = ("sphere",), 1, 50
    else:
        trees = {"before": baseline_tree(args.baseline), "after": ROOT}
        labels = {"before": f"before ({args.baseline})", "after": "after (this tree)"}
        scenarios, rounds, steps = SCENARIOS, args.rounds, args.steps
    best = run(trees, scenarios, rounds, steps)
    lines = [
        "# Single-env overhead: one step's wall time minus its physics",
        "",
        f"`{command_line('benchmarks.envs.overhead', list(argv or sys.argv[1:]))}` ({rounds} interleaved"
        f" rounds of {steps} steps per tree and scene, best round; one numba thread).",
        "",
        describe_machine(load_start) + ".",
        "",
        *table(best, labels),
        "",
    ]
    write_text(out / "envs_overhead.md", "\n".join(lines))
    write_text(out / "envs_overhead.json", json.dumps({"labels": labels, "best": best}, indent=2) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
