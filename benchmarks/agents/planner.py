"""The gradient planners against the experts: the sphere's reach task and the sphere tool task.

    python -m benchmarks.agents.planner           # 10 episodes each; writes benchmarks/results/planner.md
    python -m benchmarks.agents.planner --quick   # seconds: 2 + 1 episodes, short goal settling

``CavityReach-v0`` (sphere): for each seeded episode both planners plan from the first observation (the
expert of :mod:`agents.expert`: finite-difference linearisation, bounded least squares and shooting, on
the numba kernel; :class:`agents.gradient_planner.GradientPlanner`: L-BFGS-B on the autograd gradient of
the settled marker error, on the torch backend in float64, CPU), then the env holds the planned action
for the whole episode and reports success and the final RMS marker error.

``CavityToolReach-v0`` (sphere_tool): the scripted expert of :mod:`agents.tool_expert` (feedback
pushing along the site's normal, every step) against
:class:`agents.gradient_planner.ToolGradientPlanner` (the held tip planned once by L-BFGS-B on the
autograd gradient of the goal recipe's settling through the torch backend's contact, then driven to
at up to the tool's top speed and held), and that planner's first guess alone (the tip pressed as deep
as the goal displaces the site, no gradient step). The env's hidden goal configuration is poisoned
with NaN in every episode: what acts sees only the observation and the scene.

Wall time is per episode, measured in this one run, on the same machine: planning, and for the tool
task all the policy's decisions of the episode.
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

Outcome = tuple[bool, float, float, float]
"""(success, final RMS marker error in m, predicted error in m (NaN: none), wall s) of one episode."""

HEADER = ["planner", "success", "median error (mm)", "worst error (mm)", "predicted (mm)", "wall (s)"]


def criterion(task: Any) -> str:
    """The env's success criterion of ``task``'s scene, in words."""
    goal = task.scene.goal
    text = f"RMS marker error below {goal.success_threshold_m * 1e3:g} mm"
    if goal.success_fraction > 0.0:
        text += f" and at most {goal.success_fraction:g} x the goal's RMS marker displacement"
    if goal.min_goal_m > 0.0:
        text += f"; goals smaller than {goal.min_goal_m * 1e3:g} mm drawn again"
    return text


def rows_of(results: dict[str, list[Outcome]]) -> list[list[str]]:
    """One table row per planner: successes, median and worst final error, median predicted, wall."""
    rows = []
    for name, res in results.items():
        errors = [r[1] for r in res]
        predicted = [r[2] for r in res if np.isfinite(r[2])]
        rows.append(
            [
                name,
                f"{sum(r[0] for r in res)}/{len(res)}",
                fmt_g(statistics.median(errors) * 1e3),
                fmt_g(max(errors) * 1e3),
                fmt_g(statistics.median(predicted) * 1e3) if predicted else "-",
                fmt_g(statistics.median(r[3] for r in res)),
            ]
        )
    return rows


def sphere_section(episodes: int, quick: bool) -> list[str]:
    """The reach task on the sphere: the least-squares expert and the gradient planner."""
    import gymnasium as gym

    from agents.expert import Expert
    from agents.gradient_planner import GradientPlanner

    overrides = {"goal.settle_time_s": 0.05} if quick else {}
    env = gym.make("CavityReach-v0", overrides=overrides)  # with its time limit
    task = env.unwrapped.task  # type: ignore[attr-defined]
    planners: dict[str, Expert | GradientPlanner] = {
        "expert (least squares)": Expert(task),
        "gradient (L-BFGS-B, torch)": GradientPlanner(task),
    }
    results: dict[str, list[Outcome]] = {name: [] for name in planners}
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
            log(
                f"  sphere seed {seed} {name}: error {float(info['goal_error_m']) * 1e3:.3f} mm, {wall:.2f} s"
            )
    settle = task.scene.goal.settle_time_s
    return [
        "## CavityReach-v0 (sphere): gradient planner against the least-squares expert",
        "",
        f"{episodes} seeded episodes (seeds 0-{episodes - 1}), goals settled for {settle:g} s; each planner"
        " plans once from the first observation and the env holds its action for the episode. Success: the"
        f" env's own ({criterion(task)}), at the episode's end. Errors are the env's final RMS marker error;"
        " predicted is the planner's own settled error; wall is planning time per episode.",
        "",
        *markdown_section("Results: sphere", HEADER, rows_of(results)),
    ]


class FirstGuess:
    """The tool planner's first guess, driven to and held without a gradient step (the ablation)."""

    def __init__(self, planner: Any) -> None:
        self.planner = planner
        self.tips: Any = None

    def reset(self, obs: dict[str, np.ndarray], seed: int = 0) -> None:
        """Decode the sites and take the first guess."""
        from agents.tool_expert import decode_tool_sites

        sites = decode_tool_sites(self.planner.task, obs["observation"])
        self.tips = self.planner.first_guess(sites, obs["desired_goal"])

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Drive to the first guess."""
        from agents.gradient_planner import drive_to

        return drive_to(self.planner.task, obs["observation"], self.tips)


def tool_section(episodes: int, quick: bool) -> list[str]:
    """The tool task on sphere_tool: the scripted expert, the gradient planner and its first guess."""
    import gymnasium as gym

    from agents.gradient_planner import ToolGradientPlanner
    from agents.tool_expert import ToolExpert
    from cavity_env.envs import load_task

    overrides: dict[str, Any] = {"goal.settle_time_s": 0.04, "episode.max_steps": 25} if quick else {}
    env = gym.make("CavityToolReach-v0", scenario="sphere_tool", overrides=overrides)  # with its time limit
    # The agents' own copy of the physics, built from the scene alone (the env's state stays hidden).
    task = load_task(env.unwrapped.task.scene)  # type: ignore[attr-defined]
    planner = ToolGradientPlanner(task)
    policies: dict[str, Any] = {
        "scripted expert (feedback)": ToolExpert(task),
        "gradient (L-BFGS-B, torch contact)": planner,
        "first guess only (no gradient)": FirstGuess(planner),
    }
    results: dict[str, list[Outcome]] = {name: [] for name in policies}
    for seed in range(episodes):
        for name, policy in policies.items():
            obs, _ = env.reset(seed=seed)
            # The hidden goal configuration is poisoned: a policy that read it would show NaN.
            env.unwrapped.batch.goal_position[:] = np.nan  # type: ignore[attr-defined]
            t0 = time.perf_counter()
            policy.reset(obs, seed)
            wall = time.perf_counter() - t0
            truncated = terminated = False
            info: dict[str, Any] = {}
            while not (terminated or truncated):
                t0 = time.perf_counter()
                action = policy.act(obs)
                wall += time.perf_counter() - t0
                obs, _, terminated, truncated, info = env.step(action)
            predicted = (
                planner.plan_.predicted_error_m if policy is planner and planner.plan_ else float("nan")
            )
            results[name].append((bool(info["is_success"]), float(info["goal_error_m"]), predicted, wall))
            log(f"  tool seed {seed} {name}: error {float(info['goal_error_m']) * 1e3:.4f} mm, {wall:.2f} s")
    goal = task.scene.goal
    return [
        "## CavityToolReach-v0 (sphere_tool): gradient planner against the scripted expert",
        "",
        f"{episodes} seeded episodes (seeds 0-{episodes - 1}), goals settled for {goal.settle_time_s:g} s"
        f" ({task.settle_steps} RK4 steps, the tool slid in over the first half), episodes of"
        f" {task.scene.episode.max_steps} steps; the env's hidden goal tip positions are NaN. The expert"
        " pushes by feedback every step; the gradient planner plans the held tip once from the first"
        f" observation (at most {planner.max_evaluations} settlings, forward and backward, stopping below"
        f" {planner.tolerance_fraction:g} x the goal's success bound) and drives the tool there. Success: the"
        f" env's own ({criterion(task)}), at the episode's end. Predicted is the planner's own settled error;"
        " wall is the policy's time per episode (planning and every action).",
        "",
        *markdown_section("Results: sphere_tool", HEADER, rows_of(results)),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Plan, roll out, print the tables and write ``planner.md``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.agents.planner", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "2 sphere and 1 tool episodes, short goal settling (seconds)")
    parser.add_argument("--episodes", type=int, default=10, help="seeded episodes per task (default 10)")
    args = parser.parse_args(argv)
    import torch

    import cavity_env  # noqa: F401  (registers the ids)

    torch.set_num_threads(1)  # measured faster on this project's loaded 2-core machines
    load_start = load_average()
    out = output_dir(args, RESULTS, "planner")
    sphere = sphere_section(2 if args.quick else args.episodes, args.quick)
    tool = tool_section(1 if args.quick else args.episodes, args.quick)
    lines = [
        "# Gradient planners against the experts: CavityReach-v0 (sphere), CavityToolReach-v0 (sphere_tool)",
        "",
        f"Command: `{command_line('benchmarks.agents.planner', argv)}`  ",
        f"Machine: {describe_machine(load_start)}; torch {torch.__version__}, 1 CPU thread.",
        "",
        *sphere,
        *tool,
    ]
    text = "\n".join(lines)
    print(text)
    write_text(out / "planner.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
