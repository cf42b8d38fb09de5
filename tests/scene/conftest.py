"""Fixtures for the scene tests: real scene files in tmp_path and a check that one is refused."""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

from cavity_env.scene import SceneError, build_scene, load_scene


@pytest.fixture
def scene_file(tmp_path: Path) -> Callable[..., Path]:
    """Write TOML text (dedented) to a file in tmp_path and return its path."""

    def write(text: str, name: str = "scene.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return path

    return write


@pytest.fixture
def refused(scene_file: Callable[..., Path]) -> Callable[..., str]:
    """Load (and optionally build) a scene file; assert SceneError naming the file and every part."""

    def check(text: str, *parts: str, overrides: Mapping[str, Any] | None = None, build: bool = False) -> str:
        path = scene_file(text)
        with pytest.raises(SceneError) as info:
            scene = load_scene(path, overrides)
            if build:
                build_scene(scene)
        message = str(info.value)
        for part in (str(path), *parts):
            assert part in message, f"{part!r} not in {message!r}"
        return message

    return check
