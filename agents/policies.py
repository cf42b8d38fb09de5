"""Policies with one interface: trained PPO and the references (random, zero, the model-based experts).

``expert`` is :class:`ExpertPolicy` on a reach scene and :class:`agents.tool_expert.ToolExpert` on a
tool scene.

A policy sees what an agent sees: ``reset(obs, seed)`` at the start of an episode, then
``act(obs)`` for every step, with the env's Dict observation. :func:`make_policy` builds one from a
command-line spec: ``ppo:PATH``, ``sac:PATH`` (SAC + HER, :mod:`agents.sac_her`), ``random``, ``zero``
or ``expert``.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from agents.expert import Expert, Plan
from agents.tool_expert import ToolExpert
from cavity_env.envs.loading import load_task
from cavity_env.envs.task import Task
from cavity_env.envs.tools import ToolTask

REFERENCE_POLICIES = ("random", "zero", "expert")

SAC_SETTINGS = "sac_her.json"
"""The settings file of a SAC + HER run folder (written by :mod:`agents.sac_her`; its ``scenario``)."""


class Policy(Protocol):
    """What the evaluation loop drives."""

    name: str

    def reset(self, obs: dict[str, np.ndarray], seed: int) -> None:
        """Start an episode (``seed`` is the episode's evaluation seed)."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The action (K * P,) float32 for the current observation."""


class RandomPolicy:
    """Uniform actions in the box, seeded per episode so an evaluation is reproducible."""

    name = "random"

    def __init__(self, action_space: gym.spaces.Box) -> None:
        self.space = action_space
        self.rng = np.random.default_rng(0)

    def reset(self, obs: dict[str, np.ndarray], seed: int) -> None:
        """Reseed from the episode's seed."""
        self.rng = np.random.default_rng(seed)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """A uniform sample of the action box."""
        low, high = self.space.low, self.space.high
        return self.rng.uniform(low, high).astype(np.float32)


class ZeroPolicy:
    """No force at all: the goal error is then the goal's own size."""

    name = "zero"

    def __init__(self, action_space: gym.spaces.Box) -> None:
        self.shape = action_space.shape

    def reset(self, obs: dict[str, np.ndarray], seed: int) -> None:
        """Nothing to reset."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Zeros (no push, no pull, no tangential force)."""
        return np.zeros(self.shape, dtype=np.float32)


class ExpertPolicy:
    """Holds the :class:`~agents.expert.Expert`'s planned action (planned from the first observation)."""

    name = "expert"

    def __init__(self, task: Task, **options: Any) -> None:
        self.expert = Expert(task, **options)
        self.plan: Plan | None = None

    def reset(self, obs: dict[str, np.ndarray], seed: int) -> None:
        """Plan for the episode's probe sites and goal."""
        self.plan = self.expert.plan(obs["observation"], obs["desired_goal"])

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The planned action."""
        if self.plan is None:
            raise RuntimeError("ExpertPolicy.act before reset")
        return self.plan.action.astype(np.float32)


class PPOPolicy:
    """A PPO model acting deterministically (the Gaussian's mean), with its observation normaliser."""

    name = "ppo"

    def __init__(self, model: Any, normalizer: Any | None, dict_space: gym.spaces.Dict) -> None:
        self.model = model
        self.normalizer = normalizer
        """A ``VecNormalize`` (only its observation statistics are used), or None."""
        self.dict_space = dict_space
        self.flat = isinstance(model.observation_space, gym.spaces.Box)
        """The model was trained on flattened observations (``MlpPolicy``)."""

    def reset(self, obs: dict[str, np.ndarray], seed: int) -> None:
        """Nothing to reset (the MLP has no memory)."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The model's deterministic action on the (flattened, normalised) observation."""
        x: Any = gym.spaces.flatten(self.dict_space, obs) if self.flat else obs
        if self.normalizer is not None and self.normalizer.norm_obs:
            x = self.normalizer.normalize_obs(x)
        action, _ = self.model.predict(x, deterministic=True)
        return np.asarray(action, dtype=np.float32)


class SACPolicy(PPOPolicy):
    """A SAC model acting deterministically (the squashed Gaussian's mean), with its normaliser."""

    name = "sac"


@dataclass(frozen=True)
class RunFiles:
    """Where a saved PPO model's companions lie."""

    model: Path
    """The SB3 model archive (``.zip``)."""
    normalizer: Path | None
    """Its ``VecNormalize`` statistics (``.pkl``), if it was trained with them."""
    config: Path | None
    """The resolved training config (``config.toml``) of the run."""


def resolve_run(path: str | Path, kind: str = "ppo") -> RunFiles:
    """Model, normaliser and config of a run folder, or of one model archive inside it.

    A folder means its final ``model.zip``. Beside an archive, the normaliser follows SB3's
    naming: ``model.zip`` -> ``vecnormalize.pkl``, ``best_model.zip`` -> ``best_vecnormalize.pkl``,
    ``rl_model_<N>_steps.zip`` -> ``rl_model_vecnormalize_<N>_steps.pkl``. The config is the
    nearest ``config.toml`` at or above the archive's folder.
    """
    p = Path(path)
    model = p / "model.zip" if p.is_dir() else p
    if not model.exists():
        raise FileNotFoundError(f"{kind}:{path}: no model archive at {model}")
    stem = model.stem
    if stem.endswith("_steps") and "_model_" in stem:
        prefix, _, rest = stem.partition("_model_")
        norm_name = f"{prefix}_model_vecnormalize_{rest}.pkl"
    elif stem == "model":
        norm_name = "vecnormalize.pkl"
    else:
        norm_name = stem.removesuffix("model") + "vecnormalize.pkl"
    normalizer = model.parent / norm_name
    config = next(
        (d / "config.toml" for d in (model.parent, *model.parent.parents) if (d / "config.toml").exists()),
        None,
    )
    return RunFiles(model=model, normalizer=normalizer if normalizer.exists() else None, config=config)


def load_ppo(path: str | Path, dict_space: gym.spaces.Dict, scenario: str | None = None) -> PPOPolicy:
    """A saved PPO model (see :func:`resolve_run`) as a :class:`PPOPolicy` on the CPU.

    With ``scenario``, a run whose saved config trained on another scene is refused.
    """
    from stable_baselines3 import PPO

    from agents.config import load_resolved

    files = resolve_run(path)
    if scenario is not None and files.config is not None:
        trained = load_resolved(files.config).scenario_name
        if trained != scenario:
            raise ValueError(f"ppo:{path} was trained on scenario {trained!r}, not {scenario!r}")
    model = PPO.load(files.model, device="cpu")
    normalizer = None
    if files.normalizer is not None:
        with open(files.normalizer, "rb") as f:
            normalizer = pickle.load(f)  # VecNormalize pickles its statistics without the env
    return PPOPolicy(model, normalizer, dict_space)


def sac_scenario(path: str | Path) -> str | None:
    """The scene a ``sac:PATH`` run trained on (its folder's ``sac_her.json``), or None if unrecorded."""
    import json

    model = resolve_run(path, "sac").model
    settings = model.parent / SAC_SETTINGS
    return str(json.loads(settings.read_text())["scenario"]) if settings.exists() else None


def load_sac(path: str | Path, dict_space: gym.spaces.Dict, scenario: str | None = None) -> SACPolicy:
    """A saved SAC + HER model (a run folder of :mod:`agents.sac_her`, or a model archive in it, with the
    ``VecNormalize`` statistics beside it; see :func:`resolve_run`) as a :class:`SACPolicy` on the CPU.

    With ``scenario``, a run trained on another scene is refused.
    """
    from stable_baselines3 import SAC
    from stable_baselines3.common.buffers import DictReplayBuffer

    files = resolve_run(path, "sac")
    trained = sac_scenario(path)
    if scenario is not None and trained is not None and trained != scenario:
        raise ValueError(f"sac:{path} was trained on scenario {trained!r}, not {scenario!r}")
    # Acting needs no replay buffer; SB3 would otherwise want an env to rebuild the HerReplayBuffer.
    no_buffer = {"replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}, "buffer_size": 1}
    model = SAC.load(files.model, device="cpu", custom_objects=no_buffer)
    normalizer = None
    if files.normalizer is not None:
        with open(files.normalizer, "rb") as f:
            normalizer = pickle.load(f)  # VecNormalize pickles its statistics without the env
    return SACPolicy(model, normalizer, dict_space)


def make_policy(spec: str, env: gym.Env[Any, Any]) -> Policy:
    """A policy from ``ppo:PATH``, ``sac:PATH``, ``random``, ``zero`` or ``expert`` for this (unwrapped-able)
    env."""
    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    if spec.startswith("ppo:"):
        obs_space = env.observation_space
        assert isinstance(obs_space, gym.spaces.Dict)
        scene_name = env.unwrapped.task.scene.name  # type: ignore[attr-defined]
        return load_ppo(spec.removeprefix("ppo:"), obs_space, scene_name)
    if spec.startswith("sac:"):
        obs_space = env.observation_space
        assert isinstance(obs_space, gym.spaces.Dict)
        scene_name = env.unwrapped.task.scene.name  # type: ignore[attr-defined]
        return load_sac(spec.removeprefix("sac:"), obs_space, scene_name)
    if spec == "random":
        return RandomPolicy(space)
    if spec == "zero":
        return ZeroPolicy(space)
    if spec == "expert":
        # Its own copy of the physics, built from the scene alone (the env's state stays hidden).
        scene = env.unwrapped.task.scene  # type: ignore[attr-defined]
        task = load_task(scene)
        if isinstance(task, ToolTask):
            return ToolExpert(task)
        return ExpertPolicy(task)
    raise ValueError(f"policy {spec!r}: expected ppo:PATH, sac:PATH or one of {list(REFERENCE_POLICIES)}")
