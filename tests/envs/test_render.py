"""Headless rendering: deterministic RGB frames showing mesh, goals and probe forces; video recording."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cavity_env  # noqa: F401  (registers the ids)
from cavity_env.envs import render

from .conftest import SCENARIOS, make


def _has(frame: np.ndarray, rgb: np.ndarray, tol: int = 12) -> int:
    """How many pixels are within ``tol`` of the colour ``rgb`` (0..1)."""
    target = np.round(rgb * 255).astype(int)
    return int((np.abs(frame.astype(int) - target).max(axis=-1) <= tol).sum())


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
    assert _has(first, render.ARROW, tol=30) == 0  # no force yet
    env.step(np.ones(env.action_space.shape, dtype=np.float32))
    pushed = env.render()
    assert _has(pushed, render.ARROW, tol=30) > 10
    assert not np.array_equal(first, pushed)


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
