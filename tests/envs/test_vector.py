"""The native vector env: B batched envs equal B single envs; Gymnasium's vector contract; per-env outcomes.

Bit-identical, not round-off: env ``b`` of the batch draws from the same stream (``seed + b``) in the
same order as a single env, the kernel runs the same arithmetic in the same order whatever the
batch size or layout, and the task's NumPy reductions run along each env's own row.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import cavity_env  # noqa: F401  (registers the ids)
from cavity_env.envs import core
from cavity_env.envs.vector import CavityReachVectorEnv

SHORT = {"episode.max_steps": 4}
"""Four-step episodes: a few steps cover several resets."""

HUGE_FORCE = {"probes.max_force_n": 1e6, "goal.force_fraction_range": [0.0, 0.0], "goal.min_goal_m": 0.0}
"""Goals at rest; a full push of 1 MN tears the mesh apart, 1e-7 of it (0.1 N) is gentle."""


def make_native(num_envs: int, **kwargs: Any) -> CavityReachVectorEnv:
    """The native vector env through make_vec's vector entry point (SAME_STEP unless told otherwise)."""
    kwargs.setdefault("autoreset_mode", AutoresetMode.SAME_STEP)
    env = gym.make_vec("CavityReach-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(env, CavityReachVectorEnv)
    return env


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """Recursive bitwise equality of nested dicts/tuples/arrays, dtypes included (key order aside)."""
    if isinstance(a, tuple | list):
        assert isinstance(b, tuple | list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (where, set(a) ^ set(b))
        for key in a:
            assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif a is None:
        assert b is None, where
    else:
        x, y = np.asarray(a), np.asarray(b)
        assert x.dtype == y.dtype and x.shape == y.shape, (where, x.dtype, y.dtype, x.shape, y.shape)
        assert x.tobytes() == y.tobytes(), (where, x, y)


@pytest.mark.parametrize("scenario", ["sphere", "stomach"])
def test_native_envs_equal_single_envs_bit_for_bit(scenario: str) -> None:
    """Seeds s..s+B-1: observations, rewards, terminations, truncations and infos equal B single envs."""
    seed, n, steps = 11, 3, 10
    vec = make_native(n, scenario=scenario, **SHORT)
    singles = [gym.make("CavityReach-v0", scenario=scenario, **SHORT) for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    single_obs = [env.reset(seed=seed + b)[0] for b, env in enumerate(singles)]
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, (steps, *vec.action_space.shape))
    ends = 0
    for a in actions.astype(np.float32):
        for b, o in enumerate(single_obs):
            assert all(obs[k][b].tobytes() == o[k].tobytes() for k in o)
        obs, reward, terminated, truncated, infos = vec.step(a)
        for b, env in enumerate(singles):
            o, r, te, tr, info = env.step(a[b])
            assert (r, te, tr) == (reward[b], terminated[b], truncated[b])
            if te or tr:  # same-step autoreset: the step's result is in final_obs / final_info
                ends += 1
                assert all(infos["final_obs"][b][k].tobytes() == o[k].tobytes() for k in o)
                assert all(info[k] == infos["final_info"][k][b] for k in core.INFO_KEYS)
                o, _ = env.reset()
            else:
                assert all(info[k] == infos[k][b] for k in core.INFO_KEYS)
            single_obs[b] = o
    assert ends == n * (steps // SHORT["episode.max_steps"])


def test_native_equals_sync_vector_env_same_step_including_infos() -> None:
    """Everything returned, info masks, final_obs and final_info included, equals Gymnasium's SyncVectorEnv.

    An unstable env ends its episode early, so episodes end at different steps in the batch.
    """
    n = 3
    kwargs = {**HUGE_FORCE, **SHORT}
    vec = make_native(n, **kwargs)
    sync = gym.make_vec(
        "CavityReach-v0",
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        **kwargs,
    )
    assert vec.observation_space == sync.observation_space and vec.action_space == sync.action_space
    assert_same(vec.reset(seed=3), sync.reset(seed=3))
    actions = np.random.default_rng(1).uniform(0.0, 1e-7, (10, n, 2)).astype(np.float32)
    actions[1, 1] = 1.0  # env 1 diverges at step 1, ending its episodes at steps 2, 6, 10
    ended = []
    for a in actions:
        out = vec.step(a)
        assert_same(out, sync.step(a))
        ended.append(out[2] | out[3])
    assert np.array(ended).sum(axis=0).tolist() == [2, 3, 2]


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED])
def test_native_equals_sync_vector_env_in_next_step_and_disabled_modes(mode: AutoresetMode) -> None:
    """NEXT_STEP (the default) and DISABLED (with reset_mask resets) equal Gymnasium's SyncVectorEnv,
    info masks included, with an env that diverges and episodes that end at different steps."""
    n = 3
    kwargs = {**HUGE_FORCE, **SHORT}
    vec = make_native(n, autoreset_mode=mode, **kwargs)
    assert vec.autoreset_mode is mode and vec.metadata["autoreset_mode"] is mode
    sync = gym.make_vec(
        "CavityReach-v0",
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        **kwargs,
    )
    assert_same(vec.reset(seed=3), sync.reset(seed=3))
    actions = np.random.default_rng(1).uniform(0.0, 1e-7, (12, n, 2)).astype(np.float32)
    actions[1, 1] = 1.0  # env 1 diverges at step 1
    ends = 0
    for a in actions:
        out = vec.step(a)
        assert_same(out, sync.step(a))
        done = out[2] | out[3]
        ends += int(done.sum())
        if mode is AutoresetMode.DISABLED and done.any():
            assert_same(vec.reset(options={"reset_mask": done}), sync.reset(options={"reset_mask": done}))
    assert ends >= 4


def test_next_step_is_the_default_and_disabled_refuses_ended_envs() -> None:
    """make_vec without a mode gives NEXT_STEP, as Gymnasium's own vector envs; DISABLED raises
    ResetNeeded for an ended env until reset_mask resets it, and the refused step changes nothing."""
    vec = gym.make_vec("CavityReach-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.autoreset_mode is AutoresetMode.NEXT_STEP
    off = make_native(2, autoreset_mode="Disabled", **SHORT)
    off.reset(seed=0)
    zero = np.zeros((2, 2), dtype=np.float32)
    for _ in range(4):
        *_, truncated, _ = off.step(zero)
    assert truncated.all()
    before = off.batch.physics.x.copy()
    with pytest.raises(gym.error.ResetNeeded, match="ended"):
        off.step(zero)
    assert np.array_equal(off.batch.physics.x, before) and off.elapsed_steps.tolist() == [4, 4]
    off.reset(options={"reset_mask": np.array([True, True])})
    off.step(zero)
    with pytest.raises(ValueError, match="autoreset_mode"):
        make_native(1, autoreset_mode="sometimes")


def test_spaces_dtypes_and_autoreset_contract() -> None:
    """Batched spaces, float32 finite observations inside them, (B,) results, SAME_STEP autoreset."""
    n = 4
    vec = make_native(n, **SHORT)
    assert vec.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert vec.observation_space == batch_space(vec.single_observation_space, n)
    assert vec.action_space == batch_space(vec.single_action_space, n)
    assert vec.action_space.shape == (n, 2) and vec.action_space.dtype == np.float32
    obs, info = vec.reset(seed=0)
    assert obs in vec.observation_space and all(info[f"_{k}"].all() for k in core.RESET_INFO_KEYS)
    vec.action_space.seed(0)
    for t in range(1, 9):
        before = vec.batch.obs.copy()
        obs, reward, terminated, truncated, infos = vec.step(vec.action_space.sample())
        assert obs in vec.observation_space
        assert all(v.dtype == np.float32 and np.isfinite(v).all() for v in obs.values())
        assert reward.shape == terminated.shape == truncated.shape == (n,) and reward.dtype == np.float64
        assert terminated.dtype == truncated.dtype == np.bool_ and not terminated.any()
        assert truncated.all() == (t % 4 == 0) and truncated.any() == (t % 4 == 0)
        if truncated.all():
            assert infos["_final_obs"].all() and infos["_final_info"].all()
            final = infos["final_obs"]
            assert final.dtype == object and all(f in vec.single_observation_space for f in final)
            assert not np.array_equal(final[0]["observation"], before[0])  # the step's, not the last
            assert all(infos["final_info"][f"_{k}"].all() for k in core.INFO_KEYS)
            assert (vec.elapsed_steps == 0).all() and np.all(obs["achieved_goal"] == 0.0)  # at rest
            # every env was reset: the top level holds reset info only (as SyncVectorEnv gives it)
            assert infos["_is_success"].all() and "reward_effort" not in infos
        else:
            assert "final_obs" not in infos and "final_info" not in infos
            assert all(infos[f"_{k}"].all() for k in core.INFO_KEYS)


def test_gymnasium_vector_wrappers_work_on_top() -> None:
    """RecordEpisodeStatistics counts per-env episodes; DictInfoToList gives the single env's info dicts."""
    from gymnasium.wrappers.vector import DictInfoToList, RecordEpisodeStatistics

    vec = RecordEpisodeStatistics(make_native(2, **SHORT))
    vec.reset(seed=0)
    zero = np.zeros((2, 2), dtype=np.float32)
    for _ in range(4):
        *_, infos = vec.step(zero)
    assert infos["_episode"].all() and infos["episode"]["l"].tolist() == [4, 4]
    listed = DictInfoToList(make_native(2))
    listed.reset(seed=0)
    *_, infos_list = listed.step(zero)
    single = gym.make("CavityReach-v0")
    single.reset(seed=1)
    assert infos_list[1] == single.step(zero[1])[4]


def test_make_vec_arguments_time_limits_and_overrides() -> None:
    """make_vec passes num_envs, the scenario, dotted overrides and max_episode_steps (an outer limit)."""
    vec = gym.make_vec("CavityReach-v0", num_envs=2, scenario="stomach", **{"reward.effort_weight": 0.2})
    assert isinstance(vec, CavityReachVectorEnv)  # the vector entry point is the default mode
    assert vec.num_envs == 2 and vec.task.scene.name == "stomach"
    assert vec.task.scene.reward.effort_weight == 0.2
    assert vec.max_episode_steps == vec.task.scene.episode.max_steps
    assert vec.spec is not None and vec.spec.id == "CavityReach-v0"
    assert make_native(1, max_episode_steps=3).max_episode_steps == 3
    assert make_native(1, max_episode_steps=10**6).max_episode_steps == 25  # the scene's limit still holds
    assert make_native(1, **{"episode.max_steps": 60}).max_episode_steps == 60


def test_time_limits_are_per_env() -> None:
    """An env reset through reset_mask mid-episode truncates that many steps after the others."""
    vec = make_native(3, **SHORT)
    vec.reset(seed=0)
    zero = np.zeros((3, 2), dtype=np.float32)
    vec.step(zero)
    sites = vec.batch.sites.copy()
    vec.reset(seed=[None, 40, None], options={"reset_mask": np.array([False, True, False])})
    assert vec.elapsed_steps.tolist() == [1, 0, 1]
    assert np.array_equal(vec.batch.sites[[0, 2]], sites[[0, 2]])
    truncations = [vec.step(zero)[3].tolist() for _ in range(4)]
    assert truncations == [[False] * 3, [False] * 3, [True, False, True], [False, True, False]]
    assert vec.env_np_random_seed[1] == 40


def test_seeding_is_per_env_and_reproducible() -> None:
    """reset(seed=s) gives env b the stream of s + b; repeated, a list, or None behave as single envs do."""
    vec = make_native(3)
    obs_a, _ = vec.reset(seed=7)
    assert vec.env_np_random_seed == (7, 8, 9)
    goals = obs_a["desired_goal"]
    assert len({g.tobytes() for g in goals}) == 3  # per-env goals and sites
    assert len({s.tobytes() for s in vec.batch.sites}) == 3
    obs_b, _ = vec.reset(seed=[7, 8, 9])
    assert_same(obs_a, obs_b)
    obs_c, _ = vec.reset()  # continues each env's stream, as env.reset() does
    single = gym.make("CavityReach-v0")
    single.reset(seed=8)
    assert single.reset()[0]["desired_goal"].tobytes() == obs_c["desired_goal"][1].tobytes()
    fresh = make_native(3)
    fresh.reset()
    assert len({g.tobytes() for g in fresh.reset()[0]["desired_goal"]}) == 3
    with pytest.raises(ValueError, match="a list of 2 seeds for num_envs = 3"):
        vec.reset(seed=[1, 2])


def test_one_unstable_env_leaves_the_others_untouched() -> None:
    """Env 1 diverging ends only its episode; envs 0 and 2 step exactly as in a run where it did not."""
    n, steps = 3, 5
    gentle = np.random.default_rng(2).uniform(0.0, 1e-7, (steps, n, 2)).astype(np.float32)
    violent = gentle.copy()
    violent[2, 1] = 1.0  # 1 MN on env 1 at step 2
    runs = []
    for actions in (gentle, violent):
        vec = make_native(n, **HUGE_FORCE)
        vec.reset(seed=0)
        states, results = [], []
        for a in actions:
            _, reward, terminated, truncated, infos = vec.step(a)
            states.append((vec.batch.physics.x.copy(), vec.batch.physics.v.copy(), vec.batch.obs.copy()))
            results.append((reward, terminated, truncated, infos))
        runs.append((states, results))
    (calm_states, calm_results), (states, results) = runs
    for t in range(steps):
        for calm, wild in zip(calm_states[t], states[t], strict=True):
            assert calm[[0, 2]].tobytes() == wild[[0, 2]].tobytes()
        for calm, wild in zip(calm_results[t][:3], results[t][:3], strict=True):
            assert calm[[0, 2]].tobytes() == wild[[0, 2]].tobytes()
    _, terminated, truncated, infos = results[2]
    assert terminated.tolist() == [False, True, False] and not truncated.any()
    assert infos["_final_info"].tolist() == [False, True, False] and infos["final_info"]["unstable"][1]
    assert infos["final_info"]["reward_unstable"][1] == -10.0
    assert np.isfinite(infos["final_obs"][1]["observation"]).all()
    assert not vec.batch.unstable.any() and vec.elapsed_steps.tolist() == [5, 2, 5]  # env 1 restarted
    assert not any(r[1].any() for i, r in enumerate(calm_results))


def test_errors_are_clear() -> None:
    """Stepping before reset, bad actions, batch sizes, render modes and reset masks are refused."""
    vec = make_native(2)
    zero = np.zeros((2, 2), dtype=np.float32)
    with pytest.raises(gym.error.ResetNeeded, match=r"envs \[0, 1\] have not been reset"):
        vec.step(zero)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\), expected \(2, 2\)"):
        vec.step(np.zeros(2, dtype=np.float32))
    bad = zero.copy()
    bad[1, 0] = np.inf
    with pytest.raises(ValueError, match=r"action\[1, 0\]"):
        vec.step(bad)
    vec.step(zero)  # nothing changed: the next valid step works
    with pytest.raises(ValueError, match="num_envs: 0 must be an int >= 1"):
        CavityReachVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="renders 'rgb_array' only"):
        CavityReachVectorEnv(num_envs=1, render_mode="human")
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="at least one env"):
        vec.reset(options={"reset_mask": np.zeros(2, dtype=bool)})
    with pytest.raises(ValueError, match="render_envs"):
        CavityReachVectorEnv(num_envs=2, render_envs=[2])


def test_render_first_or_all_envs_as_the_single_env_draws_them() -> None:
    """rgb_array frames of every env (default, one per env as Gymnasium's vector wrappers expect) or of
    the first env equal the single envs' frames; vector RecordVideo works with its defaults."""
    vec = make_native(2, render_mode="rgb_array", render_width=64, render_height=48, render_envs="first")
    vec.reset(seed=4)
    action = np.full((2, 2), 0.8, dtype=np.float32)
    vec.step(action)
    frames = vec.render()
    assert frames is not None and len(frames) == 1 and frames[0].shape == (48, 64, 3)
    every = make_native(2, render_mode="rgb_array", render_width=64, render_height=48)
    every.reset(seed=4)
    every.step(action)
    both = every.render()
    assert both is not None and len(both) == 2 and np.array_equal(both[0], frames[0])
    single = gym.make("CavityReach-v0", render_mode="rgb_array", render_width=64, render_height=48)
    single.reset(seed=5)
    single.step(action[1])
    assert np.array_equal(single.render(), both[1])
    vec.close()
    vec.close()  # twice is fine


def test_gymnasium_vector_observation_wrappers_and_record_video(tmp_path: Any) -> None:
    """FlattenObservation, NormalizeObservation and FilterObservation (which need NEXT_STEP) and
    RecordVideo with its default render_envs run on the native env in its default mode."""
    from gymnasium.wrappers.vector import (
        FilterObservation,
        FlattenObservation,
        NormalizeObservation,
        RecordVideo,
    )

    zero = np.zeros((2, 2), dtype=np.float32)
    native = {"num_envs": 2, "vectorization_mode": "vector_entry_point", "overrides": SHORT}
    flat = NormalizeObservation(FlattenObservation(gym.make_vec("CavityReach-v0", **native)))
    obs, _ = flat.reset(seed=0)
    assert obs.shape == (2, flat.single_observation_space.shape[0]) and np.isfinite(obs).all()
    for _ in range(5):
        obs, *_ = flat.step(zero)
    assert np.isfinite(obs).all()
    picked = FilterObservation(gym.make_vec("CavityReach-v0", **native), ["observation"])
    assert set(picked.reset(seed=0)[0]) == {"observation"}
    video = RecordVideo(
        gym.make_vec("CavityReach-v0", render_mode="rgb_array", render_width=64, render_height=48, **native),
        str(tmp_path / "video"),
        episode_trigger=lambda episode: True,
    )
    video.reset(seed=0)
    for _ in range(5):
        video.step(zero)
    video.close()
    assert list((tmp_path / "video").glob("*.mp4"))
