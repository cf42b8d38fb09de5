"""SAC + HER (``agents.sac_her``): the hyper-parameters come from ``sac.yml``, for every RL scene (reach and
tool) and no other; a tiny run writes its files; ``sac:PATH`` loads it and acts deterministically inside the
action box; a seed repeats its run; a tool scene trains too."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest

yaml = pytest.importorskip("yaml")

from agents.curves import CURVE_FIELDS  # noqa: E402
from agents.envs import make_env  # noqa: E402
from agents.policies import make_policy  # noqa: E402
from agents.sac_her import SCENE_IDS, build_model, hyperparameters, train_sac_her  # noqa: E402
from cavity_env import REACH_IDS, TOOL_IDS  # noqa: E402
from cavity_env.zoo import config_path  # noqa: E402

SPHERE_ID = "CavityReach-Sphere-v0"


def _tiny_yml(folder: Path, env_id: str = SPHERE_ID, **changes: Any) -> Path:
    """A copy of the shipped ``sac.yml`` with ``env_id``'s entry changed (small and quick to train)."""
    entries = yaml.safe_load(config_path("sac").read_text())
    entry = dict(entries[env_id])
    entry.update(
        {
            "buffer_size": 2000,
            "batch_size": 32,
            "learning_starts": 50,
            "policy_kwargs": "dict(net_arch=[32, 32])",
            **changes,
        }
    )
    entries[env_id] = entry
    path = folder / "sac.yml"
    path.write_text(yaml.safe_dump(entries))
    return path


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two tiny runs of the same seed (150 env steps, 100 gradient steps each, evaluated every 75)."""
    folder = tmp_path_factory.mktemp("sac")
    yml = _tiny_yml(folder)
    runs = []
    for name in ("a", "b"):
        train_sac_her("sphere", 3, 150, folder / name, eval_freq=75, eval_episodes=2, config_file=yml)
        runs.append(folder / name / "sphere" / "seed3")
    return runs[0], runs[1]


def test_model_takes_the_shipped_yml_numbers() -> None:
    """The built SAC has the shipped file's gamma, batch size, step size, tau, buffer and HER settings."""
    entry = yaml.safe_load(config_path("sac").read_text())[SPHERE_ID]
    model = build_model("sphere", 0, hyperparameters("sphere"))
    assert model.gamma == float(entry["gamma"]) and model.batch_size == int(entry["batch_size"])
    assert model.learning_rate == float(entry["learning_rate"]) and model.tau == float(entry["tau"])
    assert (
        model.learning_starts == int(entry["learning_starts"]) and model.buffer_size == entry["buffer_size"]
    )
    assert type(model.replay_buffer).__name__ == entry["replay_buffer_class"]
    assert model.replay_buffer.n_sampled_goal == 4 and "future" in entry["replay_buffer_kwargs"]
    assert model.policy.actor.latent_pi[0].out_features == 256
    assert (model.get_vec_normalize_env() is not None) == bool(entry["normalize"])
    assert not model.get_vec_normalize_env().norm_reward
    model.get_env().close()


def test_a_changed_yml_changes_the_model(tmp_path: Path) -> None:
    """Edit the file's numbers in a copy: the trainer builds what the copy says."""
    yml = _tiny_yml(tmp_path, gamma=0.8, batch_size=64, normalize=False)
    model = build_model("sphere", 0, hyperparameters("sphere", yml))
    assert model.gamma == 0.8 and model.batch_size == 64 and model.get_vec_normalize_env() is None
    assert model.policy.actor.latent_pi[0].out_features == 32
    model.get_env().close()


def test_every_rl_scene_reads_its_own_entry() -> None:
    """Each reach and tool scene resolves to its registered id and that id's numbers (the tool entries'
    longer horizon included)."""
    entries = yaml.safe_load(config_path("sac").read_text())
    assert SCENE_IDS == {**REACH_IDS, **TOOL_IDS}
    for scene, env_id in SCENE_IDS.items():
        params = hyperparameters(scene)
        assert params["env_id"] == env_id and params["gamma"] == float(entries[env_id]["gamma"]), scene
    assert hyperparameters("sphere_tool")["gamma"] != hyperparameters("sphere")["gamma"]
    assert hyperparameters("scenarios/stomach.toml")["env_id"] == REACH_IDS["stomach"]


def test_a_scene_that_is_not_an_rl_scene_is_refused(tmp_path: Path) -> None:
    """An experiment scene, an unknown name or a scene file of neither names itself and the allowed scenes
    (it used to be a KeyError on an empty env id)."""
    for scenario in ("press_sphere", "no_such_scene", "scenarios/press_sphere.toml"):
        with pytest.raises(ValueError, match=r"'(press_sphere|no_such_scene)'.*sphere, stomach.*sphere_tool"):
            hyperparameters(scenario)
    with pytest.raises(ValueError, match="press_sphere"):
        train_sac_her("press_sphere", 0, 10, tmp_path)
    assert not any(tmp_path.iterdir())


def test_unknown_or_unsafe_entries_are_refused(tmp_path: Path) -> None:
    """A key the trainer does not read, or a policy_kwargs string that is not literals, fails loudly."""
    with pytest.raises(ValueError, match="train_freq"):
        hyperparameters("sphere", _tiny_yml(tmp_path, train_freq=4))
    with pytest.raises(ValueError):
        hyperparameters("sphere", _tiny_yml(tmp_path, policy_kwargs="dict(activation_fn=nn.Tanh)"))


def test_tiny_run_writes_model_normaliser_and_curve(tiny_runs: tuple[Path, Path]) -> None:
    """model.zip, vecnormalize.pkl, the settings, metadata and the PPO runs' curve columns, one row per
    evaluation (the untrained policy, then every 75 steps)."""
    run, _ = tiny_runs
    for name in ("model.zip", "vecnormalize.pkl", "sac_her.json", "metadata.json", "best_model.zip"):
        assert (run / name).is_file(), name
    with open(run / "eval_curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CURVE_FIELDS
    assert [int(r["timesteps"]) for r in rows] == [0, 75, 150]


def test_sac_policy_acts_deterministically_in_the_box(tiny_runs: tuple[Path, Path]) -> None:
    """``sac:PATH`` loads model and normaliser; the same observation gives the same action, in the box."""
    run, _ = tiny_runs
    env = make_env("sphere")
    policy = make_policy(f"sac:{run}", env)
    obs, _ = env.reset(seed=5)
    policy.reset(obs, 5)
    first, second = policy.act(obs), policy.act(obs)
    np.testing.assert_array_equal(first, second)
    assert first.dtype == np.float32 and env.action_space.contains(first)
    assert policy.normalizer is not None and policy.normalizer.norm_obs  # type: ignore[attr-defined]
    env.close()


def test_sac_run_of_another_scene_is_refused(tiny_runs: tuple[Path, Path]) -> None:
    """A sphere run evaluated on the stomach fails, naming both scenes."""
    run, _ = tiny_runs
    env = make_env("stomach")
    with pytest.raises(ValueError, match="sphere"):
        make_policy(f"sac:{run}", env)
    env.close()


def test_same_seed_same_run(tiny_runs: tuple[Path, Path]) -> None:
    """Two runs of one seed give the same learning curve and the same actions."""
    a, b = tiny_runs

    def scores(run: Path) -> list[tuple[str, str]]:
        with open(run / "eval_curve.csv", newline="") as f:
            return [(r["success_rate"], r["goal_error_mm"]) for r in csv.DictReader(f)]

    assert scores(a) == scores(b)
    env = make_env("sphere")
    obs, _ = env.reset(seed=9)
    np.testing.assert_array_equal(
        make_policy(f"sac:{a}", env).act(obs), make_policy(f"sac:{b}", env).act(obs)
    )
    env.close()


def test_tiny_tool_run_trains_and_acts(tmp_path: Path) -> None:
    """A tool scene (its Dict observation and ``compute_reward`` are HER's) trains from its own entry; its
    ``sac:PATH`` acts inside the tool's action box; a reach scene refuses it."""
    env_id = TOOL_IDS["sphere_tool"]
    yml = _tiny_yml(tmp_path, env_id, learning_starts=50)  # after the first 40-step episode
    meta = train_sac_her("sphere_tool", 0, 100, tmp_path, eval_freq=50, eval_episodes=1, config_file=yml)
    run = tmp_path / "sphere_tool" / "seed0"
    assert meta["scenario"] == "sphere_tool" and meta["timesteps"] == 100
    assert (run / "model.zip").is_file() and (run / "vecnormalize.pkl").is_file()
    env = make_env("sphere_tool")
    obs, _ = env.reset(seed=1)
    policy = make_policy(f"sac:{run}", env)
    policy.reset(obs, 1)
    action = policy.act(obs)
    assert env.action_space.contains(action)
    env.close()
    env = make_env("sphere")
    with pytest.raises(ValueError, match="sphere_tool"):
        make_policy(f"sac:{run}", env)
    env.close()
