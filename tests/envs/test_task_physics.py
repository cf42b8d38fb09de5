"""The task's physics: rest stays rest, probes push inwards with the commanded force, goals are reachable."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.envs import probes
from cavity_env.envs.goals import marker_vertices
from cavity_env.physics import probes as physics_probes
from cavity_env.scene import SceneError

from .conftest import SCENARIOS, make


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_zero_action_leaves_the_rest_state_at_rest(scenario: str) -> None:
    """No force, no motion: positions stay at rest and velocities at zero (to round-off)."""
    env = make(scenario)
    env.reset(seed=0)
    rest = env.task.model.rest_positions
    for _ in range(20):
        obs, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    x, v = env.batch.physics.x[0], env.batch.physics.v[0]
    assert np.abs(x - rest).max() < 1e-12 * env.task.model.bounding_radius
    assert np.abs(v).max() < 1e-12
    assert np.abs(obs["achieved_goal"]).max() < 1e-9
    assert info["shape_error"] < 1e-12 and info["volume_ratio"] == pytest.approx(1.0, abs=1e-12)
    if env.task.scene.probes.mode == "push":
        # a push probe at a_n <= 0 is not touching: any negative normal command is also rest
        env.reset(seed=0)
        env.step(-np.ones(env.action_space.shape, dtype=np.float32))
        assert np.abs(env.batch.physics.x[0] - rest).max() < 1e-12 * env.task.model.bounding_radius


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_pushing_a_probe_moves_nearby_markers_inward(scenario: str) -> None:
    """Vertices under a pushed probe move along -normal; far ones move less.

    Only the core of the patch (half its radius) is asserted inward: at its rim a tube or organ may
    bulge out slightly, which is the physics, not a bug.
    """
    env = make(scenario, **{"goal.markers": 0})
    env.reset(seed=3)
    task, site = env.task, int(env.batch.sites[0, 0])
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[0] = 1.0  # probe 0, full normal push
    for _ in range(10):
        env.step(action)
    rest = task.model.rest_positions.astype(np.float64)
    core = 0.5 * task.scene.probes.patch_radius_m
    near = task.markers[np.linalg.norm(rest[task.markers] - rest[site], axis=1) < core]
    assert near.size >= 2
    moved = env.batch.physics.x[0, near] - rest[near]
    inward = -np.sum(moved * task.normals[near], axis=1)
    assert (inward > 0).all()
    assert inward.max() > 0.1 * task.length_scale_m
    # markers far from the probe move far less than those under it
    far = task.markers[
        np.linalg.norm(rest[task.markers] - rest[site], axis=1) > 0.8 * task.model.bounding_radius
    ]
    far_moved = np.linalg.norm(env.batch.physics.x[0, far] - rest[far], axis=1)
    assert far_moved.max() < np.linalg.norm(moved, axis=1).max()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_patch_forces_sum_to_the_commanded_force(scenario: str) -> None:
    """Weights are >= 0, 0 on pinned vertices, sum to 1: per-vertex forces add up to each probe's force."""
    env = make(scenario)
    env.reset(seed=0)
    task, batch = env.task, env.batch
    w = batch.weights[0]
    assert (w >= 0).all() and np.allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert (w[:, task.model.pinned] == 0).all()
    assert ((w > 1e-3).sum(axis=1) >= 3).all()  # spread over a patch, not a spike
    rng = np.random.default_rng(0)
    action = rng.uniform(-1, 1, (1, task.action_dim))
    forces = probes.action_to_forces(task.scene.probes, batch.frames, action)
    per_vertex = physics_probes.vertex_forces(batch.weights, forces)
    assert np.allclose(per_vertex.sum(axis=1), forces.sum(axis=1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("probes_k", [1, 2, 3])
def test_vertex_forces_are_the_probe_by_probe_sum_whatever_the_batch(probes_k: int) -> None:
    """The compiled spread equals sum_k w_k F_k taken in probe order, bit for bit, row by row."""
    rng = np.random.default_rng(probes_k)
    w, f = rng.random((9, probes_k, 50)), rng.standard_normal((9, probes_k, 3))
    expected = w[:, 0, :, None] * f[:, 0, None, :]
    for k in range(1, probes_k):
        expected = expected + w[:, k, :, None] * f[:, k, None, :]
    assert np.array_equal(physics_probes.vertex_forces(w, f), expected)
    assert np.array_equal(physics_probes.vertex_forces(w[4:5], f[4:5])[0], expected[4])
    with pytest.raises(ValueError, match=r"vertex_forces: weights \(9, 1, 50\) and forces \(9, 2, 3\)"):
        physics_probes.vertex_forces(w[:, :1], rng.standard_normal((9, 2, 3)))


@pytest.mark.parametrize("mode", ["push", "grasp"])
def test_probe_forces_respect_the_contact_model(mode: str) -> None:
    """Push: inward normal in [0, Fmax], tangential inside the friction cone. Grasp: may pull."""
    env = make("stomach", **{"probes.mode": mode})
    env.reset(seed=0)
    spec, frames = env.task.scene.probes, env.batch.frames
    action = np.random.default_rng(1).uniform(-1, 1, (4000, env.task.action_dim))
    f = probes.action_to_forces(spec, np.repeat(frames, 4000, axis=0), action)
    n = -np.einsum("bkc,bkc->bk", f, np.repeat(frames[:, :, 0], 4000, axis=0))  # inward normal component
    t = np.linalg.norm(f + n[..., None] * np.repeat(frames[:, :, 0], 4000, axis=0), axis=-1)
    if mode == "push":
        assert n.min() >= 0.0 and n.max() <= spec.max_force_n + 1e-12
        assert (t <= spec.friction_coefficient * n + 1e-12).all()
        assert (n == 0).mean() == pytest.approx(0.5, abs=0.05)  # a_n <= 0: not touching
    else:
        assert n.min() < -0.9 * spec.max_force_n and n.max() > 0.9 * spec.max_force_n
        assert t.max() <= spec.friction_coefficient * spec.max_force_n + 1e-12


def test_frictionless_push_has_one_component_per_probe() -> None:
    """mu = 0 in push mode: only the normal input could act, so the action has K entries."""
    env = make("sphere")
    assert env.action_space.shape == (env.task.n_probes,)
    assert make("sphere", **{"probes.friction_coefficient": 0.2}).action_space.shape == (
        3 * env.task.n_probes,
    )


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_goals_are_reachable_with_their_own_forces(scenario: str) -> None:
    """Holding the goal's action from rest reaches the goal well inside the success threshold."""
    env = make(scenario)
    env.reset(seed=11)
    goal_action = env.batch.goal_action[0].astype(np.float32)
    steps = int(np.ceil(env.task.scene.goal.settle_time_s / env.task.scene.simulation.control_dt_s))
    for _ in range(steps):
        _, _, _, _, info = env.step(goal_action)
    assert info["is_success"]
    assert info["goal_error_m"] < 0.2 * env.task.scene.goal.success_threshold_m


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_goals_need_the_agent(scenario: str) -> None:
    """Across seeds the goal is mostly not met at rest: the zero action does not solve the task."""
    env = make(scenario)
    failures = [not env.reset(seed=s)[1]["is_success"] for s in range(10)]
    assert sum(failures) >= 8


def test_markers_are_spread_free_and_deterministic() -> None:
    """Farthest-point markers: distinct, free, reproducible; 0 takes all free vertices; too many refused."""
    task = make().task
    model, goal = task.model, task.scene.goal
    assert np.array_equal(task.markers, marker_vertices(model, goal, "x"))
    assert np.unique(task.markers).size == task.n_markers == goal.markers
    assert not model.pinned[task.markers].any()
    rest = model.rest_positions[task.markers]
    gaps = np.linalg.norm(rest[:, None] - rest[None], axis=-1) + np.eye(task.n_markers)
    assert gaps.min() > 0.3 * model.bounding_radius  # spread out, not clustered
    assert make(**{"goal.markers": 0}).task.n_markers == int((~model.pinned).sum())
    with pytest.raises(
        SceneError, match=r"\[goal\] markers = 500: out of range for this mesh; allowed 0..139"
    ):
        make(**{"goal.markers": 500})


def test_fixed_probe_sites() -> None:
    """placement = fixed: each probe sits at the free vertex in its direction, every episode."""
    env = make(**{"probes.placement": "fixed", "probes.directions": [[1, 0, 0], [0, 0, 1]]})
    rest = env.task.model.rest_positions
    for seed in range(3):
        env.reset(seed=seed)
        sites = env.batch.sites[0]
        assert rest[sites[0]][0] == pytest.approx(rest[:, 0].max())
        assert rest[sites[1]][2] == pytest.approx(rest[:, 2].max())


def test_sampled_sites_are_distinct_and_in_the_region() -> None:
    """Sampled sites lie in the normal cone of the region, are distinct and apart when the region allows."""
    env = make(**{"probes.count": 3})
    cos_limit = np.cos(np.radians(env.task.scene.probes.region_angle_deg))
    for seed in range(10):
        env.reset(seed=seed)
        sites = env.batch.sites[0]
        assert np.unique(sites).size == 3
        assert (env.task.normals[sites] @ np.array([0.0, 0.0, 1.0]) >= cos_limit - 1e-9).all()
        rest = env.task.model.rest_positions[sites]
        gaps = np.linalg.norm(rest[:, None] - rest[None], axis=-1) + np.eye(3)
        assert gaps.min() > env.task.scene.probes.patch_radius_m
