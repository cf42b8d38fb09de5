"""The ``evaluate --json`` contract: the last stdout line is one JSON object with stable keys."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.evaluate import JSON_KEYS, main

ROOT = Path(__file__).resolve().parents[2]
REQUIRED = ("scenario", "policy", "episodes", "success_rate", "goal_error_mm", "effort", "steps_to_success")


def test_json_is_the_last_line_of_a_real_process() -> None:
    """As other tools run it: a subprocess whose last stdout line parses, with the required keys."""
    out = subprocess.run(
        [sys.executable, "-m", "agents.evaluate", "--policy", "zero", "--episodes", "2", "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(REQUIRED) <= set(summary)
    assert summary["scenario"] == "sphere" and summary["policy"] == "zero" and summary["episodes"] == 2
    assert 0.0 <= summary["success_rate"] <= 1.0 and summary["goal_error_mm"] > 0.0
    assert summary["effort"] == 0.0


@pytest.mark.parametrize("policy", ["random", "expert"])
def test_json_keys_are_stable(policy: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Exactly :data:`JSON_KEYS`, in order, for every policy; the same seeds give the same numbers."""
    assert main(["--scenario", "colon", "--policy", policy, "--episodes", "1", "--json"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert tuple(first) == JSON_KEYS
    assert main(["--scenario", "colon", "--policy", policy, "--episodes", "1", "--json"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    first.pop("wall_s"), again.pop("wall_s")
    assert first == again


def test_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    """A bad policy or episode count is an error message and status 2, not a traceback."""
    assert main(["--policy", "nope", "--episodes", "1"]) == 2
    assert "expected ppo:PATH" in capsys.readouterr().err
    assert main(["--policy", "zero", "--episodes", "0"]) == 2
