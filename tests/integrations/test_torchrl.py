"""TorchRL takes the env as its users build it: ``GymEnv(id)``, ``GymWrapper(env)`` on the single env, and
``GymWrapper`` on the native vector env in ``DISABLED`` autoreset mode with partial resets.

TorchRL reads the vector env's ``autoreset_mode``: it refuses ``NEXT_STEP``, and with ``DISABLED`` it resets
the ended envs itself through ``reset(options={"reset_mask": ...})``, which is the mode these tests
use. Skipped where torchrl is not installed (extra ``torchrl``) or was built for another torch.
"""

from __future__ import annotations

import importlib.metadata

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import cavity_env  # noqa: F401 (registers the ids)


def _torchrl_fits_this_torch() -> str | None:
    """Why torchrl cannot run here, or None: missing, or its torch requirement excludes this torch."""
    from packaging.requirements import Requirement

    try:
        requires = importlib.metadata.requires("torchrl") or []
        torch_version = importlib.metadata.version("torch")
    except importlib.metadata.PackageNotFoundError:
        return "torchrl or torch is not installed (extra 'torchrl')"
    for line in requires:
        req = Requirement(line)
        if req.name == "torch" and req.marker is None and not req.specifier.contains(torch_version, True):
            return f"torchrl needs {req}, this is torch {torch_version}"
    return None


_why = _torchrl_fits_this_torch()
if _why:
    pytest.skip(_why, allow_module_level=True)
try:
    import torch
    from tensordict import TensorDict
    from torchrl.envs import GymEnv, GymWrapper
    from torchrl.envs.utils import check_env_specs
except Exception as exc:  # a build for another torch fails at import (ImportError, OSError, RuntimeError)
    pytest.skip(f"torchrl does not import here: {exc!r}", allow_module_level=True)

OBS_KEYS = ("observation", "achieved_goal", "desired_goal")


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def _check_rollout(td: TensorDict, steps: int, episode: int) -> None:
    """A rollout of ``steps`` with every Dict key finite, episodes ending after ``episode`` steps."""
    assert td.batch_size[-1] == steps
    for key in OBS_KEYS:
        assert torch.isfinite(td[key]).all() and torch.isfinite(td["next", key]).all()
    assert torch.isfinite(td["next", "reward"]).all()
    truncated = td["next", "truncated"].squeeze(-1)
    assert truncated[..., episode - 1].all() and not truncated[..., : episode - 1].any()


def test_gymenv_by_id_passes_check_env_specs_and_rolls_out() -> None:
    """``GymEnv("CavityReach-v0")``: specs match the Dict observation; a rollout stops at truncation."""
    env = GymEnv("CavityReach-v0")
    assert set(OBS_KEYS) <= set(env.observation_spec.keys())
    check_env_specs(env, seed=0)
    td = env.rollout(100)  # stops at the first done: the sphere's 25-step episode
    _check_rollout(td, 25, 25)
    env.close()


def test_gymenv_passes_scene_keywords_through() -> None:
    """Per-scene ids and ``scenario`` / ``overrides`` keywords reach the env (TorchRL probes keywords)."""
    env = GymEnv("CavityReach-v0", scenario="colon", overrides={"probes.count": 1})
    assert env.action_spec.shape == (3,)
    check_env_specs(env, seed=0)
    env.close()
    env = GymEnv("CavityReach-Stomach-v0")
    check_env_specs(env, seed=0)
    env.close()


def test_gymwrapper_on_the_single_env() -> None:
    """``GymWrapper(gym.make(...))`` equals what ``GymEnv`` builds."""
    env = GymWrapper(gym.make("CavityReach-v0"))
    check_env_specs(env, seed=0)
    _check_rollout(env.rollout(30), 25, 25)
    env.close()


def _vector(num_envs: int, mode: AutoresetMode) -> gym.vector.VectorEnv:
    return gym.make_vec(
        "CavityReach-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", autoreset_mode=mode
    )


def test_gymwrapper_on_the_native_vector_env_disabled_mode() -> None:
    """Batch of 3, ``DISABLED``: specs check, and a non-stop rollout resets each env after its episode."""
    venv = _vector(3, AutoresetMode.DISABLED)
    env = GymWrapper(venv)
    assert env.batch_size == torch.Size([3])
    check_env_specs(env, seed=0)
    td = env.rollout(30, break_when_any_done=False)
    _check_rollout(td, 30, 25)
    # After the truncation the next step starts a new episode: a new goal in every env.
    assert not torch.equal(td["desired_goal"][:, 25], td["next", "desired_goal"][:, 24])
    assert torch.equal(td["desired_goal"][:, 26], td["desired_goal"][:, 25])
    assert np.array_equal(venv.unwrapped.elapsed_steps, [5, 5, 5])
    env.close()


def test_partial_reset_goes_through_reset_mask() -> None:
    """``_reset`` on one env of three resets only that env (TorchRL passes ``reset_mask``)."""
    venv = _vector(3, AutoresetMode.DISABLED)
    env = GymWrapper(venv)
    td = env.reset(seed=0)
    for _ in range(4):
        td = env.step(td.set("action", env.action_spec.rand()))
        td = td["next"].clone()
    before = {key: td[key].clone() for key in OBS_KEYS}
    # TorchRL's contract: the current tensordict plus "_reset"; envs not reset keep their entries.
    out = env.reset(td.set("_reset", torch.tensor([[False], [True], [False]])))
    assert np.array_equal(venv.unwrapped.elapsed_steps, [4, 0, 4])
    for key in OBS_KEYS:
        assert torch.equal(out[key][[0, 2]], before[key][[0, 2]])
    assert not torch.equal(out["desired_goal"][1], before["desired_goal"][1])
    native = venv.unwrapped.reset(options={"reset_mask": np.array([True, False, False])})[0]
    assert np.array_equal(native["desired_goal"][1], out["desired_goal"][1].numpy())
    out = env.step(out.exclude("_reset").set("action", env.action_spec.rand()))
    assert np.array_equal(venv.unwrapped.elapsed_steps, [1, 1, 5])
    env.close()


def test_next_step_mode_is_refused_by_torchrl() -> None:
    """TorchRL cannot use ``NEXT_STEP`` (the default) and says so: pass ``autoreset_mode=DISABLED``."""
    venv = _vector(2, AutoresetMode.NEXT_STEP)
    with pytest.raises(RuntimeError, match="auto-reset mode"):
        GymWrapper(venv)
    venv.close()
