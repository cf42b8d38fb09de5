"""The same edges through ``CavityReach-v0``: every observation is finite, a diverging step ends the episode
with ``info["unstable"]``, and a scene that cannot run is refused when the env is made or first reset.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import cavity_env  # noqa: F401  (registers CavityReach-v0)
from cavity_env.envs import CavityReachEnv
from cavity_env.scene import SceneError


def _finite(obs: dict[str, np.ndarray]) -> bool:
    return all(np.isfinite(v).all() and v.dtype == np.float32 for v in obs.values())


def _episode(env: Any, actions: np.ndarray, seed: int = 0) -> list[dict[str, Any]]:
    """Reset, then step until terminated or out of actions; asserts the contract at every step."""
    obs, info = env.reset(seed=seed)
    assert _finite(obs) and not info["unstable"]
    infos = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert _finite(obs), "non-finite observation"
        assert math.isfinite(reward)
        infos.append(info)
        if info["unstable"]:
            assert terminated, "an unstable step must end the episode"
        if terminated or truncated:
            break
    return infos


def test_a_billion_newtons_ends_the_episode_unstable() -> None:
    """Probes allowed 1e9 N (goals kept tiny so they settle): full push is flagged at the first step,
    with a finite observation and a finite, bounded reward."""
    env = gym.make(
        "CavityReach-v0",
        **{"probes.max_force_n": 1e9, "goal.force_fraction_range": [0.0, 1e-9], "goal.min_goal_m": 0.0},
    )
    infos = _episode(env, np.ones((5, *env.action_space.shape), dtype=np.float32))
    assert len(infos) == 1 and infos[0]["unstable"]
    env.close()


def test_a_step_past_the_limit_is_refused_at_make_or_reset() -> None:
    """2 ms RK4 steps are refused on a stiff material at make; allowed anyway, the goal settling at
    reset diverges and raises a RuntimeError that names the scene and dt_s - never a bad episode."""
    stiff = {"material.ks": 2000.0}
    with pytest.raises(SceneError, match="stable-step estimate"):
        CavityReachEnv("sphere", **stiff)
    env = CavityReachEnv("sphere", **stiff, **{"simulation.allow_unstable_dt": True})
    with pytest.raises(RuntimeError, match=r"sphere\.toml.*diverged.*dt_s"):
        env.reset(seed=0)


@pytest.mark.parametrize("preset", ["fast", "balanced", "accurate"])
def test_presets_run_the_default_env_on_a_stiff_material(preset: str) -> None:
    """A material the default step cannot run (ks = 2000 N/m) runs under every preset, with its
    control period unchanged: full-effort pushes for ten steps stay stable."""
    env = CavityReachEnv("sphere", **{"material.ks": 2000.0, "simulation.preset": preset})
    sim = env.task.scene.simulation
    assert sim.dt_s * sim.substeps == pytest.approx(0.02)
    infos = _episode(env, np.ones((10, *env.action_space.shape), dtype=np.float32))
    assert len(infos) == 10 and not any(i["unstable"] for i in infos)


@settings(derandomize=True, max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    log_ks=st.floats(-2.0, 4.0),
    log_ks_shape=st.floats(-2.0, 4.0),
    log_mass=st.floats(-3.0, 3.0),
    log_force=st.floats(-2.0, 9.0),
    preset=st.sampled_from(["fast", "balanced"]),
    actions=st.lists(st.floats(-1.0, 1.0, width=32), min_size=2, max_size=16),
)
def test_any_scene_any_actions_keeps_the_contract(
    log_ks: float,
    log_ks_shape: float,
    log_mass: float,
    log_force: float,
    preset: str,
    actions: list[float],
) -> None:
    """Random material, probe force limit (1e-2..1e9 N) and action sequences: refused at make, or
    refused at reset (goal settling diverged), or every observation finite and every unstable step
    terminal. The material stays within ks / m <= 1e7 (s^-2 kg^-1 N): the physics tests cover the
    whole box; here the preset's step would otherwise need up to 1e5 substeps per env step and 1e6+
    for the 1 s goal settling at reset (see the report: settling cost grows with stiffness)."""
    overrides = {
        "material.ks": 10.0**log_ks,
        "material.ks_shape": 10.0**log_ks_shape,
        "material.total_mass_kg": 10.0**log_mass,
        "probes.max_force_n": 10.0**log_force,
        "goal.force_fraction_range": [0.0, 0.01],
        "goal.min_goal_m": 0.0,  # goals settle; the actions may still use it all
        "simulation.preset": preset,
    }
    try:
        env = CavityReachEnv("sphere", **overrides)
    except SceneError:
        event("refused at make")
        return
    try:
        env.reset(seed=0)
    except RuntimeError as err:
        assert "goal" in str(err)
        event("refused at reset: goal settling diverged or out of bounds")
        return
    dim = env.action_space.shape[0]
    steps = np.asarray(actions[: len(actions) // dim * dim], dtype=np.float32).reshape(-1, dim)
    infos = _episode(env, steps)
    event("episode ended unstable" if infos[-1]["unstable"] else "episode stable")


def test_a_step_whose_state_overflows_float32_is_flagged_without_a_warning() -> None:
    """Regression (found by the property test above): a soft, light sphere pushed hard stiffens as it
    stretches, leaves the rest-state stable step (RK4 at 0.9 x the estimate), diverges past float32's
    range within one period, and is flagged - the float32 cast of its never-committed observation must
    not warn either (RuntimeWarning is an error in this suite)."""
    overrides = {
        "material.ks": 1.0,
        "material.ks_shape": 1.0,
        "material.total_mass_kg": 1e-3,
        "probes.max_force_n": 1.0,
        "goal.force_fraction_range": [0.0, 0.01],
        "goal.min_goal_m": 0.0,
        "simulation.integrator": "rk4",
        "simulation.dt_s": 0.02 / 405,  # 0.9 x the estimate 5.5e-5 s
        "simulation.substeps": 405,
    }
    env = CavityReachEnv("sphere", **overrides)
    assert env.task.scene.simulation.dt_s < env.task.built.stable_dt_s
    infos = _episode(env, np.array([[0.0, 0.5], [0.0, 1.0]], dtype=np.float32))
    assert infos[-1]["unstable"]
