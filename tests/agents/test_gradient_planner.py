"""The gradient planners: the reach planner's action -> force map is the env's and its plan reaches a goal
the env made; the tool planner reaches sphere_tool goals from the observation alone, by the true
gradient of its objective."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from agents.gradient_planner import (  # noqa: E402
    GradientPlanner,
    ToolGradientPlanner,
    ToolPlan,
    action_to_forces,
    drive_to,
)
from agents.tool_expert import decode_tool_sites  # noqa: E402
from cavity_env.envs import CavityReachEnv, load_task  # noqa: E402
from cavity_env.envs.tool_reach import CavityToolReachEnv  # noqa: E402
from cavity_env.physics import probes as physics_probes  # noqa: E402


@pytest.mark.parametrize(
    "overrides",
    [{}, {"probes.friction_coefficient": 0.5}, {"probes.mode": "grasp", "probes.friction_coefficient": 0.3}],
)
def test_action_map_equals_the_envs(overrides: dict[str, object]) -> None:
    task = CavityReachEnv("sphere", overrides=overrides).task
    rng = np.random.default_rng(0)
    frames = physics_probes.contact_frames(task.normals, task.candidates[None, : task.n_probes])
    for _ in range(20):
        action = rng.uniform(-1.0, 1.0, task.action_dim) * rng.choice([0.5, 1.0])
        want = task.probe_forces(frames, action[None])[0]
        got = action_to_forces(task, torch.as_tensor(frames[0]), torch.as_tensor(action)).numpy()
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)


def test_plan_reaches_the_goal_of_a_short_settling() -> None:
    """With a 0.05 s settling (25 RK4 steps) the planned action's settled error is far below the
    success threshold, and the plan is what the goal was made with, to that error."""
    env = CavityReachEnv("sphere", overrides={"goal.settle_time_s": 0.05})
    obs, _ = env.reset(seed=0)
    plan = GradientPlanner(env.task).plan(obs["observation"], obs["desired_goal"])
    assert plan.predicted_error_m < 0.05 * env.task.scene.goal.success_threshold_m
    assert np.all(np.abs(plan.action) <= 1.0)
    np.testing.assert_allclose(plan.action, env.batch.goal_action[0], atol=0.05)


# -- the tool task -----------------------------------------------------------------------------------
# A 0.04 s goal settling (20 RK4 steps: the tool slid in over 10, held for 10) keeps each plan to a few
# seconds; the planner settles the same recipe, so what holds here holds at the scene's 0.5 s.
TOOL_OVERRIDES: dict[str, object] = {"goal.settle_time_s": 0.04}
TOOL_SEEDS = (0, 1)


@pytest.fixture(scope="module")
def tool_plans() -> dict[int, tuple[ToolPlan, dict[str, np.ndarray]]]:
    """Plans of seeded sphere_tool episodes made with the env's hidden goal configuration poisoned."""
    env = CavityToolReachEnv("sphere_tool", overrides=TOOL_OVERRIDES)
    planner = ToolGradientPlanner(load_task(env.task.scene))
    plans = {}
    for seed in TOOL_SEEDS:
        obs, _ = env.reset(seed=seed)
        env.batch.goal_position[:] = np.nan  # a planner that read it would plan NaN
        plans[seed] = (planner.plan(obs["observation"], obs["desired_goal"]), obs)
    return plans


def test_tool_plan_reaches_the_goal_in_the_env(
    tool_plans: dict[int, tuple[ToolPlan, dict[str, np.ndarray]]],
) -> None:
    """Each plan settles within a tenth of its goal's success bound, and the env, driven to the planned
    tip at up to max speed and held there, ends the episode on the goal (the env's own criterion)."""
    env = CavityToolReachEnv("sphere_tool", overrides=TOOL_OVERRIDES)
    task = env.task
    for seed, (plan, first) in tool_plans.items():
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs["observation"], first["observation"])
        assert np.array_equal(plan.sites, env.batch.sites[0])
        bound = min(0.5e-3, 0.25 * float(task.goal_size_m(obs["desired_goal"])))
        assert plan.predicted_error_m < 0.1 * bound
        info: dict[str, object] = {}
        for _ in range(task.scene.episode.max_steps):
            action = drive_to(task, obs["observation"], plan.tip_position)
            assert np.all(np.abs(action) <= 1.0)
            obs, _, terminated, _, info = env.step(action)
            assert not terminated and not info["unsafe_force"]
        assert info["is_success"], (seed, info["goal_error_m"])


def test_tool_plan_acts_from_the_observation(
    tool_plans: dict[int, tuple[ToolPlan, dict[str, np.ndarray]]],
) -> None:
    """The plan made with the hidden goal tip positions poisoned is the plan made without poisoning."""
    env = CavityToolReachEnv("sphere_tool", overrides=TOOL_OVERRIDES)
    obs, _ = env.reset(seed=0)
    plan = ToolGradientPlanner(load_task(env.task.scene)).plan(obs["observation"], obs["desired_goal"])
    poisoned = tool_plans[0][0]
    np.testing.assert_array_equal(plan.tip_position, poisoned.tip_position)
    assert plan.evaluations == poisoned.evaluations and np.isfinite(plan.tip_position).all()


def test_tool_objective_gradient_matches_central_differences() -> None:
    """The autograd gradient of the settled marker error with respect to the held tip (float64, tool
    and plane contact active) agrees with central differences of the same objective."""
    overrides = {"goal.settle_time_s": 0.02, "tools.goal_depth_range_m": [0.003, 0.004]}
    env = CavityToolReachEnv("sphere_tool", overrides=overrides)
    obs, _ = env.reset(seed=0)
    planner = ToolGradientPlanner(env.task)
    sites = decode_tool_sites(env.task, obs["observation"])
    rest, normals = env.task.geometry.rest_positions, env.task.normals
    touch = torch.as_tensor(rest[sites] + normals[sites] * env.task.tools.radius_m)
    desired = torch.as_tensor(np.asarray(obs["desired_goal"], np.float64))
    tips0 = planner.first_guess(sites, obs["desired_goal"]) + np.array([[2e-4, -1e-4, 3e-4]])
    tips = torch.tensor(tips0, requires_grad=True)
    (grad,) = torch.autograd.grad(planner.settled_error(tips, touch, desired), [tips])
    h = 1e-7
    numeric = np.zeros(3)
    with torch.no_grad():
        for i in range(3):
            step = np.zeros((1, 3))
            step[0, i] = h
            up = float(planner.settled_error(torch.as_tensor(tips0 + step), touch, desired))
            down = float(planner.settled_error(torch.as_tensor(tips0 - step), touch, desired))
            numeric[i] = (up - down) / (2 * h)
    assert np.linalg.norm(grad.numpy()[0]) > 1.0  # the contact moves the surface: a real gradient
    np.testing.assert_allclose(grad.numpy()[0], numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())
