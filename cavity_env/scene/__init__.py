"""Scene layer: frozen scene dataclasses, strict TOML loading, scene -> (mesh, model).

Modules: :mod:`~cavity_env.scene.strict` (the strict loader and ``--set`` parser, shared with the
training config), :mod:`~cavity_env.scene.spec` (the scene schema), :mod:`~cavity_env.scene.load`
(finding, loading and cross-checking scenes), :mod:`~cavity_env.scene.build` (scene -> mesh and model),
:mod:`~cavity_env.scene.docs` (``scenarios/README.md``). ``cavity_env.scene.schema`` is the strict
loader's old name, kept as a re-export.
"""

from cavity_env.scene.build import BuiltScene, build_mesh, build_model, build_scene, pinned_vertices
from cavity_env.scene.errors import SceneError
from cavity_env.scene.load import (
    DEFAULT_SCENARIO,
    list_scenarios,
    load_scene,
    parse_scene,
    resolve_scenario,
    scenario_dir,
    shipped_dir,
)
from cavity_env.scene.spec import (
    EpisodeSpec,
    GoalSpec,
    MaterialSpec,
    MeshSpec,
    PressSpec,
    ProbeSpec,
    RewardSpec,
    Scene,
    SimulationSpec,
    SupportSpec,
)
from cavity_env.scene.strict import StrictError, parse_sets

__all__ = [
    "DEFAULT_SCENARIO",
    "BuiltScene",
    "EpisodeSpec",
    "GoalSpec",
    "MaterialSpec",
    "MeshSpec",
    "PressSpec",
    "ProbeSpec",
    "RewardSpec",
    "Scene",
    "SceneError",
    "SimulationSpec",
    "StrictError",
    "SupportSpec",
    "build_mesh",
    "build_model",
    "build_scene",
    "list_scenarios",
    "load_scene",
    "parse_scene",
    "parse_sets",
    "pinned_vertices",
    "resolve_scenario",
    "scenario_dir",
    "shipped_dir",
]
