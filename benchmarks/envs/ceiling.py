"""The physics ceiling: the task's simulators alone at B envs, the rate no env built on them can beat."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from benchmarks.common import Trial
from cavity_env.envs import load_task
from cavity_env.physics import Control, Simulator, State


@dataclass(frozen=True)
class CeilingResult:
    """Rates from the best rounds."""

    num_envs: int
    """Batch size B of the timed advances."""
    env_substeps_per_s: float
    """Control-step physics: env-substeps per second."""
    settle_substeps_per_s: float
    """Goal settling (its own precision): env-substeps per second."""
    env_steps_per_s: float
    """env-steps per second with the reset's settling spread over the episode."""
    settle_share: float
    """Settling's share of the physics time of an env-step."""


class Ceiling:
    """The batched simulators of a task at B = n (random small forces, or the tools pressed to sampled
    goal configurations): control steps in the model's dtype, goal settling in ``[goal] settle_dtype``,
    each timed on its own; one env-step costs its substeps plus
    ``settle_steps / max_steps`` settle steps. :attr:`trials` run once per round beside the envs.
    """

    CALLS = 3
    """Advances per timed run (one control period each)."""

    def __init__(self, scenario: str, n: int = 64) -> None:
        task = load_task(scenario)
        self.n = n
        self.substeps = task.scene.simulation.substeps
        self.settle_steps = task.settle_steps
        self.max_steps = task.scene.episode.max_steps
        if task.model.n_tools:  # the tools pressed to their goal configurations: contact in every stage
            rngs = [np.random.default_rng(b) for b in range(n)]
            control = Control(tool_position=task.sample_episodes(rngs).goal_position)
        else:
            control = Control(f_ext=np.random.default_rng(0).normal(0.0, 1e-3, (n, task.model.n_vertices, 3)))
        self.trials = (self._trial(task.simulator, control), self._trial(task.settle_simulator, control))

    def _trial(self, sim: Simulator, control: Control) -> Trial:
        state: State = sim.model.state(self.n)

        def run() -> None:
            for _ in range(self.CALLS):
                sim.advance(state, control, substeps=self.substeps)

        run()  # compile or load from the cache
        return Trial(run, units=self.CALLS * self.n * self.substeps)

    def result(self) -> CeilingResult:
        """Rates from the best round of each trial."""
        control, settle = (t.timing.best_s for t in self.trials)
        per_env_step = control * self.substeps + settle * self.settle_steps / self.max_steps
        return CeilingResult(
            num_envs=self.n,
            env_substeps_per_s=1.0 / control,
            settle_substeps_per_s=1.0 / settle,
            env_steps_per_s=1.0 / per_env_step,
            settle_share=settle * self.settle_steps / self.max_steps / per_env_step,
        )
