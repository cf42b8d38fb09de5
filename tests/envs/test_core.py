"""The batched core: B envs in one batch equal B single envs (the vector env's contract), per-env outcomes."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils import seeding

from cavity_env.envs import core

from .conftest import make


@pytest.mark.parametrize("scenario", ["sphere", "balloon"])
def test_batch_equals_single_envs_bit_for_bit(scenario: str) -> None:
    """Env b of a batch, drawing from the stream of seed s + b, equals a single env seeded s + b, bitwise."""
    seeds = [5, 6, 7]
    singles = [make(scenario) for _ in seeds]
    task = singles[0].task
    batch = core.new_batch(task, len(seeds))
    rngs = [seeding.np_random(s)[0] for s in seeds]
    core.reset(task, batch, range(len(seeds)), rngs)
    for env, seed in zip(singles, seeds, strict=True):
        env.reset(seed=seed)
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, (10, len(seeds), task.action_dim))
    for t, step_actions in enumerate(actions):
        if t == 6:  # a mid-run reset of env 1 only, from its own stream
            core.reset(task, batch, [1], [rngs[1]])
            singles[1].reset()
        clipped, flag = task.check_action(step_actions, batch=len(seeds))
        out = core.step_batch(task, batch, clipped, flag)
        for b, env in enumerate(singles):
            obs, reward, terminated, _, info = env.step(step_actions[b].astype(np.float64))
            assert obs["observation"].tobytes() == batch.obs[b].tobytes()
            assert obs["desired_goal"].tobytes() == batch.desired[b].tobytes()
            assert reward == out["reward"][b] and terminated == out["terminated"][b]
            assert all(info[k] == out[k][b] for k in core.INFO_KEYS)


def test_batched_action_errors_name_env_and_element() -> None:
    """A batch of actions is checked as a whole: shape (B, A), and a bad element names [env, index]."""
    task = make().task
    with pytest.raises(ValueError, match=r"shape \(2,\), expected \(3, 2\)"):
        task.check_action(np.zeros(2), batch=3)
    bad = np.zeros((3, 2))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"action\[2, 1\] \(probe 1 normal\) = nan: must be finite"):
        task.check_action(bad, batch=3)


def test_one_diverging_env_leaves_the_others_untouched() -> None:
    """Only the env that diverged is flagged and terminated; its neighbours step as they would alone."""
    task = make(
        **{"probes.max_force_n": 1e6, "goal.force_fraction_range": [0.0, 0.0], "goal.min_goal_m": 0.0}
    ).task
    batch = core.new_batch(task, 3)
    core.reset(task, batch, range(3), [seeding.np_random(s)[0] for s in (0, 1, 2)])
    action = np.zeros((3, task.action_dim))
    action[1] = 1.0  # 1 MN on env 1
    before = batch.obs[1].copy()
    out = core.step_batch(task, batch, *task.check_action(action, batch=3))
    assert out["unstable"].tolist() == [False, True, False]
    assert out["terminated"].tolist() == [False, True, False]
    assert np.array_equal(batch.obs[1], before) and np.isfinite(batch.obs).all()
    rest = task.model.rest_positions
    assert np.abs(batch.physics.x[[0, 2]] - rest).max() < 1e-12  # zero action: still at rest
    core.reset(task, batch, [1], [seeding.np_random(9)[0]])
    assert not batch.unstable.any()


def test_reset_needs_one_generator_per_env() -> None:
    """reset refuses a mismatch between envs and generators, and a batch of size 0."""
    task = make().task
    batch = core.new_batch(task, 2)
    with pytest.raises(ValueError, match="1 generators for 2 envs"):
        core.reset(task, batch, [0, 1], [np.random.default_rng(0)])
    with pytest.raises(ValueError, match="batch size: 0 must be >= 1"):
        core.new_batch(task, 0)


def test_holding_success_terminates_when_asked() -> None:
    """episode.hold_steps = 3: terminated on the third consecutive successful step, hold_count counts."""
    env = make(**{"episode.hold_steps": 3})
    env.reset(seed=0)
    goal_action = env.batch.goal_action[0].astype(np.float32)
    counts = []
    for _ in range(40):
        _, _, terminated, _, info = env.step(goal_action)
        counts.append(info["hold_count"])
        if terminated:
            break
    assert terminated and not info["unstable"] and info["is_success"]
    assert counts[-3:] == [1, 2, 3]


def test_resetting_no_env_is_a_no_op() -> None:
    """reset with an empty list of envs returns empty info arrays and changes nothing."""
    task = make().task
    batch = core.new_batch(task, 2)
    before = batch.obs.copy()
    info = core.reset(task, batch, [], [])
    assert set(info) == set(core.RESET_INFO_KEYS) and all(v.shape == (0,) for v in info.values())
    assert np.array_equal(batch.obs, before)


def test_observation_layout_names_every_part() -> None:
    """The layout tiles the observation; its parts are the goal, velocities, sites, normals and forces."""
    from cavity_env.envs import observation_layout

    env = make("stomach")
    env.reset(seed=0)
    obs, *_ = env.step(np.full(env.action_space.shape, 0.7, dtype=np.float32))
    task, layout = env.task, observation_layout(env.task)
    assert sum(s.stop - s.start for s in layout.values()) == task.obs_dim == obs["observation"].size
    part = {name: obs["observation"][s] for name, s in layout.items()}
    assert np.array_equal(part["marker_displacement"], obs["achieved_goal"])
    forces = env.batch.forces[0] / task.scene.probes.max_force_n
    assert np.allclose(part["probe_force"], forces.reshape(-1), atol=1e-6)
    assert np.allclose(part["probe_normal"], task.normals[env.batch.sites[0]].reshape(-1), atol=1e-6)
    assert np.abs(part["probe_site"]).max() <= 1.0 + 1e-6  # rest positions over the bounding radius
