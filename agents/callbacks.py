"""Training callbacks: periodic evaluation on the fixed validation seeds, and the learning curve.

:class:`FixedSeedEval` plays the role of SB3's ``EvalCallback`` (logs ``eval/*`` to tensorboard,
keeps the best model with its normaliser), but every evaluation replays the same episodes
(:func:`agents.evaluate.eval_seeds`) through the same loop as ``python -m agents.evaluate``, so
points of the learning curve differ only by the policy. Each evaluation appends one row to
``eval_curve.csv`` in the run folder.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from agents.curves import CURVE_FIELDS
from agents.evaluate import VALIDATION_SEED, aggregate, eval_seeds, run_episodes
from agents.policies import PPOPolicy


class FixedSeedEval(BaseCallback):
    """Evaluate the current policy every ``eval_freq`` env steps on fixed seeds; log, save the best."""

    def __init__(
        self,
        eval_env: gym.Env[Any, Any],
        run_dir: Path,
        scenario: str,
        eval_freq: int,
        episodes: int,
        seed: int = VALIDATION_SEED,
        start_episodes: int = 0,
        start_wall_s: float = 0.0,
    ) -> None:
        super().__init__(verbose=0)
        self.eval_env = eval_env
        self.run_dir = run_dir
        self.scenario = scenario
        self.eval_freq = eval_freq
        self.seeds = eval_seeds(episodes, seed)
        self.seed = seed
        self.episodes_done = start_episodes
        """Training episodes finished so far (all envs)."""
        self.next_eval = 0
        self.best_success = -1.0
        self.best_error = np.inf
        self.eval_wall_s = 0.0
        """Wall-clock time spent evaluating (subtracted from the training time in the curve)."""
        self.start_wall_s = start_wall_s
        """Training wall-clock time before this run (a resumed run continues its curve's clock)."""
        self.start = time.perf_counter()
        self.rows: list[dict[str, Any]] = []
        self.last: dict[str, Any] | None = None

    @property
    def curve_path(self) -> Path:
        """The learning-curve CSV."""
        return self.run_dir / "eval_curve.csv"

    def _on_training_start(self) -> None:
        self.start = time.perf_counter() - self.start_wall_s
        fresh = not self.curve_path.exists()
        if fresh:
            with open(self.curve_path, "w", newline="") as f:
                csv.writer(f).writerow(CURVE_FIELDS)
        if self.eval_freq > 0 and fresh:
            self.evaluate_now()  # the untrained policy: the curve's first point
        self.next_eval = self.num_timesteps + self.eval_freq

    def _on_step(self) -> bool:
        self.episodes_done += int(np.sum(self.locals.get("dones", 0)))
        if 0 < self.eval_freq and self.next_eval <= self.num_timesteps:
            self.evaluate_now()
            while self.next_eval <= self.num_timesteps:
                self.next_eval += self.eval_freq
        return True

    def _normalizer(self) -> VecNormalize | None:
        env = self.model.get_env()
        while env is not None:
            if isinstance(env, VecNormalize):
                return env
            env = getattr(env, "venv", None)
        return None

    def final(self) -> dict[str, Any]:
        """The evaluation of the policy as it is now (reusing the last one if it was at this step)."""
        if self.rows and self.rows[-1]["timesteps"] == self.num_timesteps and self.last is not None:
            return self.last
        return self.evaluate_now()

    def evaluate_now(self) -> dict[str, Any]:
        """Run the fixed-seed evaluation of the current policy; log it, append it to the curve."""
        began = time.perf_counter()
        space = self.eval_env.observation_space
        assert isinstance(space, gym.spaces.Dict)
        policy = PPOPolicy(self.model, self._normalizer(), space)
        summary = aggregate(
            run_episodes(self.eval_env, policy, self.seeds), self.scenario, "ppo", self.seed, 0.0
        )
        took = time.perf_counter() - began
        self.eval_wall_s += took
        for key in ("success_rate", "goal_error_mm", "effort"):
            self.logger.record(f"eval/{key}", summary[key])
        self.logger.dump(self.num_timesteps)
        row = {
            "timesteps": self.num_timesteps,
            "episodes": self.episodes_done,
            "wall_s": round(time.perf_counter() - self.start - self.eval_wall_s, 3),
            "success_rate": summary["success_rate"],
            "goal_error_mm": summary["goal_error_mm"],
            "effort": summary["effort"],
            "steps_to_success": summary["steps_to_success"],
            "eval_wall_s": round(took, 3),
        }
        self.rows.append(row)
        self.last = summary
        with open(self.curve_path, "a", newline="") as f:
            csv.writer(f).writerow([row[k] for k in CURVE_FIELDS])
        better = (summary["success_rate"], -summary["goal_error_mm"]) > (self.best_success, -self.best_error)
        if better:
            self.best_success, self.best_error = summary["success_rate"], summary["goal_error_mm"]
            self.model.save(self.run_dir / "best_model.zip")
            norm = self._normalizer()
            if norm is not None:
                norm.save(str(self.run_dir / "best_vecnormalize.pkl"))
        return summary
