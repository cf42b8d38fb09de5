"""Smoke: a few hundred PPO steps train, save, load, resume and evaluate on every scenario (tiny budgets)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.config import load_config, load_resolved
from agents.evaluate import JSON_KEYS, evaluate
from agents.train import main as train_main
from agents.train import train

from .conftest import SCENARIOS

TINY = {
    "total_timesteps": 256,
    "n_envs": 2,
    "n_steps": 64,
    "batch_size": 64,
    "n_epochs": 1,
    "eval_freq": 128,
    "eval_episodes": 2,
    "checkpoint_freq": 128,
    "progress_bar": False,
}


def _tiny(scenario: str, out: Path, **more: object) -> dict[str, object]:
    return {**TINY, "out_dir": str(out), **more}


@pytest.mark.parametrize("name", SCENARIOS)
def test_train_save_load_evaluate(name: str, tmp_path: Path) -> None:
    """Every artefact lands beside the model, and the saved model evaluates through the CLI's path."""
    config = load_config(name, _tiny(name, tmp_path))
    meta = train(config)
    run = config.run_dir
    saved = ("model.zip", "vecnormalize.pkl", "config.toml", "config.json", "metadata.json", "eval_curve.csv")
    for f in saved:
        assert (run / f).exists(), f
    assert list((run / "checkpoints").glob("*.zip")) and list((run / "tb").iterdir())
    assert load_resolved(run / "config.toml") == config
    assert meta["timesteps"] >= 256 and meta["env_steps_per_s"] > 0 and meta["train_wall_s"] > 0
    assert meta["seed"] == config.seed and meta["versions"]["stable_baselines3"]
    rows = (run / "eval_curve.csv").read_text().splitlines()
    assert len(rows) >= 3  # header, the untrained policy, at least one periodic evaluation
    summary, episodes = evaluate(f"ppo:{run}", name, episodes=2)
    assert tuple(summary) == JSON_KEYS and len(episodes) == 2
    assert summary["scenario"] == name and 0.0 <= summary["success_rate"] <= 1.0
    ets = summary["episodes_to_success"]  # from the run's curve: None unless it reached 80 %
    assert ets is None or ets >= 0


def test_resume_continues_the_run(tmp_path: Path) -> None:
    """--resume trains on from the saved model and normaliser to the new total, appending the curve."""
    args = ["--timesteps", "256", "--out-dir", str(tmp_path), "--no-progress"]
    skip = ("total_timesteps", "progress_bar")
    sets = [f"--set={k}={str(v).lower()}" for k, v in TINY.items() if k not in skip]
    assert train_main([*args, *sets]) == 0
    run = tmp_path / "sphere" / "seed0"
    assert train_main([*args, *sets]) == 2  # a finished run is not overwritten by accident
    assert train_main(["--resume", str(run), "--timesteps", "384", "--no-progress"]) == 0
    meta = json.loads((run / "metadata.json").read_text())
    assert meta["timesteps"] >= 384 and meta["resumed_from"] == str(run)
    assert len((run / "eval_curve.csv").read_text().splitlines()) >= 5


@pytest.mark.parametrize(("vec_env", "policy"), [("dummy", "MlpPolicy"), ("subproc", "MultiInputPolicy")])
def test_other_vector_envs_and_flat_policy(vec_env: str, policy: str, tmp_path: Path) -> None:
    """DummyVecEnv/SubprocVecEnv backends and MlpPolicy on flattened observations run the same pipeline."""
    config = load_config("sphere", _tiny("sphere", tmp_path, vec_env=vec_env, policy=policy, eval_freq=0))
    meta = train(config)
    assert meta["vec_env"] == vec_env and meta["timesteps"] >= 256
    summary, _ = evaluate(f"ppo:{config.run_dir}", "sphere", episodes=1)
    assert summary["episodes"] == 1


def test_model_of_another_scene_is_refused(tmp_path: Path) -> None:
    """Evaluating a run on a scene it was not trained on fails with both names."""
    config = load_config("sphere", _tiny("sphere", tmp_path, eval_freq=0, checkpoint_freq=0))
    train(config)
    with pytest.raises(ValueError, match="trained on scenario 'sphere', not 'colon'"):
        evaluate(f"ppo:{config.run_dir}", "colon", episodes=1)
