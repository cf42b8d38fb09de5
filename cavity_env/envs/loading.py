"""The task of a scene by its kind: ``reach`` (force probes) or ``tool_reach`` (rigid tools).

Here, above both task modules, so that neither imports the other: :mod:`cavity_env.envs.tools` builds on
:mod:`cavity_env.envs.task`, and only this dispatch needs both.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from cavity_env.envs.task import GoalTask, Task, check_kind
from cavity_env.envs.tools import ToolTask
from cavity_env.scene import Scene, build_scene, load_scene


def load_task(
    scenario: str | os.PathLike[str] | Scene,
    overrides: Mapping[str, Any] | None = None,
    kind: str | None = None,
) -> Any:
    """The task of a scene (name, path or :class:`Scene`) with overrides: a :class:`Task` for a
    ``reach`` scene, a :class:`~cavity_env.envs.tools.ToolTask` for a ``tool_reach`` one. ``kind``
    refuses any other kind, naming the env that runs it."""
    scene = scenario if isinstance(scenario, Scene) else load_scene(scenario, overrides)
    if isinstance(scenario, Scene) and overrides:
        raise ValueError("overrides apply to a scene name or path, not to a Scene object")
    if kind is not None:
        check_kind(scene, kind)
    return task_class(scene).from_built(build_scene(scene))


def task_class(scene: Scene) -> type[GoalTask]:
    """The task class of a scene's kind (an experiment scene is refused, saying how to run it)."""
    if scene.kind == "tool_reach":
        return ToolTask
    check_kind(scene, "reach")
    return Task
