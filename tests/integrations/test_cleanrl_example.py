"""``examples/cleanrl_ppo.py`` (CleanRL-style PPO on the native vector env) runs two tiny iterations.

The iterations cross an episode end (the sphere's 25-step episodes, 2 x 16 steps per env), so the
``NEXT_STEP`` reset step and its mask are exercised; the saved weights load with ``weights_only=True``.
"""

from __future__ import annotations

import runpy
from pathlib import Path
from typing import Any

import pytest

torch = pytest.importorskip("torch")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "cleanrl_ppo.py"


@pytest.fixture(scope="module")
def example() -> dict[str, Any]:
    """The example's module namespace (run as a file, not as ``__main__``)."""
    return runpy.run_path(str(EXAMPLE), run_name="cleanrl_ppo")


def test_two_iterations_train_and_save(
    example: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two iterations of 2 envs x 16 steps: both run, episodes end and are counted, the model saves."""
    monkeypatch.chdir(tmp_path)
    argv = ["--num-envs", "2", "--num-steps", "16", "--total-timesteps", "64", "--update-epochs", "2"]
    argv += ["--num-minibatches", "2", "--hidden-size", "16", "--save-model", "--seed", "3"]
    args = example["parse_args"](argv)
    assert args.num_envs == 2 and args.save_model and args.anneal_lr and args.target_kl is None
    summary = example["main"](args)
    assert summary["iterations"] == 2 and summary["global_step"] == 64
    assert summary["episodes"] == 2  # one 25-step episode per env ended within the 32 steps
    assert 0.0 <= summary["success_rate_last"] <= 1.0 and summary["mean_return_last"] < 0.0
    saved = torch.load(tmp_path / summary["model_path"], weights_only=True)
    assert set(saved) == {"agent", "obs_mean", "obs_var"}
    assert saved["obs_mean"].shape == (114 + 48 + 48,)  # the flattened Dict: observation + both goals


def test_too_small_a_budget_is_refused(example: dict[str, Any]) -> None:
    """Fewer steps than one rollout is an error that names the sizes, not a silent no-op."""
    with pytest.raises(ValueError, match="num_envs \\* num_steps"):
        example["main"](example["parse_args"](["--num-steps", "16", "--total-timesteps", "8"]))
