"""``CavityToolReach-v0``: the tool task on the shared core - checkers, goals that the tools reach, the
two control modes, the force sensor, the unsafe-force term, the workspace, no tunnelling, batching."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cavity_env
from cavity_env.envs import core
from cavity_env.envs.tool_reach import CavityToolReachEnv, CavityToolReachVectorEnv
from cavity_env.envs.tools import UNSAFE_CAP, ToolTask
from cavity_env.scene import SceneError, load_scene

from .test_vector import assert_same

SCENES = cavity_env.TOOL_SCENES


def drive_to_goal(task: ToolTask, batch: Any) -> np.ndarray:
    """Velocity actions (B, 3 T) that move each tool straight towards its goal configuration."""
    step = task.tools.max_speed_m_s * task.simulator.control_dt_s
    return np.clip((batch.goal_position - batch.tool_position) / step, -1.0, 1.0).reshape(batch.size, -1)


@pytest.mark.parametrize("scenario", SCENES)
def test_checkers_pass_without_warnings_on_every_tool_scene(scenario: str) -> None:
    """Gymnasium's checker (render included) and SB3's (goal env, Python scalars) are clean."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("CavityToolReach-v0", scenario=scenario, render_mode="rgb_array")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True, skip_render_check=False)
        env.close()


def test_every_shipped_tool_scene_is_registered_and_each_id_makes_its_scene() -> None:
    """The tool scenes on disk are exactly TOOL_SCENES, and each id builds its scene's env."""
    from cavity_env.scene import list_scenarios

    shipped = [s for s in list_scenarios() if load_scene(s).kind == "tool_reach"]
    assert sorted(shipped) == sorted(SCENES)
    for scene, env_id in cavity_env.TOOL_IDS.items():
        env = gym.make(env_id)
        assert env.unwrapped.task.scene.name == scene  # type: ignore[attr-defined]
        assert gym.spec(env_id).max_episode_steps is None  # the entry point applies the scene's
        assert env.spec is not None and env.spec.max_episode_steps == load_scene(scene).episode.max_steps
    assert gym.make("CavityToolReach-v0").unwrapped.task.scene.name == "sphere_tool"  # type: ignore[attr-defined]


@pytest.mark.parametrize("scenario", SCENES)
def test_goals_are_reached_by_the_tools_that_made_them_and_not_at_rest(scenario: str) -> None:
    """Moving each tool to its goal configuration and holding it reaches every goal, with forces below
    the safe limit; no goal is already reached at rest (success_fraction), and every env of the batch
    starts with its tools off the surface."""
    task = cavity_env.envs.load_task(scenario, {"tools.control": "velocity"})  # goals: any mode alike
    n = 6
    batch = core.new_batch(task, n)
    info = core.reset(task, batch, list(range(n)), [np.random.default_rng(s) for s in range(n)])
    assert not info["is_success"].any()
    steps = task.scene.episode.max_steps
    for _ in range(steps):
        out = core.step_batch(task, batch, *task.check_action(drive_to_goal(task, batch), batch=n))
        if _ == 0:
            assert (out["tool_force_n"] == 0.0).all()  # the first step is still an approach
    assert out["is_success"].all(), out["goal_error_m"]
    assert not out["unsafe_force"].any() and not out["unstable"].any()
    np.testing.assert_allclose(batch.tool_position, batch.goal_position, atol=1e-12)


def test_velocity_control_moves_the_tool_as_commanded_and_stops_at_the_workspace() -> None:
    """Velocity mode: the tip moves action x max_speed x control period; past the workspace's box it
    stops on the boundary and says so."""
    env = CavityToolReachEnv("sphere_tool")
    env.reset(seed=0)
    task = env.task
    start = env.batch.tool_position[0, 0].copy()
    _, _, _, _, info = env.step(np.array([0.5, -0.25, 1.0], np.float32))
    expected = start + np.array([0.5, -0.25, 1.0]) * task.tools.max_speed_m_s * task.simulator.control_dt_s
    np.testing.assert_allclose(env.batch.tool_position[0, 0], expected, rtol=0, atol=1e-15)
    assert not info["tool_at_limit"]
    for _ in range(200):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert info["tool_at_limit"]
    assert env.batch.tool_position[0, 0, 2] == task.workspace[1, 2]
    assert (env.batch.tool_position[0, 0] <= task.workspace[1]).all()


def test_force_control_settles_on_the_commanded_push_force() -> None:
    """Admittance: holding a push command, the tool advances until the sensed force along its axis
    meets it (steady state within 2 %, at rest); a zero command backs it off (the force falls 20-fold
    within 40 steps, as fast as the wall relaxes)."""
    env = CavityToolReachEnv("stomach_tools")
    env.reset(seed=2)
    task = env.task
    axis = task.frame[0]
    command = 0.6
    for _ in range(150):
        env.step(np.tile([command, 0.0, 0.0], 2).astype(np.float32))
    sensed = env.batch.tool_force[0] @ axis
    np.testing.assert_allclose(sensed, command * task.tools.max_force_n, rtol=0.02)
    assert np.abs(env.batch.tool_velocity[0]).max() < 1e-3 * task.tools.max_speed_m_s
    for _ in range(40):
        env.step(np.zeros(6, np.float32))
    assert np.abs(env.batch.tool_force[0] @ axis).max() < 0.05 * command * task.tools.max_force_n


def test_sensed_force_is_minus_what_the_tools_apply_to_the_surface() -> None:
    """Action = reaction: the force on each tool is minus the sum of the tool-contact forces on the
    vertices, and the sensed force is what the observation reports (over safe_force_n)."""
    env = CavityToolReachEnv("sphere_tool")
    env.reset(seed=4)
    task, batch = env.task, env.batch
    for _ in range(40):
        obs, *_ = env.step(drive_to_goal(task, batch)[0].astype(np.float32))
    control = cavity_env.physics.Control(tool_position=batch.tool_position, tool_velocity=np.zeros((1, 1, 3)))
    contact = task.simulator.sense(batch.physics, control, substeps=1)
    assert np.linalg.norm(batch.tool_force[0, 0]) > 1e-3
    np.testing.assert_allclose(contact.tool_force[0, 0], batch.tool_force[0, 0], rtol=1e-6)
    np.testing.assert_allclose(contact.vertex_force[0].sum(axis=0), -contact.tool_force[0, 0], atol=1e-12)
    layout = cavity_env.envs.observation_layout(task)
    reported = obs["observation"][layout["tool_force"]] * task.tools.safe_force_n
    np.testing.assert_allclose(reported, batch.tool_force[0, 0], rtol=1e-6)


def test_pushing_past_the_safe_force_costs_bounded_reward_and_can_end_the_episode() -> None:
    """A deep push raises unsafe_force and a negative unsafe term of the stated size (capped per tool);
    with terminate_on_unsafe the episode ends there."""
    env = CavityToolReachEnv("sphere_tool", overrides={"tools.safe_force_n": 0.05})
    env.reset(seed=1)
    task = env.task
    inward = -task.normals[env.batch.sites[0, 0]]
    inward = inward / np.abs(inward).max()
    info: dict[str, Any] = {}
    for _ in range(60):
        _, reward, terminated, _, info = env.step(inward.astype(np.float32))
        if info["unsafe_force"]:
            break
    assert info["unsafe_force"] and not terminated
    excess = min((info["tool_force_n"] - 0.05) / 0.05, UNSAFE_CAP)
    assert info["unsafe_excess"] == pytest.approx(excess, rel=1e-12)
    assert info["reward_unsafe_force"] == pytest.approx(-task.scene.reward.unsafe_force_weight * excess)
    assert np.isfinite(reward) and reward == sum(info[f"reward_{n}"] for n in task.reward_names)
    ending = CavityToolReachEnv(
        "sphere_tool", overrides={"tools.safe_force_n": 0.05, "tools.terminate_on_unsafe": True}
    )
    ending.reset(seed=1)
    for _ in range(60):
        _, _, terminated, _, info = ending.step(inward.astype(np.float32))
        if terminated:
            break
    assert terminated and info["unsafe_force"] and not info["unstable"]


def test_compute_reward_equals_the_step_reward_from_its_info() -> None:
    """HER's relabelling: compute_reward(achieved, desired, info) gives the step's reward exactly,
    unsafe-force term included, and only the goal terms from an empty info."""
    env = CavityToolReachEnv("sphere_tool", overrides={"tools.safe_force_n": 0.02})
    obs, _ = env.reset(seed=3)
    task = env.task
    seen_unsafe = False
    for _ in range(30):
        obs, reward, _, _, info = env.step(drive_to_goal(task, env.batch)[0].astype(np.float32) * 1.5)
        again = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert float(again) == reward
        seen_unsafe |= info["unsafe_force"]
    assert seen_unsafe
    bare = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})
    assert float(bare) == pytest.approx(reward - info["reward_effort"] - info["reward_unsafe_force"])


def winding_number(x: np.ndarray, faces: np.ndarray, point: np.ndarray) -> float:
    """How many times the closed surface (vertices x (N, 3), faces (F, 3)) wraps ``point``: 1 inside,
    0 outside (the solid angles of its triangles, Van Oosterom & Strackee 1983, over 4 pi)."""
    a, b, c = (x[faces[:, k]] - point for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
    den = den + np.einsum("ij,ij->i", c, a) * lb
    return float(2.0 * np.arctan2(det, den).sum() / (4.0 * np.pi))


@pytest.mark.parametrize("scenario", SCENES)
def test_a_tool_at_full_speed_never_tunnels_through_the_surface(scenario: str) -> None:
    """Worst case at the shipped step: each tool driven at its top speed (all three components full,
    sqrt(3) x max_speed) into the site whose inward normal is closest to that diagonal, for a whole
    episode: the ball's centre never crosses the deformed membrane (the surface's winding number
    about it stays 0; pushing the surface aside or sliding off is allowed), while it presses in."""
    env = CavityToolReachEnv(scenario)
    task = env.task
    diagonal = np.sign(-task.frame[0] + 1e-9 * np.array([1.0, 2.0, 3.0]))  # into the organ, all full
    inward = -task.normals[task.candidates]
    best = task.candidates[np.argsort(-(inward @ diagonal))[: task.n_tools]]
    env.reset(seed=5, options={"sites": best})
    faces = np.asarray(task.model.faces)
    if task.tools.control == "velocity":
        action = np.tile(diagonal, task.n_tools)
    else:  # full push command along -axis, full speed across it, in the diagonal's sense
        across = np.sign(task.frame[1:] @ diagonal + 1e-12)
        action = np.tile([1.0, *across], task.n_tools)
    deepest = 0.0
    for _ in range(task.scene.episode.max_steps):
        env.step(action.astype(np.float32))
        control = cavity_env.physics.Control(tool_position=env.batch.tool_position)
        depth = task.simulator.sense(env.batch.physics, control, substeps=1).penetration[0]
        deepest = max(deepest, float(depth.max()))
        x = env.batch.physics.x[0].astype(np.float64)
        for tip in env.batch.tool_position[0]:
            assert abs(winding_number(x, faces, tip)) < 0.5
    assert 0.05 * task.tools.radius_m < deepest < task.tools.radius_m


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_native_vector_env_equals_sync_vector_env_with_tools(mode: AutoresetMode) -> None:
    """Observations, rewards, flags and infos (masks, final_obs/final_info) equal Gymnasium's
    SyncVectorEnv over the single env, across resets, bit for bit."""
    n, kwargs = 3, {"scenario": "stomach_tools", "overrides": {"episode.max_steps": 5}}
    vec = gym.make_vec(
        "CavityToolReach-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **kwargs,
    )
    assert isinstance(vec, CavityToolReachVectorEnv)
    sync = gym.make_vec(
        "CavityToolReach-v0",
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        **kwargs,
    )
    assert_same(vec.reset(seed=7), sync.reset(seed=7))
    actions = np.random.default_rng(2).uniform(-1.0, 1.0, (12, n, 6)).astype(np.float32)
    for a in actions:
        assert_same(vec.step(a), sync.step(a))


def test_each_env_refuses_the_other_kind_of_scene_naming_the_right_env() -> None:
    """CavityReach-v0 refuses a tool scene and CavityToolReach-v0 a probe scene, each naming the env to
    use; [tools] in a reach scene is refused at load."""
    with pytest.raises(SceneError, match="CavityToolReach-v0"):
        gym.make("CavityReach-v0", scenario="sphere_tool")
    with pytest.raises(SceneError, match="CavityReach-v0"):
        gym.make("CavityToolReach-v0", scenario="sphere")
    with pytest.raises(SceneError, match="is an experiment"):
        gym.make("CavityToolReach-v0", scenario="press_sphere")
    with pytest.raises(SceneError, match=r"\[tools\]: only a kind = 'tool_reach'"):
        load_scene("sphere_tool", {"kind": "reach"})


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"tools.max_speed_m_s": 50.0}, r"no-tunnelling speed .* allowed: max_speed_m_s <="),
        ({"tools.goal_depth_range_m": [0.008, 0.003]}, "low end exceeds the high end"),
        ({"tools.workspace_margin_m": 0.01}, "outside its workspace"),
        ({"tools.count": 2, "tools.region_angle_deg": 0.01}, "fewer than count"),
        ({"planes.points_m": [[0, 0, 0]]}, "give one normal per point"),
        ({"planes.normals": [[0, 0, 0]], "planes.points_m": [[0, 0, 0]]}, r"\[planes\] normals\[0\]"),
        ({"support.pin": "none"}, r"support = true: needs a pinned cap"),
        ({"tools.count": 9}, r"\[tools\] count"),
    ],
)
def test_tool_scene_errors_name_the_key_and_the_allowed_range(
    overrides: dict[str, Any], message: str
) -> None:
    """Refused at load (or when the env is made), before anything runs, with the key and what is allowed."""
    with pytest.raises(SceneError, match=message):
        CavityToolReachEnv("sphere_tool", overrides=overrides)
