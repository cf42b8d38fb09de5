"""rl-zoo3 on the shipped hyper-parameter files: the files cover every RL scene id (reach and tool), and
the zoo's own ``train`` command trains PPO and SAC + HER from them for a few hundred steps (``enjoy``
replays the PPO run; PPO also trains on the tool task).

The trainings run the zoo's command line in a subprocess (``--gym-packages cavity_env``, ``--conf-file``
from ``python -m cavity_env.zoo``), as a user types it; skipped where rl_zoo3 is not installed.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

import cavity_env
from cavity_env import zoo

HAS_ZOO = importlib.util.find_spec("rl_zoo3") is not None
needs_zoo = pytest.mark.skipif(not HAS_ZOO, reason="rl_zoo3 is not installed (extra 'zoo')")

SCENE_IDS = (
    "CavityReach-v0",
    *cavity_env.REACH_IDS.values(),
    "CavityToolReach-v0",
    *cavity_env.TOOL_IDS.values(),
)
"""Every registered RL env id (reach and tool): each has an entry in each shipped file."""


def _run(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_zoo_module_prints_the_path_of_each_shipped_file(capsys: pytest.CaptureFixture[str]) -> None:
    """``python -m cavity_env.zoo ALGO`` prints an existing file's path; an unknown algo is refused."""
    for algo in zoo.ALGOS:
        assert zoo.main([algo]) == 0
        path = Path(capsys.readouterr().out.strip())
        assert path == zoo.config_path(algo) and path.is_file() and path.name == f"{algo}.yml"
    with pytest.raises(SystemExit):
        zoo.main(["td3"])
    with pytest.raises(ValueError, match="td3"):
        zoo.config_path("td3")


def test_shipped_files_cover_every_scene_id_with_dict_policies() -> None:
    """Every RL id has PPO and SAC entries, on ``MultiInputPolicy``; SAC relabels goals with HER."""
    yaml = pytest.importorskip("yaml")
    for algo in zoo.ALGOS:
        params = yaml.safe_load(zoo.config_path(algo).read_text())
        assert set(params) == set(SCENE_IDS), algo
        for env_id, entry in params.items():
            assert entry["policy"] == "MultiInputPolicy", (algo, env_id)
            assert float(entry["n_timesteps"]) > 0
            if algo == "sac":
                assert entry["replay_buffer_class"] == "HerReplayBuffer"
                assert "future" in entry["replay_buffer_kwargs"]


def _train(algo: str, log: Path, steps: int, *params: str, env_id: str = "CavityReach-Sphere-v0") -> None:
    args = ["-m", "rl_zoo3.train", "--algo", algo, "--env", env_id]
    args += ["--gym-packages", "cavity_env", "--conf-file", str(zoo.config_path(algo))]
    args += ["-n", str(steps), "--seed", "0", "--log-folder", str(log), "--eval-freq", "-1"]
    args += ["--num-threads", "1", "--device", "cpu", "-params", *params]
    result = _run(args, cwd=log.parent)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    run = log / algo / f"{env_id}_1"
    assert (run / f"{env_id}.zip").is_file(), sorted(p.name for p in run.iterdir())


@needs_zoo
@pytest.mark.slow
def test_zoo_trains_ppo_then_enjoy_replays_it(tmp_path: Path) -> None:
    """PPO from ``ppo.yml`` (two rollouts of 2 x 64 steps), then ``enjoy`` loads model and normaliser."""
    log = tmp_path / "logs"
    _train("ppo", log, 256, "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:2")
    assert (log / "ppo" / "CavityReach-Sphere-v0_1" / "CavityReach-Sphere-v0" / "vecnormalize.pkl").is_file()
    args = ["-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", "CavityReach-Sphere-v0"]
    args += ["--gym-packages", "cavity_env", "--folder", str(log), "--exp-id", "1"]
    args += ["-n", "30", "--no-render", "--deterministic", "--num-threads", "1", "--device", "cpu"]
    result = _run(args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Episode Length 25" in result.stdout


@needs_zoo
@pytest.mark.slow
def test_zoo_trains_sac_with_her(tmp_path: Path) -> None:
    """SAC + ``HerReplayBuffer`` from ``sac.yml``: 200 steps, gradient updates from step 50."""
    _train("sac", tmp_path / "logs", 200, "learning_starts:50", "batch_size:32", "buffer_size:1000")


@needs_zoo
@pytest.mark.slow
def test_zoo_trains_ppo_on_the_tool_task(tmp_path: Path) -> None:
    """PPO from ``ppo.yml`` on ``CavityToolReach-Sphere-v0`` (two rollouts of 2 x 64 steps)."""
    _train(
        "ppo",
        tmp_path / "logs",
        256,
        "n_envs:2",
        "n_steps:64",
        "batch_size:64",
        "n_epochs:2",
        env_id="CavityToolReach-Sphere-v0",
    )
