"""Goal settling precision: float32 goals are float64 goals to far below the success threshold."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.envs import core
from cavity_env.envs import task as T
from cavity_env.scene import SceneError

from .conftest import SCENARIOS, make

BATCH = 12


def _goals(scenario: str, **overrides: object) -> tuple[T.Task, np.ndarray, np.ndarray]:
    task = make(scenario, **overrides).task
    batch = core.new_batch(task, BATCH)
    core.reset(task, batch, list(range(BATCH)), [np.random.default_rng(100 + b) for b in range(BATCH)])
    return task, batch.desired.copy(), batch.goal_action.copy()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_float32_settling_gives_the_float64_goals(scenario: str) -> None:
    """Same seeds, same sites and goal actions; the goals differ by < 1e-3 of the success threshold."""
    task32, goals32, actions32 = _goals(scenario)
    task64, goals64, actions64 = _goals(scenario, **{"goal.settle_dtype": "float64"})
    assert task32.settle_model.dtype == "float32" and task64.settle_model is task64.model
    np.testing.assert_array_equal(actions32, actions64)
    error = task32.goal_error_m(goals32, goals64)
    size = task32.goal_error_m(goals64, np.zeros_like(goals64))
    threshold = task32.scene.goal.success_threshold_m
    assert np.all(error < 1e-3 * threshold), error.max() / threshold
    assert np.all(size > 50.0 * error)  # and the goals themselves are not trivially small


def test_settle_dtype_is_validated() -> None:
    with pytest.raises(SceneError, match=r"\[goal\] settle_dtype.*float16.*float32.*float64"):
        make(**{"goal.settle_dtype": "float16"})


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_physics_dtype_changes_precision_not_episodes(scenario: str) -> None:
    """A float32 scene draws the float64 scene's episodes: same markers, sites, goal actions and goals."""
    wide, narrow = make(scenario), make(scenario, **{"simulation.dtype": "float32"})
    assert narrow.task.model.dtype == "float32" and narrow.task.geometry.dtype == "float64"
    np.testing.assert_array_equal(wide.task.markers, narrow.task.markers)
    np.testing.assert_array_equal(wide.task.candidates, narrow.task.candidates)
    for seed in (0, 1, 2):
        obs_wide, _ = wide.reset(seed=seed)
        obs_narrow, _ = narrow.reset(seed=seed)
        np.testing.assert_array_equal(wide.batch.sites, narrow.batch.sites)
        np.testing.assert_array_equal(wide.batch.goal_action, narrow.batch.goal_action)
        np.testing.assert_array_equal(wide.batch.weights, narrow.batch.weights)
        # the same float32 settling of the same forces; only the last bit of a displacement may differ
        np.testing.assert_allclose(obs_narrow["desired_goal"], obs_wide["desired_goal"], rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(obs_wide["observation"], obs_narrow["observation"])  # at rest
