"""Ray RLlib (new API stack) trains PPO on the native vector env, against a Ray cluster started here.

``ray[rllib]`` pins its own Gymnasium (1.2.2 for ray 2.61) and weighs about 1.9 GB with torch, so it
never enters the project's venv: the tests build ``.venv-rllib`` beside it (gitignored) with the pinned
ray, torch's CPU build and this checkout (``pip install -e``), and reuse it while its stamp (the pins,
the Python version, this checkout's path and the package's dependencies) matches. Then they check the
package on that Gymnasium, start a one-node cluster with ``ray start --head --port <free> --num-cpus 2``
(what a user runs on a cluster's head node), run one PPO iteration of ``examples/rllib_ppo.py`` with one
env runner against it, and stop the cluster by its process group (never ``ray stop``, which ends every
Ray process on the machine). Slow: a fresh venv takes minutes to install.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
VENV = ROOT / ".venv-rllib"
STAMP = VENV / ".cavity-env-stamp"
PINS = ("ray[rllib]==2.61.0", "torch==2.13.0")
"""What the RLlib venv installs beside this checkout; torch's CPU build is the one ``make`` installs."""
RLLIB_GYMNASIUM = "1.2.2"
"""The Gymnasium that ``ray[rllib]`` 2.61 pins."""


def _stamp() -> str:
    """What the venv was built from: the pins, Python, this checkout and the package's dependencies.

    Only ``[project] dependencies`` of ``pyproject.toml`` count: the install is editable, so code, data
    and package-list changes reach the venv without a rebuild.
    """
    with open(ROOT / "pyproject.toml", "rb") as f:
        deps = tomllib.load(f)["project"]["dependencies"]
    python = f"{sys.version_info.major}.{sys.version_info.minor}"
    return json.dumps({"pins": PINS, "python": python, "root": str(ROOT), "dependencies": deps})


RAY_TOKEN = secrets.token_hex(32)
"""The test cluster's token: Ray 2.61 requires token authentication on every cluster (``RAY_AUTH_MODE``
defaults to ``token``), and ``ray start`` refuses to start without one; the head, ``ray status`` and
the client all get it through the environment."""


def _clean_env(**more: str) -> dict[str, str]:
    drop = ("PYTHONPATH", "VIRTUAL_ENV", "RAY_ADDRESS", "RAY_AUTH_TOKEN_PATH")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    threads = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": RAY_TOKEN}
    return {**env, **threads, **auth, "RAY_USAGE_STATS_ENABLED": "0", **more}


@pytest.fixture(scope="module")
def rllib_python() -> Path:
    """The RLlib venv's interpreter, built (minutes) unless a matching one is there."""
    python = VENV / "bin" / "python"
    if STAMP.is_file() and STAMP.read_text() == _stamp() and python.exists():
        check = subprocess.run([str(python), "-c", "import ray.rllib, cavity_env"], capture_output=True)
        if check.returncode == 0:
            return python
    shutil.rmtree(VENV, ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True, timeout=300)
    result = subprocess.run(
        [str(python), "-m", "pip", "install", "-q", *PINS, "-e", str(ROOT)],
        capture_output=True,
        text=True,
        timeout=1800,
        env=_clean_env(),
    )
    assert result.returncode == 0, result.stderr[-3000:]
    STAMP.write_text(_stamp())
    print(f"built {VENV} in {time.perf_counter() - t0:.0f} s")
    return python


CHECK_ON_RLLIB_GYMNASIUM = """
import json, sys
import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
import cavity_env

out = {"gymnasium": gym.__version__}
env = gym.make("CavityReach-v0")
obs, _ = env.reset(seed=0)
for _ in range(30):
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    if terminated or truncated:
        obs, _ = env.reset()
assert np.isfinite(reward) and all(np.isfinite(v).all() for v in obs.values())
for mode in AutoresetMode:
    venv = gym.make_vec("CavityReach-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode=mode)
    venv = gym.wrappers.vector.FlattenObservation(venv) if mode != AutoresetMode.SAME_STEP else venv
    venv.reset(seed=0)
    for step in range(26):
        _, reward, terminated, truncated, _ = venv.step(venv.action_space.sample())
        if mode == AutoresetMode.DISABLED and (terminated | truncated).any():
            venv.reset(options={"reset_mask": terminated | truncated})
    assert np.isfinite(reward).all()
    out[mode.value] = venv.unwrapped.metadata["autoreset_mode"].value
    venv.close()
print(json.dumps(out))
"""


def test_package_works_on_the_gymnasium_rllib_pins(rllib_python: Path, tmp_path: Path) -> None:
    """Single env and the vector env in all three autoreset modes run on Gymnasium 1.2.2."""
    result = subprocess.run(
        [str(rllib_python), "-c", CHECK_ON_RLLIB_GYMNASIUM],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env=_clean_env(),
    )
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["gymnasium"] == RLLIB_GYMNASIUM
    assert {out[m] for m in ("NextStep", "SameStep", "Disabled")} == {"NextStep", "SameStep", "Disabled"}


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@pytest.fixture
def ray_cluster(rllib_python: Path, tmp_path: Path) -> Iterator[str]:
    """A one-node Ray cluster (``ray start --head --num-cpus 2``) on free ports; its address."""
    # No --ray-client-server-port: it needs ray[client], and without it no client server starts.
    names = ("port", "node-manager-port", "object-manager-port")
    names += ("dashboard-agent-listen-port", "dashboard-agent-grpc-port", "metrics-export-port")
    names += ("runtime-env-agent-port",)
    ports = dict(zip(names, _free_ports(len(names)), strict=True))
    # Ray's socket paths live under the temp dir and must stay short (108 bytes on Linux).
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    command = [str(VENV / "bin" / "ray"), "start", "--head", "--num-cpus", "2", "--block"]
    command += ["--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", temp_dir]
    command += [f"--{name}={port}" for name, port in ports.items()]
    log = (tmp_path / "ray_start.log").open("w")
    head = subprocess.Popen(
        command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=_clean_env()
    )
    address = f"127.0.0.1:{ports['port']}"
    try:
        deadline = time.monotonic() + 180
        while True:
            status = subprocess.run(
                [str(VENV / "bin" / "ray"), "status", "--address", address],
                capture_output=True,
                text=True,
                timeout=120,
                env=_clean_env(),
            )
            if status.returncode == 0 and "CPU" in status.stdout:
                break
            assert head.poll() is None, (tmp_path / "ray_start.log").read_text()[-3000:]
            assert time.monotonic() < deadline, status.stdout[-2000:] + status.stderr[-2000:]
            time.sleep(2)
        yield address
    finally:
        # Our own head only: on SIGTERM it stops its children and exits (within a second here; a
        # SIGTERM to the whole group instead leaves the head hanging), then SIGKILL any straggler of
        # the process group we started.
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(head.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        head.wait(timeout=30)
        log.close()
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_one_ppo_iteration_against_a_ray_cluster(
    rllib_python: Path, ray_cluster: str, tmp_path: Path
) -> None:
    """``examples/rllib_ppo.py --address`` joins the cluster and trains one iteration, one env runner."""
    args = [str(rllib_python), str(ROOT / "examples" / "rllib_ppo.py"), "--address", ray_cluster]
    args += ["--num-env-runners", "1", "--envs-per-runner", "4", "--iterations", "1"]
    args += ["--train-batch-size", "256", "--minibatch-size", "64", "--num-epochs", "2"]
    t0 = time.perf_counter()
    result = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=900, env=_clean_env())
    wall_s = time.perf_counter() - t0
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    print(f"rllib: {wall_s:.0f} s wall, build {summary['build_s']:.0f} s, iteration {summary['iteration_s']}")
    assert summary["iterations"] == 1 and summary["cluster_cpus"] == 2.0
    assert summary["env_steps"] >= 256 and summary["episodes"] >= 1
    assert summary["episode_return_mean"] is not None and abs(summary["episode_return_mean"]) < 1e6
