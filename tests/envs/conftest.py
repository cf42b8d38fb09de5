"""Shared helpers for the env tests: the shipped scenarios and a cheap way to build envs."""

from __future__ import annotations

from typing import Any

import numpy as np

from cavity_env.envs import CavityReachEnv

SCENARIOS = ("sphere", "stomach", "colon", "balloon")
"""Every scenario the env ships with; each test that loops over scenes covers all of them."""


def make(scenario: str = "sphere", **kwargs: Any) -> CavityReachEnv:
    """The raw env (no wrappers)."""
    return CavityReachEnv(scenario, **kwargs)


def rollout(env: CavityReachEnv, seed: int, actions: np.ndarray) -> list[Any]:
    """Everything observable along a seeded episode driven by ``actions`` (T, A)."""
    obs, info = env.reset(seed=seed)
    out: list[Any] = [obs, info, env.batch.sites.copy()]
    for a in actions:
        out.append(env.step(a))
    return out
