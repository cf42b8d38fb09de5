"""Scene layer: frozen scene dataclasses, strict TOML loading, scene -> (mesh, model)."""

from cavity_env.scene.build import BuiltScene, build_mesh, build_model, build_scene, pinned_vertices
from cavity_env.scene.load import (
    DEFAULT_SCENARIO,
    list_scenarios,
    load_scene,
    parse_scene,
    resolve_scenario,
    scenario_dir,
    shipped_dir,
)
from cavity_env.scene.schema import SceneError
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
    "SupportSpec",
    "build_mesh",
    "build_model",
    "build_scene",
    "list_scenarios",
    "load_scene",
    "parse_scene",
    "pinned_vertices",
    "resolve_scenario",
    "scenario_dir",
    "shipped_dir",
]
