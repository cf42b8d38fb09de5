"""Evaluate a policy on a fixed set of episodes: ``python -m agents.evaluate``.

Episode ``i`` of an evaluation resets the env with seed ``seed + i``. Two disjoint seed sets, both far
from the small training seeds: the periodic evaluations during training (the learning curve, the best
model, any tuning) use the validation seeds from :data:`VALIDATION_SEED`; this command and the report
default to the test seeds from :data:`TEST_SEED`, which nothing is tuned on. Every policy and every
training seed meets the same probe sites and goals within a set.

Per episode: success (the goal is reached at the episode's last step), the final RMS goal error,
the mean effort (``info["action_effort"]``, mean over probes of ``(|F| / max_force_n)^2``), the
first step at which the goal was reached, the return; for a trained run also its episodes to
success (training episodes until its periodic evaluation first reached 80 %). With ``--json`` the
last stdout line is one JSON object (:data:`JSON_KEYS`; other tools read it, so its keys only
ever grow)::

    python -m agents.evaluate --scenario sphere --policy expert --episodes 50 --json

Bad input (an unknown scene or policy, a missing model, an episode count or seed out of range, an
output path that is a folder) is one line on stderr and exit status 2, found before any episode runs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.config import ConfigError, load_resolved
from agents.curves import episodes_to_success, read_curve
from agents.envs import make_env
from agents.policies import REFERENCE_POLICIES, Policy, make_policy, resolve_run, sac_scenario
from cavity_env.cli import USER_ERRORS, ArgumentParser, report_error
from cavity_env.scene import DEFAULT_SCENARIO, load_scene

PROG = "python -m agents.evaluate"
MAX_EPISODES = 1_000_000
"""Most episodes of one evaluation."""

VALIDATION_SEED = 1_000_000
"""First validation seed (periodic evaluations during training, tuning); episode ``i`` uses
``VALIDATION_SEED + i``."""

TEST_SEED = VALIDATION_SEED + MAX_EPISODES
"""First test seed (the reported tables); disjoint from the validation seeds for any episode count
up to :data:`MAX_EPISODES`."""

EVAL_SEED = TEST_SEED
"""Default first seed of ``python -m agents.evaluate``: the test set."""

JSON_KEYS = (
    "scenario",
    "policy",
    "episodes",
    "seed",
    "success_rate",
    "success_rate_ci95",
    "goal_error_mm",
    "goal_error_mm_ci95",
    "effort",
    "reached_rate",
    "steps_to_success",
    "return",
    "unstable_rate",
    "wall_s",
    "episodes_to_success",
)
"""Keys of the ``--json`` object, in order; ``*_ci95`` are half-widths over the episodes."""


@dataclass(frozen=True)
class Episode:
    """Outcome of one evaluation episode."""

    seed: int
    """Reset seed."""
    success: bool
    """Goal reached at the last step."""
    goal_error_m: float
    """RMS marker error at the last step, m."""
    effort: float
    """Mean over steps of ``info["action_effort"]`` (unitless, 0..1 per probe)."""
    first_success_step: int
    """First step (1-based) at which the goal was reached; 0 if never."""
    steps: int
    """Steps taken."""
    episode_return: float
    """Undiscounted sum of rewards."""
    unstable: bool
    """The episode ended by divergence."""


def eval_seeds(episodes: int, seed: int = EVAL_SEED) -> list[int]:
    """The fixed reset seeds of an evaluation of ``episodes`` episodes."""
    return [seed + i for i in range(episodes)]


def run_episode(env: gym.Env[Any, Any], policy: Policy, seed: int) -> Episode:
    """One episode from ``env.reset(seed=seed)`` to termination or truncation."""
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, seed)
    efforts: list[float] = []
    first, steps, total = 0, 0, 0.0
    info: dict[str, Any] = {}
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        steps += 1
        total += float(reward)
        efforts.append(float(info["action_effort"]))
        if info["is_success"] and not first:
            first = steps
        done = terminated or truncated
    return Episode(
        seed=seed,
        success=bool(info["is_success"]),
        goal_error_m=float(info["goal_error_m"]),
        effort=float(np.mean(efforts)),
        first_success_step=first,
        steps=steps,
        episode_return=total,
        unstable=bool(info["unstable"]),
    )


def run_episodes(env: gym.Env[Any, Any], policy: Policy, seeds: list[int]) -> list[Episode]:
    """Episodes on each of ``seeds``, in order."""
    return [run_episode(env, policy, s) for s in seeds]


def ci95(values: Any) -> float:
    """Half-width of a normal-approximation 95 % interval of the mean (0 for fewer than 2 values)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size < 2:
        return 0.0
    return float(1.96 * v.std(ddof=1) / math.sqrt(v.size))


def aggregate(
    episodes: list[Episode],
    scenario: str,
    policy: str,
    seed: int,
    wall_s: float,
    episodes_to_success: float | None = None,
) -> dict[str, Any]:
    """The episodes aggregated (:data:`JSON_KEYS`): rates 0..1, errors in mm, means over episodes."""
    success = np.array([e.success for e in episodes], dtype=np.float64)
    error_mm = np.array([e.goal_error_m for e in episodes]) * 1e3
    first = np.array([e.first_success_step for e in episodes])
    reached = first > 0
    out = {
        "scenario": scenario,
        "policy": policy,
        "episodes": len(episodes),
        "seed": seed,
        "success_rate": float(success.mean()),
        "success_rate_ci95": ci95(success),
        "goal_error_mm": float(error_mm.mean()),
        "goal_error_mm_ci95": ci95(error_mm),
        "effort": float(np.mean([e.effort for e in episodes])),
        "reached_rate": float(reached.mean()),
        # Mean first step at which the goal was reached, over the episodes that reached it (None if none).
        "steps_to_success": float(first[reached].mean()) if reached.any() else None,
        "return": float(np.mean([e.episode_return for e in episodes])),
        "unstable_rate": float(np.mean([e.unstable for e in episodes])),
        "wall_s": round(wall_s, 3),
        # Of a trained run: training episodes until its periodic evaluation first reached 80 % (None
        # for the references, for a run that never got there, or a model without its run folder).
        "episodes_to_success": episodes_to_success,
    }
    assert tuple(out) == JSON_KEYS
    return out


def evaluate(
    policy_spec: str,
    scenario: str = DEFAULT_SCENARIO,
    episodes: int = 50,
    seed: int = EVAL_SEED,
    *,
    overrides: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], list[Episode]]:
    """Evaluate ``ppo:PATH`` / ``random`` / ``zero`` / ``expert`` on ``scenario`` (with scene
    ``overrides``): (summary, episodes)."""
    env = make_env(scenario, overrides=overrides)
    try:
        policy = make_policy(policy_spec, env)
        start = time.perf_counter()
        results = run_episodes(env, policy, eval_seeds(episodes, seed))
        wall = time.perf_counter() - start
    finally:
        env.close()
    return aggregate(results, scenario, policy_spec, seed, wall, training_episodes(policy_spec)), results


def training_episodes(policy_spec: str) -> float | None:
    """Episodes to success of a ``ppo:PATH`` run, from the ``eval_curve.csv`` beside its config."""
    if policy_spec.startswith("sac:"):  # a SAC + HER run folder holds its curve beside the model
        curve: Path | None = (
            resolve_run(policy_spec.removeprefix("sac:"), "sac").model.parent / "eval_curve.csv"
        )
    elif policy_spec.startswith("ppo:"):
        config = resolve_run(policy_spec.removeprefix("ppo:")).config
        curve = None if config is None else config.parent / "eval_curve.csv"
    else:
        return None
    if curve is None or not curve.exists():
        return None
    return episodes_to_success(read_curve(curve))


def check_arguments(policy_spec: str, scenario: str, episodes: int, seed: int) -> None:
    """Refuse what would fail (or mislead) only once episodes run: raises ConfigError or SceneError."""
    if not 1 <= episodes <= MAX_EPISODES:
        raise ConfigError(f"--episodes {episodes}: out of range; allowed: 1..{MAX_EPISODES}")
    if seed < 0:
        raise ConfigError(f"--seed {seed}: out of range; allowed: >= 0 (episode i resets with seed + i)")
    scene = load_scene(scenario)  # an unknown or invalid scene, named
    if policy_spec.startswith("ppo:"):
        path = policy_spec.removeprefix("ppo:")
        try:
            files = resolve_run(path)
        except FileNotFoundError as err:
            raise ConfigError(f"--policy {policy_spec}: {err}") from None
        trained = None if files.config is None else load_resolved(files.config).scenario_name
        if trained is not None and trained != scene.name:
            raise ConfigError(f"--policy {policy_spec}: trained on scenario {trained!r}, not {scene.name!r}")
    elif policy_spec.startswith("sac:"):
        try:
            trained = sac_scenario(policy_spec.removeprefix("sac:"))
        except FileNotFoundError as err:
            raise ConfigError(f"--policy {policy_spec}: {err}") from None
        if trained is not None and trained != scene.name:
            raise ConfigError(f"--policy {policy_spec}: trained on scenario {trained!r}, not {scene.name!r}")
    elif policy_spec not in REFERENCE_POLICIES:
        raise ConfigError(
            f"--policy {policy_spec!r}: expected ppo:PATH, sac:PATH or one of {list(REFERENCE_POLICIES)}"
        )


def _check_output(path: str | None) -> None:
    """Refuse an ``--episodes-out`` that is a folder or lies in no folder, before the episodes run."""
    if path is None:
        return
    out = Path(path)
    if out.is_dir():
        raise ConfigError(f"--episodes-out {path!r}: a folder, not a file")
    if not out.parent.is_dir():
        raise ConfigError(f"--episodes-out {path!r}: the folder {str(out.parent)!r} does not exist")


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="scene name (default: %(default)s)")
    p.add_argument(
        "--policy",
        required=True,
        help="ppo:PATH or sac:PATH (run folder or model .zip), random, zero or expert",
    )
    p.add_argument("--episodes", type=int, default=50, help="episodes (default: %(default)s)")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help="first evaluation seed (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print one JSON summary as the last stdout line")
    p.add_argument("--episodes-out", help="also write every episode's outcome to this JSON file")
    return p


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        check_arguments(args.policy, args.scenario, args.episodes, args.seed)
        _check_output(args.episodes_out)
        summary, results = evaluate(args.policy, args.scenario, args.episodes, args.seed)
    except USER_ERRORS as err:  # bad input; a bug keeps its traceback
        return report_error(PROG, err)
    if args.episodes_out:
        with open(args.episodes_out, "w") as f:
            json.dump([asdict(e) for e in results], f, indent=1)
    if args.json:
        print(json.dumps(summary))
    else:
        steps = summary["steps_to_success"]
        print(
            f"{summary['scenario']} {summary['policy']}: success {summary['success_rate']:.0%}"
            f" ± {summary['success_rate_ci95']:.0%}, final goal error {summary['goal_error_mm']:.3f}"
            f" ± {summary['goal_error_mm_ci95']:.3f} mm, effort {summary['effort']:.3f}, steps to success"
            f" {'-' if steps is None else f'{steps:.1f}'} ({summary['episodes']} episodes,"
            f" {summary['wall_s']:.1f} s)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
