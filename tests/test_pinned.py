"""Regression pins: seeded rollouts and the paper-reproduction figures, bit for bit.

A refactor must not change results. These tests pin (a) a digest of a seeded rollout of every RL
scene, through the single env and the native vector env, and (b) the press-release summaries against
the committed ``benchmarks/press_release/*_summary.json`` that the README's reproduction table quotes.

The digests are not physics checks (those live beside each layer); they say "nothing moved". A change
that is meant to change results (a new goal sampler, a different physics default) updates them in the
same commit and says so; run ``python tests/test_pinned.py`` to print the current digests.

The digests hold across CPUs: NumPy picks its SIMD kernels per CPU (AVX-512 or not), and some of them
round in another last bit (measured on an AVX-512 CPU against the same CPU with NumPy's AVX-512 kernels
turned off: ``np.exp``, ``np.log``, ``np.arctan2``, and the stomach's and the colon's rollout states,
whose float32 observations still agreed). So the float64 values (infos, rewards) enter the digest
rounded to :data:`DIGITS` significant digits, float32 observations as they are: a last-bit difference
crosses a rounding boundary with a probability of ~1e-6 per value.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import cavity_env  # noqa: F401  (registers the ids)
from cavity_env.experiments import run_press_release

ROOT = Path(__file__).resolve().parents[1]

SINGLE_DIGESTS = {
    "sphere": "0f27fc2d165ec511",
    "stomach": "57ce7df57058d2bb",
    "colon": "a6aa0191e88daf3b",
    "balloon": "ff9e61535db5655f",
}
"""sha256 prefix of 12 seeded single-env steps per RL scene (observations, infos, rewards, flags)."""

VECTOR_DIGESTS: dict[str, str] = {
    "sphere": "b712030da0de7f9a",
    "stomach": "1cbd2405a839d214",
}
"""sha256 prefix of 12 seeded native vector-env steps (B = 3, with autoresets) per scene.

Re-pinned when the reach scenes gained ``[goal] success_fraction = 0.25`` and ``min_goal_m = 1 mm``
(sphere: an autoreset's goal drawn again; stomach: a success flag), and again, for the same rollouts,
when the digests began to round their float64 values (the module docstring)."""


DIGITS = 10
"""Significant digits of the float64 values a digest takes (see the module docstring)."""


def _portable(value: Any) -> Any:
    """``value`` with every float64 rounded to :data:`DIGITS` significant digits (nested dicts, lists,
    arrays); float32 arrays, integers and flags as they are."""
    if isinstance(value, dict):
        return {key: _portable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_portable(item) for item in value]
    if isinstance(value, (float, np.float64)):
        return float(f"{float(value):.{DIGITS - 1}e}")
    if isinstance(value, np.ndarray) and value.dtype == np.float64:
        return np.array([_portable(x) for x in value.ravel()]).reshape(value.shape)
    return value


def _bytes(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(_portable(a)).tobytes()


def _update(h: Any, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
    for key in sorted(obs):
        h.update(_bytes(obs[key]))
    for key in sorted(info):
        value = info[key]
        h.update(key.encode())
        if isinstance(value, dict):
            _update(h, {}, value)
        elif isinstance(value, np.ndarray) and value.dtype != object:
            h.update(_bytes(value))
        elif not isinstance(value, np.ndarray):
            h.update(json.dumps(_portable(value)).encode())


def single_digest(name: str, steps: int = 12) -> str:
    """Digest of a seeded single-env rollout with seeded random actions."""
    env = gym.make("CavityReach-v0", scenario=name)
    h = hashlib.sha256()
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=3)
    for _ in range(steps):
        for key in sorted(obs):
            h.update(_bytes(obs[key]))
        h.update(json.dumps(_portable(info), sort_keys=True).encode())
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        h.update(np.float64(_portable(reward)).tobytes())
        h.update(bytes([terminated, truncated]))
        if terminated or truncated:
            obs, info = env.reset()
    env.close()
    return h.hexdigest()[:16]


def vector_digest(name: str, steps: int = 12, num_envs: int = 3) -> str:
    """Digest of a seeded native vector-env rollout (short episodes, so autoresets happen)."""
    env = gym.make_vec(
        "CavityReach-v0",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        scenario=name,
        autoreset_mode="SameStep",  # the mode the digests were pinned in
        overrides={"episode.max_steps": 5},
    )
    h = hashlib.sha256()
    rng = np.random.default_rng(11)
    obs, info = env.reset(seed=5)
    _update(h, obs, info)
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        _update(h, obs, info)
        h.update(_bytes(reward) + terminated.tobytes() + truncated.tobytes())
        if "final_obs" in info:
            for b in np.flatnonzero(info["_final_obs"]):
                _update(h, info["final_obs"][b], {})
    env.close()
    return h.hexdigest()[:16]


@pytest.mark.parametrize("name", sorted(SINGLE_DIGESTS))
def test_seeded_single_env_rollout_is_unchanged(name: str) -> None:
    """Every RL scene's seeded rollout gives the pinned digest."""
    assert single_digest(name) == SINGLE_DIGESTS[name]


@pytest.mark.parametrize("name", sorted(VECTOR_DIGESTS))
def test_seeded_vector_env_rollout_is_unchanged(name: str) -> None:
    """The native vector env's seeded rollout (with autoresets) gives the pinned digest."""
    assert vector_digest(name) == VECTOR_DIGESTS[name]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["press_sphere", "press_stomach"])
def test_paper_reproduction_matches_the_committed_summary(name: str) -> None:
    """The press-release summaries equal the committed figures bit for bit (wall times aside)."""
    committed = json.loads((ROOT / "benchmarks" / "press_release" / f"{name}_summary.json").read_text())
    result = run_press_release(name)
    for model, summary in result.summaries.items():
        live = dataclasses.asdict(summary)
        expected = committed["models"][model]
        keys = set(expected) - {"wall_s"}
        assert keys <= set(live)
        assert {k: live[k] for k in keys} == {k: expected[k] for k in keys}


if __name__ == "__main__":
    for scene in sorted(SINGLE_DIGESTS):
        print("single", scene, single_digest(scene))
    for scene in sorted(VECTOR_DIGESTS):
        print("vector", scene, vector_digest(scene))
