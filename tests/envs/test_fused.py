"""The step's compiled twins (cavity_env.envs.fused) equal their NumPy references bit for bit."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from cavity_env.envs import fused
from cavity_env.envs import task as T
from cavity_env.envs.loading import load_task
from cavity_env.physics import Control
from cavity_env.physics import probes as physics_probes


def same(a: Any, b: Any) -> bool:
    """Equal dtype, shape and bytes (so -0.0 differs from 0.0, and NaN equals the same NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def spread(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Random float64 values over many magnitudes, with exact zeros of both signs sprinkled in."""
    x = rng.standard_normal(shape) * 10.0 ** rng.uniform(-6, 2, shape)
    x[rng.random(shape) < 0.05] = 0.0
    x[rng.random(shape) < 0.05] = -0.0
    return x


@pytest.mark.parametrize("n", [0, 1, 3, 7, 8, 9, 16, 24, 127, 128, 129, 200, 256, 1000, 4099])
def test_pairwise_sum_is_numpys(n: int) -> None:
    """NumPy's reduction (identity, then its pairwise sum) reproduced, at every size regime."""
    rng = np.random.default_rng(n)
    for _ in range(20):
        a = spread(rng, (n,)) ** 2
        assert same(0.0 + fused.pairwise_sum(a, 0, n), a.sum())
        rows = spread(rng, (3, n))
        assert same(
            np.array([0.0 + fused.pairwise_sum(r, 0, n) for r in rows]) if n else np.zeros(3), rows.sum(-1)
        )


def test_clip_unit_is_np_clip() -> None:
    """Clip values, flags and the first non-finite index as check_action's NumPy form gives them."""
    rng = np.random.default_rng(0)
    values = np.concatenate([spread(rng, (50, 6)), [[-0.0, 0.0, -1.0, 1.0, -1.5, 2.0]]])
    clipped, flag, bad = fused.clip_unit(values)
    assert bad == -1
    assert same(clipped, np.clip(values, -1.0, 1.0))
    assert same(flag, np.any(np.clip(values, -1.0, 1.0) != values, axis=1))
    values[7, 2], values[9, 0] = np.inf, np.nan
    assert fused.clip_unit(values)[2] == 7 * 6 + 2


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_rows_in_bounds_is_the_numpy_test(dtype: Any) -> None:
    """Finite and within the bound per row; NaN and inf rows fail."""
    rng = np.random.default_rng(1)
    values = (spread(rng, (40, 9)) * 1e5).astype(dtype)
    values[3, 4], values[5, 0], values[6, 8] = np.nan, -np.inf, T.OBS_LIMIT
    with np.errstate(invalid="ignore"):
        expected = np.all(np.abs(values) <= T.OBS_LIMIT, axis=1)
    assert same(T.in_bounds(values), expected)


@pytest.mark.parametrize(("mode", "mu"), [("push", 0.0), ("push", 0.7), ("grasp", 0.3), ("grasp", 0.0)])
def test_probe_step_is_action_to_forces_then_vertex_forces(mode: Any, mu: float) -> None:
    """Forces and per-vertex forces equal the NumPy probe model's, for every mode and P."""
    rng = np.random.default_rng(2)
    b, k, n = 5, 3, 40
    p = physics_probes.components_per_probe(mode, mu)
    normals = rng.standard_normal((n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    frames = physics_probes.contact_frames(normals, rng.integers(0, n, (b, k)))
    weights = rng.random((b, k, n))
    weights /= weights.sum(-1, keepdims=True)
    action = np.clip(spread(rng, (b, k * p)), -1.0, 1.0)
    action[0, :] = -0.0
    forces, f_ext = fused.probe_step(frames, action, weights, mode == "push", 0.8, mu)
    expected = physics_probes.action_to_forces(
        frames, action, mode=mode, max_force_n=0.8, friction_coefficient=mu
    )
    assert same(forces, expected)
    assert same(f_ext, physics_probes.vertex_forces(weights, expected))


@pytest.fixture(
    scope="module", params=[("float64", "threshold"), ("float32", "threshold"), ("float64", "tolerance")]
)
def task(request: Any) -> Any:
    """The sphere's reach task in each model dtype and goal-distance scale, with a success fraction and
    a hold limit."""
    dtype, scale = request.param
    overrides = {
        "simulation.dtype": dtype,
        "reward.goal_distance_scale": scale,
        "goal.success_fraction": 0.5,
        "episode.hold_steps": 3,
    }
    return load_task("sphere", overrides, kind="reach")


def test_reach_observe_is_task_observe(task: Any) -> None:
    """The compiled observation equals Task.observe, in the model's dtype (float32 rounds alike)."""
    rng = np.random.default_rng(3)
    b, n = 4, task.model.n_vertices
    dtype = task.model.float_dtype
    x = (task.model.rest_positions + spread(rng, (b, n, 3)) * 1e-3).astype(dtype)
    v = spread(rng, (b, n, 3)).astype(dtype)
    sites = rng.choice(task.candidates, (b, task.n_probes))
    forces = spread(rng, (b, task.n_probes, 3))
    got = fused.reach_observe(
        x,
        v,
        task.markers,
        task.marker_rest,
        task._observe_scales,
        task.site_positions,
        task.normals,
        sites,
        forces,
        task.scene.probes.max_force_n,
    )
    assert same(got, task.observe(x, v, sites, forces))


def test_reach_evaluate_is_task_evaluate(task: Any) -> None:
    """Error, effort, success, terms, reward, hold and termination equal Task.evaluate's."""
    rng = np.random.default_rng(4)
    b, g, k = 64, task.goal_dim, task.n_probes
    desired = spread(rng, (b, g)).astype(np.float32)
    threshold = task.scene.goal.success_threshold_m / task.length_scale_m
    # near the goal (some inside the threshold, some within the success fraction of its size), or far
    near = desired + (spread(rng, (b, g)) * threshold * rng.uniform(0, 2, (b, 1))).astype(np.float32)
    achieved = np.where(rng.random((b, 1)) < 0.7, near, spread(rng, (b, g))).astype(np.float32)
    desired[:2] = achieved[:2] = (
        0.0  # a goal at rest, reached at rest (HER's relabelling; <= on the fraction)
    )
    forces = spread(rng, (b, k, 3))
    unstable = rng.random(b) < 0.2
    hold = rng.integers(0, 4, b)
    step = T.StepValues(Control(), {"forces": forces})
    batch = type("B", (), {"achieved": achieved, "desired": desired, "hold": hold})()
    got = task.evaluate_step(batch, step, unstable)
    expected = task.evaluate(achieved, desired, forces, unstable, hold)
    assert got.success.any() and not got.success.all() and got.terminated.any()
    assert np.array_equal(got.success[:2], ~unstable[:2])
    for name in ("reward", "success", "goal_error_m", "effort", "hold", "terminated"):
        assert same(getattr(got, name), getattr(expected, name)), name
    assert list(got.terms) == list(expected.terms)
    for name, value in expected.terms.items():
        assert same(got.terms[name], value), name
