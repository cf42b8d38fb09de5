"""The gradient planner's action -> force map is the env's, and its plan reaches a goal the env made."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from agents.gradient_planner import GradientPlanner, action_to_forces  # noqa: E402
from cavity_env.envs import CavityReachEnv  # noqa: E402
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
