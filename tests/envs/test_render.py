"""Headless rendering: deterministic RGB frames showing mesh, goals, markers, probe forces and an overlay;
the compiled rasteriser's primitives; video recording."""

from __future__ import annotations

import copy
import importlib.util
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cavity_env  # noqa: F401  (registers the ids)
from cavity_env.envs import CavityReachEnv, raster, render
from cavity_env.envs.core import Batch

from .conftest import SCENARIOS, make


def _has(frame: np.ndarray, rgb: np.ndarray, tol: int = 12) -> int:
    """How many pixels are within ``tol`` of the colour ``rgb`` (0..1)."""
    return int(_near(frame, rgb, tol).sum())


def _near(frame: np.ndarray, rgb: np.ndarray, tol: int = 12) -> np.ndarray:
    """Mask (H, W) of the pixels within ``tol`` of the colour ``rgb`` (0..1)."""
    target = np.round(np.asarray(rgb) * 255).astype(int)
    return np.asarray(np.abs(frame.astype(int) - target).max(axis=-1) <= tol)


def _pixel(frame: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The pixel under screen point (px x, px y, ...)."""
    return frame[int(np.floor(point[1])), int(np.floor(point[0]))]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_rgb_array_frames_are_deterministic_and_show_the_scene(scenario: str) -> None:
    """(H, W, 3) uint8, identical for identical states; mesh, goal markers and force arrows all visible."""
    env = make(scenario, render_mode="rgb_array", render_width=200, render_height=160)
    env.reset(seed=0)
    first = env.render()
    assert first is not None and first.shape == (160, 200, 3) and first.dtype == np.uint8
    assert np.array_equal(first, env.render())
    background = _has(first, render.BACKGROUND, tol=2)
    assert 0.2 * first.size / 3 < background < 0.95 * first.size / 3  # the body covers part of the frame
    assert _has(first, render.GOAL, tol=30) + _has(first, render.GOAL_INSIDE, tol=30) > 0
    assert _has(first, render.MARKER, tol=30) > 0
    scene_rows = slice(0, 160 - env._renderer.legend_height)  # the legend shows a red arrow
    assert env._renderer.legend_height > 0
    assert _has(first[scene_rows], render.ARROW, tol=30) == 0  # no force yet
    env.step(np.ones(env.action_space.shape, dtype=np.float32))
    pushed = env.render()
    assert _has(pushed[scene_rows], render.ARROW, tol=30) > 10
    assert not np.array_equal(first, pushed)


def test_same_state_same_bytes_across_renderers_and_envs() -> None:
    """A fresh env and a fresh renderer given the same seeded state draw the same bytes."""
    frames = []
    for _ in range(2):
        env = make("stomach", render_mode="rgb_array", render_width=120, render_height=90)
        env.reset(seed=3)
        env.step(np.full(env.action_space.shape, 0.6, dtype=np.float32))
        frames.append(env.render())
        frames.append(render.Renderer(env.task, 120, 90).draw(env.batch, 0, step=1))
    assert all(f is not None and f.shape == (90, 120, 3) and f.dtype == np.uint8 for f in frames)
    assert all(np.array_equal(frames[0], f) for f in frames[1:])


def _offset_goal(env: CavityReachEnv, renderer: render.Renderer) -> tuple[Batch, int, np.ndarray]:
    """A copy of the env's batch at rest whose frontmost marker has a goal moved right and towards the
    camera (so it is visible and away from its marker); that marker's index and goal position (m)."""
    batch = copy.deepcopy(env.batch)
    task = renderer.task
    rest = task.model.rest_positions.astype(np.float64)
    m = int(np.argmax(renderer.project(rest[task.markers])[:, 2]))
    right, forward = renderer.basis[0], renderer.basis[2]
    offset = 0.3 * renderer.radius * right + 0.25 * renderer.radius * forward
    desired = np.zeros(task.goal_dim, dtype=np.float32)
    desired[3 * m : 3 * m + 3] = offset / task.length_scale_m
    batch.desired[0] = desired
    batch.achieved[0] = 0.0
    return batch, m, rest[task.markers[m]] + offset


def test_marker_goal_and_line_are_drawn_where_the_points_project() -> None:
    """The marker's disc at its projected vertex, the goal's ring around its projected position, the
    line between them at the midpoint; marks are sized as fractions of the frame."""
    env = make("sphere", render_mode="rgb_array")
    env.reset(seed=0)
    renderer = render.Renderer(env.task, 320, 320)
    batch, m, goal = _offset_goal(env, renderer)
    frame = renderer.draw(batch, 0)
    marker = renderer.project(renderer.task.model.rest_positions[renderer.task.markers[m]].astype(float))
    target = renderer.project(goal)
    assert np.linalg.norm(target[:2] - marker[:2]) > 20  # far enough apart to tell the marks apart
    assert np.abs(_pixel(frame, marker).astype(int) - np.round(render.MARKER * 255)).max() <= 2
    ring = renderer.px["goal"] - 0.5 * renderer.px["ring"]
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        on_ring = target[:2] + ring * np.array([dx, dy])
        assert np.abs(_pixel(frame, on_ring).astype(int) - np.round(render.GOAL * 255)).max() <= 40
    centre = _pixel(frame, target)  # a ring: its centre shows the line or what lies behind, not green
    assert np.abs(centre.astype(int) - np.round(render.GOAL * 255)).max() > 40
    midpoint = 0.5 * (marker + target)
    assert np.abs(_pixel(frame, midpoint).astype(int) - np.round(render.LINK * 255)).max() <= 40
    assert renderer.px["marker"] == pytest.approx(render.MARKER_RADIUS * 320)
    assert render.Renderer(env.task, 640, 480).px["goal"] == pytest.approx(render.GOAL_RADIUS * 480)


def test_a_goal_on_the_far_side_is_hidden() -> None:
    """A goal behind the body (deeper than INSIDE_GAP) draws no ring."""
    env = make("sphere", render_mode="rgb_array")
    env.reset(seed=0)
    renderer = render.Renderer(env.task, 320, 320)
    batch, m, _ = _offset_goal(env, renderer)
    task = renderer.task
    rest = task.model.rest_positions.astype(np.float64)
    back = -1.5 * renderer.radius * renderer.basis[2]  # straight through the body, away from the camera
    batch.desired[0, 3 * m : 3 * m + 3] = back / task.length_scale_m
    frame = renderer.draw(batch, 0)
    target = renderer.project(rest[task.markers[m]] + back)
    ring = renderer.px["goal"] - 0.5 * renderer.px["ring"]
    on_ring = target[:2] + np.array([ring, 0.0])
    for colour in (render.GOAL, render.GOAL_INSIDE):
        assert np.abs(_pixel(frame, on_ring).astype(int) - np.round(colour * 255)).max() > 20


def test_overlay_reports_the_goal_error_and_the_step_only_when_given() -> None:
    """The overlay's text follows the goal error (mm) and shows the step only when draw gets one."""
    env = make("sphere", render_mode="rgb_array")
    env.reset(seed=0)
    renderer = render.Renderer(env.task, 320, 320)
    batch, _, _ = _offset_goal(env, renderer)
    error_mm = 1e3 * float(renderer.task.goal_error_m(batch.achieved[0], batch.desired[0]))
    assert renderer.overlay_lines(batch, 0) == [f"goal error {error_mm:.2f} mm"]
    assert renderer.overlay_lines(batch, 0, step=7) == [f"goal error {error_mm:.2f} mm", "step 7"]
    far = renderer.draw(batch, 0)
    batch.achieved[0] = batch.desired[0]  # reached: error 0
    assert renderer.overlay_lines(batch, 0) == ["goal error 0.00 mm"]
    near = renderer.draw(batch, 0)
    box = (slice(0, 16), slice(0, 120))  # the overlay's panel, top left
    assert not np.array_equal(far[box], near[box])
    assert _has(near[box], render.GOAL, tol=40) > 10  # a reached goal's error is green
    assert _has(far[box], render.GOAL, tol=40) == 0
    stepped = renderer.draw(batch, 0, step=12)
    changed = np.flatnonzero(np.any(stepped != near, axis=(1, 2)))
    assert changed.size and changed.max() < 40  # only the overlay's rows changed
    assert not np.array_equal(stepped, renderer.draw(batch, 0, step=13))
    batch.unstable[0] = True
    assert renderer.overlay_lines(batch, 0, step=12)[-1] == "unstable"


def test_overlay_text_shortens_on_a_narrow_frame() -> None:
    """Where ``goal error ... mm`` does not fit, the frame shows the value alone; no legend below 160 px."""
    env = make("sphere", render_mode="rgb_array")
    env.reset(seed=0)
    small = render.Renderer(env.task, 64, 48)
    error_mm = 1e3 * float(env.task.goal_error_m(env.batch.achieved[0], env.batch.desired[0]))
    assert small.overlay_lines(env.batch, 0, step=3) == [f"{error_mm:.2f} mm", "step 3"]
    assert render.Renderer(env.task, 320, 320).overlay_lines(env.batch, 0)[0].startswith("goal error ")
    assert small.legend_height == 0
    assert small.draw(env.batch, 0, step=3).shape == (48, 64, 3)


def test_fill_triangles_is_a_z_buffer() -> None:
    """Pixel centres inside a triangle get its interpolated colour; the nearer of two overlapping
    triangles wins whatever the drawing order; a degenerate triangle draws nothing."""
    screen = np.array(
        [
            [2.0, 2.0, 0.0],
            [14.0, 2.0, 0.0],
            [2.0, 14.0, 0.0],
            [2.0, 2.0, 1.0],
            [14.0, 2.0, 1.0],
            [2.0, 14.0, 1.0],
        ]
    )
    rgb = np.repeat([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], 3, axis=0)
    frames = []
    for order in ([[0, 1, 2], [3, 4, 5]], [[3, 4, 5], [0, 1, 2]]):
        color, depth = np.empty((16, 16, 3)), np.empty((16, 16))
        raster.clear(color, depth, np.zeros(3))
        raster.fill_triangles(screen, np.array(order, dtype=np.int64), rgb, color, depth)
        frames.append(color)
    assert np.array_equal(frames[0], frames[1])
    inside = np.isfinite(depth)
    ys, xs = np.nonzero(inside)
    assert np.all(xs + ys + 1.0 <= 16.0 + 1e-9) and np.all((xs >= 2) & (ys >= 2))  # x + y <= 16 at centres
    assert inside.sum() == sum(1 for x in range(2, 14) for y in range(2, 14) if x + y + 1 <= 16)
    assert np.all(depth[inside] == 1.0) and np.all(frames[0][inside] == [0.0, 1.0, 0.0])
    color, depth = np.empty((16, 16, 3)), np.empty((16, 16))
    raster.clear(color, depth, np.zeros(3))
    flat = np.array([[1.0, 1.0, 0.0], [5.0, 5.0, 0.0], [9.0, 9.0, 0.0]])
    raster.fill_triangles(flat, np.array([[0, 1, 2]]), np.ones((3, 3)), color, depth)
    assert not np.isfinite(depth).any()


def test_capsules_draw_discs_rings_and_lines() -> None:
    """A disc covers about pi r^2 pixels, a ring leaves its centre, a line joins its ends; off-frame
    primitives are clipped."""
    color = np.zeros((40, 40, 3))
    ends = np.array(
        [[10.0, 10.0, 10.0, 10.0], [30.0, 10.0, 30.0, 10.0], [5.0, 30.0, 35.0, 30.0], [-50, -50, -50, -50]]
    )
    radii = np.array([[5.0, -1.0], [5.0, 3.0], [1.0, -1.0], [3.0, -1.0]])
    raster.draw_capsules(color, ends, radii, np.ones((4, 3)))
    disc = color[:20, :20, 0]
    assert abs(disc.sum() - np.pi * 25) < 2.0 and disc[10, 10] == 1.0
    ring = color[:20, 20:, 0]
    assert ring[10, 10] == 0.0 and ring[10, 13] == 1.0 and abs(ring.sum() - np.pi * (25 - 9)) < 2.0
    assert np.all(color[30, 5:35, 0] == 1.0) and color[33, 20, 0] == 0.0


def test_font_covers_the_overlay() -> None:
    """Every glyph is a 9 x 5 mask; text is 6 px per character; an unknown character is an error."""
    assert all(g.shape == (raster.GLYPH_HEIGHT, raster.GLYPH_WIDTH) for g in raster.GLYPHS.values())
    assert all(raster.GLYPHS[c].any() for c in "0123456789abcdefghijklmnopqrstuvwxyz.-:/%")
    assert raster.text_mask("goal error 12.5 mm").shape == (9, 6 * 18 - 1)
    assert raster.text_mask("Step 3", scale=2).shape == (18, 2 * (6 * 6 - 1))
    assert not np.array_equal(raster.text_mask("1.25"), raster.text_mask("1.26"))
    with pytest.raises(ValueError, match="no glyph for"):
        raster.text_mask("µm")


def test_render_without_mode_warns_and_returns_none() -> None:
    """render() on an env made without render_mode says so (Gymnasium's convention) and draws nothing."""
    env = make()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


def test_renderer_refuses_a_tiny_frame() -> None:
    """A frame smaller than 16 px a side is a clear error."""
    with pytest.raises(ValueError, match="each side must be >= 16 pixels"):
        render.Renderer(make().task, 8, 64)


def test_close_is_idempotent() -> None:
    """close() twice is fine, before and after rendering."""
    env = make(render_mode="rgb_array")
    env.close()
    env.reset(seed=0)
    env.render()
    env.close()
    env.close()


@pytest.mark.skipif(importlib.util.find_spec("moviepy") is None, reason="RecordVideo needs moviepy")
def test_record_video_headless(tmp_path: Path) -> None:
    """gymnasium.wrappers.RecordVideo writes an mp4 of an episode with no display."""
    env = gym.make("CavityReach-v0", render_mode="rgb_array", render_width=96, render_height=96)
    folder = tmp_path / "videos"
    env = gym.wrappers.RecordVideo(env, str(folder), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # moviepy/imageio chatter is not ours
        for _ in range(6):
            env.step(env.action_space.sample())
        env.close()
    videos = list(folder.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_far_off_and_non_finite_geometry_draws_nothing_and_does_not_crash() -> None:
    """Triangles off the frame at 1e30 px or with a NaN vertex, and such primitives, leave the frame as
    it was (no int overflow); a huge triangle that covers the frame fills it."""
    color, depth = np.empty((16, 16, 3)), np.empty((16, 16))
    raster.clear(color, depth, np.zeros(3))
    screen = np.array(
        [[1e30, 0.0, 0.0], [1e30, 10.0, 0.0], [2e30, 5.0, 0.0], [np.nan, 1.0, 0.0], [1.0, 9.0, 0.0]]
    )
    raster.fill_triangles(screen, np.array([[0, 1, 2], [3, 1, 4]]), np.ones((5, 3)), color, depth)
    ends = np.array([[1e30, 1e30, 1e30, 1e30], [np.nan, 1.0, 2.0, 3.0], [-1e30, -1e30, -1e30, -1e30]])
    raster.draw_capsules(color, ends, np.array([[3.0, -1.0], [3.0, -1.0], [np.inf, -1.0]]), np.ones((3, 3)))
    assert not color.any()
    raster.fill_triangles(
        np.array([[-1e30, -1e30, 0.0], [1e30, 0.0, 0.0], [0.0, 1e30, 0.0]]),
        np.array([[0, 1, 2]]),
        np.ones((3, 3)),
        color,
        depth,
    )
    assert np.all(color == 1.0)
