"""The configurations under test: B envs behind one interface, whatever the implementation."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import cavity_env  # noqa: F401  (registers the ids)
from cavity_env.envs import load_task
from cavity_env.envs.task import KIND_ENVS
from cavity_env.scene import load_scene


def env_id(scenario: str) -> str:
    """The env that runs ``scenario``: ``CavityReach-v0``, or ``CavityToolReach-v0`` for a tool scene."""
    return KIND_ENVS[load_scene(scenario).kind]


@dataclass(frozen=True)
class SceneInfo:
    """What the benchmark needs to know of a scenario's episodes."""

    name: str
    n_vertices: int
    max_steps: int
    """Control steps per episode."""
    action_dim: int
    substeps: int
    """Physics steps per control step."""
    settle_steps: int
    """Physics steps that settle a reset's goal."""
    integrator: str
    dtype: str
    """Precision of the physics."""
    settle_dtype: str
    """Precision of goal settling."""
    contact: bool = False
    """Whether the model has tools or planes."""

    @classmethod
    def load(cls, scenario: str) -> SceneInfo:
        """The figures of a shipped scenario (through the task, as the env builds it)."""
        task = load_task(scenario)
        scene = task.scene
        return cls(
            name=scenario,
            n_vertices=task.model.n_vertices,
            max_steps=scene.episode.max_steps,
            action_dim=task.action_dim,
            substeps=scene.simulation.substeps,
            settle_steps=task.settle_steps,
            integrator=scene.simulation.integrator,
            dtype=task.model.dtype,
            settle_dtype=task.settle_model.dtype,
            contact=task.model.has_contact,
        )


@dataclass
class Runner:
    """A vector of B envs behind one interface."""

    reset: Callable[[], Any]
    """Start every env's episode (seeded)."""
    step: Callable[[np.ndarray], Any]
    """Step all envs with actions (B, A), resetting ended ones."""
    close: Callable[[], Any]
    """Release the envs."""
    pids: tuple[int, ...] = ()
    """Worker processes, if any (their memory is measured by RSS)."""


class EnvFactory:
    """A picklable env constructor (SubprocVecEnv sends it to its workers)."""

    def __init__(self, scenario: str) -> None:
        self.scenario = scenario

    def __call__(self) -> gym.Env[Any, Any]:
        return gym.make(env_id(self.scenario), scenario=self.scenario)


def single(scenario: str, n: int) -> Runner:
    """One Gymnasium env in a plain loop (``n`` = 1), reset when its episode ends."""
    env = EnvFactory(scenario)()

    def step(actions: np.ndarray) -> None:
        _, _, terminated, truncated, _ = env.step(actions[0])
        if terminated or truncated:
            env.reset()

    return Runner(lambda: env.reset(seed=0), step, env.close)


def _sb3(vec: Any, pids: tuple[int, ...] = ()) -> Runner:
    def reset() -> None:
        vec.seed(0)
        vec.reset()

    return Runner(reset, vec.step, vec.close, pids)


def dummy(scenario: str, n: int) -> Runner:
    """SB3 DummyVecEnv of ``n`` single envs."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    return _sb3(DummyVecEnv([EnvFactory(scenario) for _ in range(n)]))


def subproc(scenario: str, n: int) -> Runner:
    """SB3 SubprocVecEnv of ``n`` single envs, one worker process each."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = SubprocVecEnv([EnvFactory(scenario) for _ in range(n)])
    return _sb3(vec, tuple(int(p.pid) for p in vec.processes))


def native(scenario: str, n: int, **overrides: Any) -> Runner:
    """The native vector env of ``n`` envs (scene ``overrides`` as ``gym.make_vec`` keywords)."""
    vec = gym.make_vec(
        env_id(scenario), num_envs=n, vectorization_mode="vector_entry_point", scenario=scenario, **overrides
    )
    return Runner(lambda: vec.reset(seed=0), vec.step, vec.close)


def native_sb3(scenario: str, n: int) -> Runner:
    """The native vector env through the SB3 adapter that training uses."""
    from agents.sb3_vec import make_sb3_vec_env

    return _sb3(make_sb3_vec_env(scenario, num_envs=n, seed=0, monitor=False))


BUILDERS: dict[str, Callable[[str, int], Runner]] = {
    "single": single,
    "dummy": dummy,
    "subproc": subproc,
    "native": native,
    "native+sb3": native_sb3,
    "native-fast": lambda scenario, n: native(scenario, n, **{"simulation.preset": "fast"}),
    "native-f32": lambda scenario, n: native(scenario, n, **{"simulation.dtype": "float32"}),
}
"""Configuration name -> ``build(scenario, B)``."""
