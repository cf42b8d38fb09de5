"""CavityReach-v0 through gym.make: ids, scenes, dotted overrides, time limits and every load error."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

import cavity_env  # noqa: F401  (registers the ids)
from cavity_env.envs import CavityReachEnv, make_reach_env
from cavity_env.envs.reach import HUMAN_AVAILABLE
from cavity_env.mesh import MeshError
from cavity_env.scene import SceneError, load_scene, scenario_dir


def _episode_length(env: gym.Env) -> int:
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for t in range(1, 10_000):
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated or truncated:
            assert truncated and not terminated
            return t
    raise AssertionError("never truncated")


def test_make_default_and_module_prefixed_id() -> None:
    """Both ids build the default scene, limited to its episode.max_steps by TimeLimit."""
    for env_id in ("CavityReach-v0", "cavity_env:CavityReach-v0"):
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, CavityReachEnv)
        assert env.unwrapped.task.scene.name == "sphere"
        assert env.spec is not None and env.spec.max_episode_steps == load_scene().episode.max_steps
        assert _episode_length(env) == load_scene().episode.max_steps


@pytest.mark.parametrize("scenario", ["colon", "stomach"])
def test_each_scene_gets_its_own_time_limit(scenario: str) -> None:
    """The entry point applies the loaded scene's max_steps, not the default's."""
    env = gym.make("CavityReach-v0", scenario=scenario)
    assert env.unwrapped.task.scene.name == scenario
    assert env.spec is not None and env.spec.max_episode_steps == load_scene(scenario).episode.max_steps


def test_dotted_overrides_through_make() -> None:
    """Dotted keys reach the scene (validated like the file), episode.max_steps included."""
    env = gym.make("CavityReach-v0", **{"material.ks": 80.0, "episode.max_steps": 7})
    assert env.unwrapped.task.model.ks == 80.0
    assert _episode_length(env) == 7
    # gym.make's own max_episode_steps adds an outer, shorter limit
    assert _episode_length(gym.make("CavityReach-v0", max_episode_steps=3)) == 3


def test_scenario_by_path_and_by_scene_object() -> None:
    """A TOML path and a loaded Scene both work; overrides on a Scene object are refused."""
    path = scenario_dir() / "balloon.toml"
    assert gym.make("CavityReach-v0", scenario=str(path)).unwrapped.task.scene.name == "balloon"
    scene = load_scene("colon", {"goal.markers": 8})
    env = CavityReachEnv(scene)
    assert env.task.n_markers == 8
    with pytest.raises(ValueError, match="overrides apply to a scene name or path"):
        CavityReachEnv(scene, **{"material.ks": 1.0})


def test_entry_point_returns_a_time_limited_env() -> None:
    """make_reach_env wraps the raw env in TimeLimit(max_steps)."""
    env = make_reach_env(scenario="sphere", **{"episode.max_steps": 4})
    assert isinstance(env, TimeLimit) and env._max_episode_steps == 4


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"scenario": "no_such_scene"}, SceneError, r"unknown scenario 'no_such_scene'; available: .*sphere"),
        ({"scenario": "/nonexistent/x.toml"}, SceneError, r"scene file '/nonexistent/x.toml' does not exist"),
        ({"materia.ks": 1.0}, SceneError, r"top level: unknown key\(s\) materia"),
        ({"material.kss": 1.0}, SceneError, r"\[material\]: unknown key\(s\) kss"),
        ({"material.ks": -1.0}, SceneError, r"\[material\] ks = -1.0: out of range; allowed: >= 0"),
        ({"material.ks": "stiff"}, SceneError, r"\[material\] ks = 'stiff': must be a number"),
        ({"material.ks": float("nan")}, SceneError, r"\[material\] ks = nan: must be a finite number"),
        ({"probes.mode": "pull"}, SceneError, r"\[probes\] mode = 'pull': not an allowed choice"),
        ({"probes.count": 0}, SceneError, r"\[probes\] count = 0: out of range; allowed: >= 1"),
        ({"episode.max_steps": 2.5}, SceneError, r"\[episode\] max_steps = 2.5: must be an integer"),
        ({"goal.force_fraction_range": [0.9, 0.1]}, SceneError, "the low end exceeds the high end"),
        ({"simulation.dt_s": 0.02}, SceneError, r"dt_s = 0.02: beyond the stable-step estimate"),
        ({"goal.markers": 1000}, SceneError, r"\[goal\] markers = 1000: out of range for this mesh"),
        ({"probes.patch_radius_m": 0.005}, SceneError, r"\[probes\] patch_radius_m = 0.005: out of range"),
        (
            {"probes.count": 8, "probes.region_angle_deg": 10.0},
            SceneError,
            r"\[probes\] region_angle_deg = 10: .* fewer than count = 8",
        ),
        (
            {"probes.placement": "fixed", "probes.directions": [[0, 0, 1]]},
            SceneError,
            r"placement = 'fixed' needs one per probe",
        ),
        ({"render_mode": "ascii"}, ValueError, r"render_mode 'ascii' is not one of"),
    ],
)
def test_load_errors_through_make(kwargs: dict, error: type[Exception], message: str) -> None:
    """Bad names, paths, keys, types, ranges and task sizes fail at construction with a precise message."""
    with pytest.raises(error, match=message):
        gym.make("CavityReach-v0", **kwargs)


def test_bad_toml_and_bad_mesh_files(tmp_path: Path) -> None:
    """Invalid TOML is a SceneError naming the file; a broken mesh file fails with the mesh layer's error."""
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(SceneError, match=r"bad.toml: not valid TOML"):
        gym.make("CavityReach-v0", scenario=str(bad))
    soup = tmp_path / "open.obj"
    soup.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")  # one triangle: not closed
    scene = tmp_path / "open.toml"
    scene.write_text('[mesh]\nfile = "open.obj"\n')
    with pytest.raises(MeshError):
        gym.make("CavityReach-v0", scenario=str(scene))
    missing = tmp_path / "missing.toml"
    missing.write_text('[mesh]\nfile = "nothing.obj"\n')
    with pytest.raises(SceneError, match=r"\[mesh\] file = 'nothing.obj': no such file"):
        gym.make("CavityReach-v0", scenario=str(missing))


@pytest.mark.skipif(HUMAN_AVAILABLE, reason="a display exists here: 'human' is a valid mode")
def test_human_mode_without_display_is_a_clear_error() -> None:
    """Headless: 'human' is not declared, and asking for it says why."""
    assert CavityReachEnv.metadata["render_modes"] == ["rgb_array"]
    with pytest.raises(ValueError, match=r"render_mode='human' needs a display"):
        CavityReachEnv(render_mode="human")
