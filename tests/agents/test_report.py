"""The report: a table, a JSON file and a learning-curve plot from finished runs and the references."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agents.config import load_config
from agents.curves import episodes_to_success, wall_to_success
from agents.evaluate import EVAL_SEED, MAX_EPISODES, TEST_SEED, VALIDATION_SEED, eval_seeds
from agents.report import aggregate, iqm, main, stratified_bootstrap_ci, t_ci95
from agents.train import train

from .test_smoke import TINY


def test_t_interval_of_three_seeds() -> None:
    """Student's t with 2 degrees of freedom (4.303), not the normal 1.96, for three seeds."""
    assert t_ci95([1.0, 2.0, 3.0]) == pytest.approx(4.302653 * 1.0 / math.sqrt(3.0), rel=1e-5)
    assert t_ci95([5.0]) == 0.0


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    assert iqm([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0]) == pytest.approx(3.5)  # 2, 3, 4, 5
    assert iqm([0.2, 0.4, 0.9]) == pytest.approx(0.5)  # three runs: nothing to cut


def test_stratified_bootstrap_resamples_within_each_scene() -> None:
    """Each resample keeps every scene's run count: two scenes of scores {0, 0.1} and {1, 1.1} can
    only pool to means in [0.5, 0.6] (an unstratified resample would reach 0 and 1.1)."""
    low, high = stratified_bootstrap_ci([[0.0, 0.1], [1.0, 1.1]], np.mean, reps=2000)
    assert 0.5 - 1e-12 <= low < 0.55 < high <= 0.6 + 1e-12
    assert stratified_bootstrap_ci([[0.3, 0.3], [0.7]], np.mean, reps=50) == pytest.approx((1.3 / 3, 1.3 / 3))


def test_aggregate_pools_the_runs_of_every_scene() -> None:
    def scene(name: str, rates: list[float]) -> dict[str, object]:
        return {"scenario": name, "ppo": [{"eval": {"success_rate": r}} for r in rates]}

    assert aggregate([scene("sphere", [0.5, 0.6, 0.7])]) is None  # one scene: the per-scene table says it
    agg = aggregate([scene("sphere", [0.5, 0.6, 0.7]), scene("colon", [0.1, 0.2, 1.0]), scene("x", [])])
    assert agg is not None and agg["scenes"] == ["sphere", "colon"] and agg["runs"] == 6
    assert agg["mean"]["value"] == pytest.approx(3.1 / 6)
    assert agg["iqm"]["value"] == pytest.approx(0.5)  # 0.2, 0.5, 0.6, 0.7 of six
    for name in ("iqm", "mean"):
        low, high = agg[name]["ci95"]
        assert low <= agg[name]["value"] <= high


def test_episodes_to_success_is_the_first_evaluation_at_target() -> None:
    """Training episodes (and wall-clock) at the first evaluation at or above the target; None if never."""
    curve = [
        {"episodes": 0.0, "wall_s": 0.0, "success_rate": 0.1},
        {"episodes": 40.0, "wall_s": 12.5, "success_rate": 0.8},
        {"episodes": 80.0, "wall_s": 30.0, "success_rate": 0.9},
    ]
    assert episodes_to_success(curve, 0.8) == 40.0 and wall_to_success(curve, 0.8) == 12.5
    assert episodes_to_success(curve, 0.95) is None and wall_to_success(curve, 0.95) is None


def test_report_from_tiny_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two tiny seeds of the default scene give a PPO row, reference rows and the three files."""
    runs = tmp_path / "runs"
    for seed in (0, 1):
        train(load_config("sphere", {**TINY, "seed": seed, "out_dir": str(runs), "checkpoint_freq": 0}))
    out = tmp_path / "results"
    assert main(["--runs", str(runs), "--episodes", "2", "--out", str(out), "--header", "# test"]) == 0
    table = (out / "agents.md").read_text()
    assert table.startswith("# test") and "| PPO (2 seeds) |" in table and "wall-clock to success" in table
    for name in ("expert", "random", "zero"):
        assert f"| {name} |" in table
    data = json.loads((out / "agents.json").read_text())
    assert data[0]["scenario"] == "sphere" and len(data[0]["ppo"]) == 2
    assert (out / "agents_curve.png").stat().st_size > 10_000
    assert (runs / "sphere" / "seed0" / "final_eval_2.json").exists()  # cached for the next report
    assert "sphere" in capsys.readouterr().out
    # The table is on the test seeds, the curve (and its reference lines) on the validation seeds.
    assert data[0]["ppo"][0]["eval"]["seed"] == TEST_SEED
    for name in ("expert", "random", "zero"):
        assert data[0]["references"][name]["seed"] == TEST_SEED
        assert data[0]["curve_references"][name]["seed"] == VALIDATION_SEED
    meta = json.loads((runs / "sphere" / "seed0" / "metadata.json").read_text())
    assert meta["eval_seed"] == VALIDATION_SEED


def test_validation_and_test_seeds_are_disjoint() -> None:
    """Any two evaluations of up to MAX_EPISODES episodes, one per set, share no reset seed."""
    validation = eval_seeds(MAX_EPISODES, VALIDATION_SEED)
    test = eval_seeds(MAX_EPISODES, TEST_SEED)
    assert max(validation) < min(test) and EVAL_SEED == TEST_SEED
    assert min(validation) > 10_000  # far from the training seeds (env i of seed S resets with S + i)
