"""The package as users install it: a wheel that carries its scenes, from outside the checkout.

``pip install cavity-env`` users never see this repository, so whatever the env needs at run time
(scene files, the agents' tuned hyper-parameters) must be inside the wheel. The slow test builds the
wheel, installs it with its core dependencies only (no extras) into a fresh virtual environment, and
makes, resets and steps every shipped RL scene from a folder outside the checkout.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import textwrap
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest
from setuptools import find_namespace_packages

from agents.config import load_config
from cavity_env.envs.task import KIND_ENVS
from cavity_env.scene import list_scenarios, load_scene, scenario_dir, shipped_dir

ROOT = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)


def test_every_package_on_disk_is_listed_for_the_wheel() -> None:
    """The hand-written package list (a mapped folder cannot join ``packages.find``) misses nothing."""
    tool = _pyproject()["tool"]["setuptools"]
    found = {
        p
        for p in find_namespace_packages(str(ROOT), include=["cavity_env*", "agents*"])
        if "__pycache__" not in p
    }
    scenes = {
        "cavity_env.scenarios",
        *(f"cavity_env.scenarios.{p}" for p in find_namespace_packages(ROOT / "scenarios")),
    }
    assert set(tool["packages"]) == found | scenes
    assert tool["package-dir"] == {"cavity_env.scenarios": "scenarios"}


def test_checkout_reads_the_same_scene_folder_the_wheel_ships() -> None:
    """Without ``$CAVITY_ENV_SCENARIOS`` the scenes come from the shipped folder (the checkout's here)."""
    if os.environ.get("CAVITY_ENV_SCENARIOS"):
        pytest.skip("CAVITY_ENV_SCENARIOS is set")
    assert scenario_dir() == shipped_dir()
    assert shipped_dir().resolve() == (ROOT / "scenarios").resolve() or "site-packages" in str(shipped_dir())
    assert {"sphere", "stomach", "colon", "balloon"} <= set(list_scenarios())


RL_SCENES = sorted(name for name in list_scenarios() if load_scene(name).press is None)
ENV_IDS = {name: KIND_ENVS[load_scene(name).kind] for name in RL_SCENES}
"""The env that runs each RL scene (``CavityReach-v0`` or ``CavityToolReach-v0``)."""

USER_SCRIPT = textwrap.dedent(
    """
    import dataclasses, json, sys
    from pathlib import Path
    import gymnasium as gym
    import numpy as np
    import cavity_env
    from cavity_env.scene import list_scenarios, shipped_dir
    from agents.config import load_config

    assert "site-packages" in str(Path(cavity_env.__file__)), cavity_env.__file__
    out = {"scenes": list_scenarios(), "shipped": str(shipped_dir()), "envs": {}}
    for name, env_id in json.loads(sys.argv[1]).items():
        # Tool scenes on the NumPy reference with a short settle: a fresh install compiles its kernels on
        # first use and the contact variants take minutes (tests/envs covers them); here what matters is
        # that the scenes and their files ship and run.
        quick = {"simulation.backend": "numpy", "goal.settle_time_s": 0.05}
        env = gym.make(env_id, scenario=name, overrides=quick if env_id == "CavityToolReach-v0" else {})
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and all(np.isfinite(v).all() for v in obs.values())
        config = dataclasses.asdict(load_config(name))
        out["envs"][name] = {"max_steps": env.spec.max_episode_steps, "config": config}
        env.close()
    print(json.dumps(out))
    """
)


@pytest.mark.slow
def test_wheel_installs_and_makes_every_rl_scene_outside_the_checkout(tmp_path: Path) -> None:
    """Build the wheel, install it without extras into a fresh venv, make every RL scene elsewhere."""
    # Built from a copy: setuptools builds in the source tree and its build/ folder keeps stale modules.
    source = tmp_path / "source"
    shutil.copytree(
        ROOT, source, ignore=shutil.ignore_patterns(".venv", ".git", "build", "*.egg-info", "runs", "out")
    )
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(source)],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheels.glob("cavity_env-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for scene in list_scenarios():
        assert f"cavity_env/scenarios/{scene}.toml" in names
    for sub, pattern in (("agents", "*.toml"), ("zoo", "*.yml")):
        for shipped in (ROOT / "scenarios" / sub).glob(pattern):
            assert f"cavity_env/scenarios/{sub}/{shipped.name}" in names

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", str(wheel)], check=True, capture_output=True, timeout=900
    )
    elsewhere = tmp_path / "user"
    elsewhere.mkdir()
    (elsewhere / "check.py").write_text(USER_SCRIPT)
    clean_env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "CAVITY_ENV_SCENARIOS")}
    result = subprocess.run(
        [str(python), "check.py", json.dumps(ENV_IDS)],
        cwd=elsewhere,
        env=clean_env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert set(report["scenes"]) == set(list_scenarios())
    assert "site-packages" in report["shipped"]
    assert set(report["envs"]) == set(RL_SCENES)
    for name, made in report["envs"].items():
        assert made["max_steps"] == load_scene(name).episode.max_steps
        # The tuned hyper-parameters ship too (not the defaults a missing file would give).
        tuned = dataclasses.asdict(load_config(name))
        assert made["config"] == json.loads(json.dumps(tuned))
