"""agents.train / evaluate / report: every bad input is one line on stderr and status 2, before any work.

None of these trains: each input is refused before the first PPO step (a few build the envs).
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from agents import evaluate, report, train
from agents.config import ConfigError

from ..conftest import assert_refused

ROOT = Path(__file__).resolve().parents[2]


def _refused(
    capsys: pytest.CaptureFixture[str], main: Callable[[list[str]], int], args: list[str], *parts: str
) -> str:
    """Run ``main(args)``; assert status 2 and one line on stderr holding every part, no traceback."""
    return assert_refused(capsys, main, args, "python -m agents.", *parts)


@pytest.mark.parametrize(
    ("args", "parts"),
    [
        (["--timesteps", "0"], ("total_timesteps = 0: out of range; allowed: >= 1 and <= 1e+12",)),
        (["--timesteps", "-5"], ("total_timesteps = -5: out of range",)),
        (
            ["--timesteps", "10000000000000"],
            ("total_timesteps = 10000000000000: out of range", "<= 1e+12"),
        ),
        (["--timesteps", "1e5"], ("argument --timesteps: invalid int value: '1e5'",)),
        (["--seed", "-1"], ("seed = -1: out of range; allowed: >= 0 and <= 2147483647",)),
        (["--n-envs", "0"], ("n_envs = 0: out of range; allowed: >= 1 and <= 1024",)),
        (["--scenario", "spehre"], ("unknown scenario 'spehre'; available: ",)),
        (["--set", "gama=0.9"], ("unknown key(s) gama (did you mean gamma?)",)),
        (["--set", "gamma=high"], ("gamma = 'high': must be a number; allowed: >= 0 and <= 1",)),
        (["--set", "gamma"], ("--set 'gamma': expected KEY=VALUE",)),
        (["--run-name", "../../outside"], ("run_name = '../../outside': not allowed",)),
        (["--config", "missing.toml"], ("missing.toml: no such config file",)),
        (["--resume", "no/such/run"], ("--resume no/such/run", "no model archive")),
    ],
)
def test_train_refuses_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], parts: tuple[str, ...]
) -> None:
    _refused(capsys, train.main, [*args, "--out-dir", str(tmp_path / "runs"), "--no-progress"], *parts)
    assert not (tmp_path / "runs").exists()  # no run folder left behind


def test_train_refuses_a_file_where_the_run_folder_goes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    taken = tmp_path / "runs"
    taken.write_text("a file\n")
    _refused(capsys, train.main, ["--out-dir", str(taken)], f"'{taken}' is a file, not a folder")


def test_train_does_not_overwrite_a_finished_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "sphere" / "seed0"
    run.mkdir(parents=True)
    (run / "model.zip").write_text("a trained model\n")
    _refused(capsys, train.main, ["--out-dir", str(tmp_path)], "already holds a trained model", "--force")
    assert (run / "model.zip").read_text() == "a trained model\n"


def test_a_scene_that_does_not_build_leaves_no_run_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The envs are built before the run folder is made (it was made first, then SB3 failed)."""
    scene = tmp_path / "tiny_patch.toml"
    scene.write_text('name = "tiny_patch"\n[probes]\npatch_radius_m = 0.001\n')
    runs = tmp_path / "runs"
    _refused(
        capsys,
        train.main,
        ["--scenario", str(scene), "--out-dir", str(runs), "--n-envs", "2", "--set", "batch_size=4"],
        "[probes] patch_radius_m = 0.001: out of range for this mesh",
    )
    assert not runs.exists()


def test_a_failed_set_up_removes_the_run_folder_it_made(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A failure after the folder was made (here: building the model) removes it again."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise ConfigError("model refused")

    monkeypatch.setattr(train, "build_model", refuse)
    runs = tmp_path / "runs"
    _refused(
        capsys,
        train.main,
        ["--out-dir", str(runs), "--n-envs", "2", "--set", "batch_size=4"],
        "model refused",
    )
    assert not runs.exists()


def test_a_genuine_bug_in_train_keeps_its_traceback(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("a bug, not bad input")

    monkeypatch.setattr(train, "train", broken)
    with pytest.raises(ValueError, match="a bug"):
        train.main(["--out-dir", str(tmp_path)])


@pytest.mark.parametrize(
    ("args", "parts"),
    [
        (["--policy", "zero", "--episodes", "0"], ("--episodes 0: out of range; allowed: 1..1000000",)),
        (["--policy", "zero", "--episodes", "-3"], ("--episodes -3: out of range",)),
        (["--policy", "zero", "--episodes", "10000000"], ("--episodes 10000000: out of range", "1..1000000")),
        (["--policy", "zero", "--seed", "-1"], ("--seed -1: out of range; allowed: >= 0",)),
        (["--policy", "zero", "--scenario", "spehre"], ("unknown scenario 'spehre'",)),
        (["--policy", "ppo:no/such/run"], ("--policy ppo:no/such/run", "no model archive")),
        (["--policy", "sac:no/such/run"], ("--policy sac:no/such/run", "sac:no/such/run: no model archive")),
        (["--policy", "nope"], ("--policy 'nope': expected ppo:PATH, sac:PATH or one of",)),
        (["--episodes", "1"], ("the following arguments are required: --policy",)),
    ],
)
def test_evaluate_refuses_bad_input(
    capsys: pytest.CaptureFixture[str], args: list[str], parts: tuple[str, ...]
) -> None:
    _refused(capsys, evaluate.main, args, *parts)


def test_evaluate_refuses_a_folder_as_episodes_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--policy", "zero", "--episodes", "1", "--episodes-out", str(tmp_path)]
    _refused(capsys, evaluate.main, args, "--episodes-out", "a folder, not a file")
    args[-1] = str(tmp_path / "missing" / "episodes.json")
    _refused(capsys, evaluate.main, args, "does not exist")


def test_evaluate_refuses_a_run_trained_on_another_scene(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from agents.config import load_config

    (tmp_path / "model.zip").write_text("not read: refused before\n")
    (tmp_path / "config.toml").write_text(load_config("colon").to_toml())
    _refused(
        capsys, evaluate.main, ["--policy", f"ppo:{tmp_path}"], "trained on scenario 'colon', not 'sphere'"
    )


@pytest.mark.parametrize(
    ("args", "parts"),
    [
        (["--episodes", "0"], ("--episodes 0: out of range",)),
        (["--target", "1.5"], ("--target 1.5: out of range; allowed: > 0 and <= 1",)),
        (["--target", "0"], ("--target 0: out of range",)),
        (["--scenarios", "../etc"], ("--scenarios '../etc': not a scene name",)),
        (["--scenarios", "spehre"], ("unknown scenario 'spehre'",)),
    ],
)
def test_report_refuses_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], parts: tuple[str, ...]
) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    _refused(capsys, report.main, ["--runs", str(runs), "--out", str(tmp_path / "out"), *args], *parts)
    assert not (tmp_path / "out").exists() and not any(runs.iterdir())


def test_report_refuses_missing_runs_and_a_file_as_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _refused(capsys, report.main, ["--runs", str(tmp_path / "none")], "--runs", "no such folder")
    taken = tmp_path / "taken"
    taken.write_text("a file\n")
    _refused(capsys, report.main, ["--runs", str(taken)], "a file, not a folder")
    _refused(capsys, report.main, ["--runs", str(tmp_path), "--out", str(taken)], "is a file, not a folder")


def test_a_real_train_process_prints_one_line_and_exits_2(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "agents.train", "--seed", "-1", "--out-dir", str(tmp_path / "runs")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 2, out.stderr
    assert (
        out.stderr == "python -m agents.train: error: command line: seed = -1: out of range; allowed: >= 0"
        " and <= 2147483647\n"
    )
    assert not (tmp_path / "runs").exists()
