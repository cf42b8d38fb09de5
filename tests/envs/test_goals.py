"""Goal settling precision: float32 goals are float64 goals to far below the success threshold."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env import RL_SCENES
from cavity_env.envs import core
from cavity_env.envs import task as T
from cavity_env.envs.reach import CavityReachEnv
from cavity_env.scene import SceneError, load_scene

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


def _draws(scenario: str, n: int, **overrides: object) -> tuple[T.GoalTask, np.ndarray]:
    task = make(scenario, **overrides).task
    episodes = task.sample_episodes([np.random.default_rng(500 + i) for i in range(n)])
    return task, np.asarray(episodes.desired)


def test_goals_too_small_to_tell_from_rest_are_drawn_again() -> None:
    """With ``[goal] min_goal_m``, every goal's RMS displacement reaches it; an env whose first draw
    already did keeps exactly that goal (its generator is not touched again), the others draw anew."""
    least = 0.002  # about the sphere's 25th percentile: several of 24 first draws fall below
    task, free = _draws("sphere", 24, **{"goal.min_goal_m": 0.0})
    _, checked = _draws("sphere", 24, **{"goal.min_goal_m": least})
    first = task.goal_size_m(free)
    small = first < least
    assert 2 <= small.sum() < 20
    assert np.all(task.goal_size_m(checked) >= least)
    np.testing.assert_array_equal(checked[~small], free[~small])
    assert not np.any(np.all(checked[small] == free[small], axis=-1))


def test_a_floor_no_goal_reaches_is_refused_naming_the_key() -> None:
    with pytest.raises(SceneError, match=r"\[goal\] min_goal_m = 1: 2 of 2 goals stayed below it"):
        _draws("sphere", 2, **{"goal.min_goal_m": 1.0})


@pytest.mark.parametrize("scenario", RL_SCENES)
def test_no_shipped_goal_is_reached_at_rest(scenario: str) -> None:
    """The shipped reach scenes' criterion: staying at rest reaches no sampled goal."""
    task, desired = _draws(scenario, 16)
    rest = np.zeros_like(desired)
    error = task.goal_error_m(rest, desired)
    assert task.scene.goal.success_fraction > 0.0 and task.scene.goal.min_goal_m > 0.0
    assert not task.is_success(error, np.zeros(error.shape, bool), desired).any()


def test_a_model_starts_where_it_is_told_and_keeps_its_anchors() -> None:
    """``Model.start_positions``: states start there (cast to the model's dtype); the rest shape, the
    anchors of eq. 3, is unchanged; a wrong shape or a non-finite position is refused."""
    task = make("sphere").task
    model = task.model
    start = model.rest_positions + 1e-3
    moved = model.replace(start_positions=start)
    np.testing.assert_array_equal(moved.state(2).x, np.broadcast_to(start, (2, *start.shape)))
    np.testing.assert_array_equal(moved.rest_positions, model.rest_positions)
    assert moved.replace(dtype="float32").state(1).x.dtype == np.float32
    with pytest.raises(ValueError, match="start_positions: shape"):
        model.replace(start_positions=start[:-1])
    with pytest.raises(ValueError, match="start_positions: every position must be finite"):
        model.replace(start_positions=np.full_like(start, np.nan))


def test_a_settled_start_is_at_rest_and_goals_are_measured_from_it() -> None:
    """``[episode] start_settle_s``: the organ free on its table starts settled (its sag under gravity
    is not part of any goal): the start observation has zero marker displacement, and holding no
    action leaves it there; without the key it sags by centimetres."""
    env = make("stomach_on_table")
    task = env.task
    assert task.scene.episode.start_settle_s > 0.0 and task.model.start_positions is not None
    obs, _ = env.reset(seed=0)
    assert task.goal_size_m(obs["achieved_goal"]) == 0.0
    for _ in range(5):
        obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert task.goal_size_m(obs["achieved_goal"]) < 1e-6  # m
    sag = float(np.sqrt(((task.model.start - task.model.rest_positions) ** 2).sum(axis=1).mean()))
    assert sag > 0.005  # the rest shape hangs above the table: it sags by ~16 mm


def test_a_settled_start_is_refused_for_the_tool_task() -> None:
    with pytest.raises(
        SceneError, match=r"\[episode\] start_settle_s = 1: a settled start is for kind = 'reach'"
    ):
        load_scene("sphere_tool", {"episode.start_settle_s": 1.0})
    with pytest.raises(SceneError, match=r"\[episode\] start_settle_s = 9000.0: needs .* physics steps"):
        load_scene("sphere", {"episode.start_settle_s": 9000.0})


def test_goal_distance_by_tolerance_is_one_at_the_edge_of_success() -> None:
    """``goal_distance_scale = 'tolerance'``: an error of exactly a goal's tolerance scores -weight for
    goals of every size (by the threshold a small goal's edge scores far less), and the step's reward
    term is the same expression."""
    overrides = {"reward.goal_distance_scale": "tolerance", "reward.goal_distance_weight": 2.0}
    env = CavityReachEnv("sphere", overrides=overrides)
    task = env.task
    goal = task.scene.goal
    rng = np.random.default_rng(0)
    direction = rng.standard_normal((5, task.goal_dim))
    sizes = np.array([0.0, 0.5e-3, 2e-3, 4e-3, 20e-3])  # below the floor, small, medium, large
    desired = direction / task.goal_size_m(direction)[:, None] * sizes[:, None]
    tolerance = task.goal_tolerance_m(desired)
    floor = np.maximum(sizes, goal.min_goal_m)
    expected = np.minimum(goal.success_threshold_m, goal.success_fraction * floor)
    np.testing.assert_allclose(tolerance, expected, rtol=1e-12)
    off = rng.standard_normal((5, task.goal_dim))
    achieved = desired + off / task.goal_size_m(off)[:, None] * tolerance[:, None]  # error = tolerance
    err = task.goal_error_m(achieved, desired)
    terms = task.goal_terms(err, np.zeros(5, bool), np.zeros(5, bool), desired)
    np.testing.assert_allclose(terms["goal_distance"], -2.0, rtol=1e-9)
    plain = CavityReachEnv("sphere", overrides={"reward.goal_distance_weight": 2.0}).task
    by_threshold = plain.goal_terms(err, np.zeros(5, bool), np.zeros(5, bool), desired)["goal_distance"]
    assert by_threshold[1] == pytest.approx(-2.0 * tolerance[1] / goal.success_threshold_m)
    obs, _ = env.reset(seed=3)
    _, _, _, _, info = env.step(env.action_space.sample())
    size = float(task.goal_size_m(obs["desired_goal"]))
    scale = min(goal.success_threshold_m, goal.success_fraction * max(size, goal.min_goal_m))
    assert info["reward_goal_distance"] == pytest.approx(-2.0 * info["goal_error_m"] / scale, rel=1e-9)


def test_goal_distance_by_tolerance_needs_a_tolerance() -> None:
    with pytest.raises(SceneError, match=r"goal_distance_scale = 'tolerance'.*min_goal_m > 0"):
        load_scene("sphere", {"reward.goal_distance_scale": "tolerance", "goal.min_goal_m": 0.0})
