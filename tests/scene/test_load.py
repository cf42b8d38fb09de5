"""Scene lookup, TOML parsing, dotted overrides and the cross-field checks of load_scene."""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cavity_env.mesh import PRIMITIVES
from cavity_env.scene import (
    DEFAULT_SCENARIO,
    MeshSpec,
    Scene,
    SceneError,
    list_scenarios,
    load_scene,
    parse_scene,
    resolve_scenario,
    scenario_dir,
)


@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_scenario_loads(name: str) -> None:
    """Each scenarios/*.toml is valid, by name and by path, and records where it came from."""
    scene = load_scene(name)
    path = scenario_dir() / f"{name}.toml"
    assert isinstance(scene, Scene)
    assert scene.source == str(path)
    assert load_scene(path) == scene
    assert load_scene(str(path)) == scene


def test_shipped_scenarios_include_the_default() -> None:
    """The default scene exists, and load_scene() with no argument is it."""
    assert {DEFAULT_SCENARIO, "press_sphere"} <= set(list_scenarios())
    assert load_scene() == load_scene(DEFAULT_SCENARIO)


def test_control_period_is_derived() -> None:
    """control_dt_s = dt_s * substeps, a property rather than a stored key."""
    scene = load_scene("sphere")
    assert scene.simulation.control_dt_s == pytest.approx(0.002 * 10)
    assert load_scene("sphere", {"simulation.substeps": 4}).simulation.control_dt_s == pytest.approx(0.008)
    assert "control_dt_s" not in {f.name for f in dataclasses.fields(type(scene.simulation))}


def test_empty_file_is_the_defaults(scene_file: Callable[..., Path]) -> None:
    """Every key is optional."""
    path = scene_file("")
    assert load_scene(path) == dataclasses.replace(Scene(), source=str(path))


def test_loaded_scene_is_frozen() -> None:
    """Assignment into a loaded scene raises."""
    scene = load_scene("sphere")
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.material.ks = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.simulation = scene.simulation  # type: ignore[misc]


def test_missing_file_names_it(tmp_path: Path) -> None:
    """A path that does not exist is refused by name."""
    path = tmp_path / "missing.toml"
    with pytest.raises(SceneError, match=rf"scene file '{path}' does not exist"):
        load_scene(path)


def test_unknown_scenario_lists_the_available_ones() -> None:
    """A mistyped name is refused with every available name."""
    with pytest.raises(SceneError) as info:
        load_scene("spehre")
    message = str(info.value)
    assert "unknown scenario 'spehre'" in message
    assert "available: " + ", ".join(list_scenarios()) in message


def test_scenario_folder_from_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """$CAVITY_ENV_SCENARIOS redirects name lookup; an unknown name lists that folder."""
    (tmp_path / "organ.toml").write_text('name = "organ"\n')
    monkeypatch.setenv("CAVITY_ENV_SCENARIOS", str(tmp_path))
    assert list_scenarios() == ["organ"]
    assert resolve_scenario("organ") == tmp_path / "organ.toml"
    assert load_scene("organ").name == "organ"
    with pytest.raises(SceneError, match=r"unknown scenario 'sphere'; available: organ$"):
        load_scene("sphere")


@pytest.mark.parametrize(
    "text",
    ["[material\nks = 1.0\n", "[material]\nks = \n", "[material]\nks = 1.0\nks = 2.0\n", "name = 'a\n"],
)
def test_invalid_toml_syntax(refused: Callable[..., str], text: str) -> None:
    """tomllib's message (with where it failed) comes with the file name."""
    refused(text, "not valid TOML", "(at ")


def test_non_utf8_file_is_invalid_toml(tmp_path: Path) -> None:
    """A Latin-1 file is refused as a SceneError naming it (it escaped as UnicodeDecodeError)."""
    path = tmp_path / "latin1.toml"
    path.write_bytes("name = 'caf\u00e9'\n".encode("latin-1"))
    with pytest.raises(SceneError, match=rf"^{path}: not valid TOML: not UTF-8 text"):
        load_scene(path)


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        (
            '[probes]\nplacement = "fixed"\ncount = 2\n',
            ("[probes] directions: 0 given", "placement = 'fixed' needs one per probe (count = 2)"),
        ),
        (
            '[probes]\nplacement = "fixed"\ncount = 2\ndirections = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]\n',
            ("[probes] directions: 3 given", "(count = 2)"),
        ),
        ("[support]\ndirection = [0, 0, 0]\n", ("[support] direction = [0.0, 0.0, 0.0]", "non-zero vector")),
        ("[probes]\nregion_direction = [0.0, 0.0, 0.0]\n", ("[probes] region_direction", "non-zero")),
        (
            '[probes]\nplacement = "fixed"\ncount = 2\ndirections = [[0, 0, 1], [0, 0, 0]]\n',
            ("[probes] directions[1] = [0.0, 0.0, 0.0]", "must be a non-zero vector"),
        ),
        ("[press]\ndirection = [0.0, 0.0, 0.0]\n", ("[press] direction = [0.0, 0.0, 0.0]", "non-zero")),
        ("[press]\npatch_direction = [0.0, 0.0, 0.0]\n", ("[press] patch_direction", "non-zero")),
        (
            '[support]\npin = "indices"\n',
            ("[support] indices: empty", "pin = 'indices' needs at least one vertex"),
        ),
        (
            "[goal]\nforce_fraction_range = [0.9, 0.2]\n",
            ("[goal] force_fraction_range = [0.9, 0.2]", "the low end exceeds the high end"),
        ),
        (
            "[press]\npress_s = 6.0\nduration_s = 6.0\n",
            ("[press] press_s = 6.0", "must be shorter than duration_s = 6.0"),
        ),
        ("[press]\npress_s = 7.0\n", ("[press] press_s = 7.0", "duration_s = 6.0")),
        (
            "[mesh.params]\nradius = 0.05\n",
            ("[mesh.params]", "unknown key(s) radius", "'icosphere'", "allowed keys: subdivisions, radius_m"),
        ),
        (
            '[mesh]\nprimitive = "tube"\n[mesh.params]\nsubdivisions = 2\n',
            ("[mesh.params] unknown key(s) subdivisions", "'tube'", "radius_m, length_m, segments"),
        ),
        (
            '[simulation]\nintegrator = "rk4"\n[simulation.options]\nrtol = 1e-3\n',
            ("[simulation.options]", "integrator 'rk4'", "unknown option(s) ['rtol']", "allowed: none"),
        ),
    ],
)
def test_cross_field_errors(refused: Callable[..., str], text: str, parts: tuple[str, ...]) -> None:
    """What a single key's range cannot express: counts, zero vectors, orderings, sub-table keys."""
    refused(text, *parts)


def test_source_key_is_refused_in_a_file_and_in_an_override(refused: Callable[..., str]) -> None:
    """`source` is set by the loader, so a file cannot lie about where it came from."""
    refused('source = "elsewhere.toml"\n', "top level", "'source' is set by the loader")
    refused("", "'source' is set by the loader", overrides={"source": "x"})


def test_valid_override_is_applied_and_converted() -> None:
    """Dotted keys set values in the file's tables; an int for a float becomes a float."""
    scene = load_scene("sphere", {"material.ks": 80, "simulation.substeps": 4, "mesh.params.radius_m": 0.04})
    assert scene.material.ks == 80.0 and isinstance(scene.material.ks, float)
    assert scene.simulation.substeps == 4
    assert scene.mesh.params == {"subdivisions": 2, "radius_m": 0.04}
    assert scene.material.kd == load_scene("sphere").material.kd  # the rest of the file is kept
    assert load_scene("sphere").material.ks == 50.0  # the file itself is untouched


def test_override_creates_a_missing_table() -> None:
    """An override may add a table the file lacks, filled with defaults."""
    scene = load_scene("sphere", {"press.force_n": 0.2})
    assert scene.press is not None and scene.press.force_n == 0.2
    assert scene.press.duration_s == 6.0


@pytest.mark.parametrize(
    ("key", "value", "file_line"),
    [
        ("material.ks", -1.0, "[material]\nks = -1.0\n"),
        ("material.ks", "1e6", '[material]\nks = "1e6"\n'),
        ("material.kss", 1.0, "[material]\nkss = 1.0\n"),
        ("simulation.integrator", "verlet", '[simulation]\nintegrator = "verlet"\n'),
        ("support.direction", [0.0, 1.0], "[support]\ndirection = [0.0, 1.0]\n"),
        ("material.ks", float("nan"), "[material]\nks = nan\n"),
        ("mesh.params.radius", 0.05, "[mesh.params]\nradius = 0.05\n"),
    ],
)
def test_override_is_validated_exactly_like_the_file(
    scene_file: Callable[..., Path], key: str, value: Any, file_line: str
) -> None:
    """An override refused gives the message the same value written in the file gives."""
    path = scene_file("")
    with pytest.raises(SceneError) as by_override:
        load_scene(path, {key: value})
    with pytest.raises(SceneError) as by_file:
        load_scene(scene_file(file_line, name="bad.toml"))
    from_file = str(by_file.value).replace("bad.toml", "scene.toml")
    assert str(by_override.value) == f"{from_file} (set by the override {key!r} = {value!r})"
    assert str(path) in str(by_override.value)


def test_an_error_the_file_causes_does_not_blame_an_override(scene_file: Callable[..., Path]) -> None:
    """A bad value in the file is reported as the file's, whatever unrelated override is given."""
    path = scene_file('[material]\nks = "stiff"\n')
    with pytest.raises(SceneError) as err:
        load_scene(path, {"material.kd": 0.1, "goal.markers": 4})
    assert "[material] ks = 'stiff'" in str(err.value) and "override" not in str(err.value)


def test_a_cross_field_error_names_the_override_behind_it(refused: Callable[..., str]) -> None:
    refused(
        "",
        "[goal] force_fraction_range = [0.9, 0.1]: the low end exceeds the high end",
        "(set by the override 'goal.force_fraction_range' = [0.9, 0.1])",
        overrides={"goal.force_fraction_range": [0.9, 0.1]},
    )


def test_override_into_a_value_is_refused(refused: Callable[..., str]) -> None:
    """'material.ks.x' cannot turn the number ks into a table."""
    refused(
        "[material]\nks = 50.0\n",
        "override 'material.ks.x'",
        "'ks' is a value",
        overrides={"material.ks.x": 1},
    )


@pytest.mark.parametrize("dotted", ["material..ks", ".ks", "material."])
def test_malformed_override_key_is_refused(refused: Callable[..., str], dotted: str) -> None:
    """An empty part in a dotted key is refused by name."""
    refused("", f"override {dotted!r}", "not a dotted key", overrides={dotted: 1.0})


def test_parse_scene_takes_a_dict() -> None:
    """parse_scene validates a raw table as load_scene does, under a caller-given source."""
    raw = tomllib.loads((scenario_dir() / "sphere.toml").read_text())
    assert parse_scene(raw, source=str(scenario_dir() / "sphere.toml")) == load_scene("sphere")
    with pytest.raises(SceneError, match=r"^<mine>: \[material\] ks = -1.0"):
        parse_scene({"material": {"ks": -1.0}}, source="<mine>")


def test_primitive_choices_match_the_mesh_layer() -> None:
    """The schema's Literal of primitives is exactly the mesh layer's registry."""
    hint = typing.get_type_hints(MeshSpec)["primitive"]
    assert set(typing.get_args(hint)) == set(PRIMITIVES)


DIRECTION_KEYS = (
    ("support", "direction"),
    ("probes", "region_direction"),
    ("press", "direction"),
    ("press", "patch_direction"),
)


@pytest.mark.parametrize(("table", "key"), DIRECTION_KEYS)
@pytest.mark.parametrize(
    ("given", "unit"),
    [
        ([0.0, 0.0, -1e200], (0.0, 0.0, -1.0)),
        ([1e-300, 0.0, 0.0], (1.0, 0.0, 0.0)),
        ([0, 3, 4], (0, 0.6, 0.8)),
    ],
)
def test_directions_of_any_finite_length_load_as_unit_vectors(
    table: str, key: str, given: list[float], unit: tuple[float, ...]
) -> None:
    """1e200 overflowed the norm, 1e-300 was refused as zero: both are directions, stored as unit vectors."""
    scene = load_scene("press_sphere", {f"{table}.{key}": given})
    assert getattr(getattr(scene, table), key) == pytest.approx(unit, abs=1e-15)


def test_fixed_probe_directions_load_as_unit_vectors() -> None:
    scene = load_scene(
        "sphere",
        {"probes.placement": "fixed", "probes.directions": [[0.0, 0.0, 1e200], [1e-300, 0.0, 1e-300]]},
    )
    assert scene.probes.directions[0] == (0.0, 0.0, 1.0)
    assert scene.probes.directions[1] == pytest.approx((0.5**0.5, 0.0, 0.5**0.5))


def test_a_zero_direction_set_by_an_override_blames_it(refused: Callable[..., str]) -> None:
    refused(
        "",
        "[press] patch_direction = [0.0, 0.0, 0.0]: must be a non-zero vector",
        "(set by the override 'press.patch_direction' = [0.0, 0.0, 0.0])",
        overrides={"press.patch_direction": [0.0, 0.0, 0.0]},
    )


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        ("[goal]\nsettle_time_s = 1e300\n", ("[goal] settle_time_s = 1e+300", "out of range", "<= 10000")),
        (
            "[goal]\nsettle_time_s = 5000.0\n",
            ("[goal] settle_time_s = 5000.0", "1e+07 physics steps", "allowed: <= 1000000 steps", "<= 500 s"),
        ),
        (
            "[simulation]\ndt_s = 1e-300\n",
            ("[goal] settle_time_s = 1.0", "needs 1e+300 physics steps", "allowed: <= 1000000 steps"),
        ),
        ("[press]\nduration_s = 1e300\n", ("[press] duration_s = 1e+300", "out of range")),
        (
            "[simulation]\ndt_s = 1e-5\n[goal]\nsettle_time_s = 1e-3\n[press]\nduration_s = 5000.0\n",
            ("[press] duration_s = 5000.0", "5e+08 physics steps", "allowed: <= 100000000 steps"),
        ),
        (
            "[press]\nrecord_every_s = 1e-9\n",
            ("[press] record_every_s = 1e-09", "6e+09 samples", "allowed: <= 1000000 samples"),
        ),
    ],
)
def test_step_counts_are_bounded_at_load(
    refused: Callable[..., str], text: str, parts: tuple[str, ...]
) -> None:
    """settle_time_s / dt_s overflowed an integer in the env; now the key and the allowed range are named."""
    refused(text, *parts)


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        (
            "[reward]\ngoal_distance_weight = 1e7\n",
            ("[reward] goal_distance_weight = 10000000.0", "<= 1e+06"),
        ),
        ("[reward]\neffort_weight = 1e300\n", ("[reward] effort_weight", "allowed: >= 0 and <= 1e+06")),
        ("[reward]\nsuccess_bonus = 2e6\n", ("[reward] success_bonus", "<= 1e+06")),
        ("[goal]\nsuccess_threshold_m = 1e-300\n", ("[goal] success_threshold_m = 1e-300", ">= 1e-09")),
        ("[goal]\nsuccess_threshold_m = 5e-324\n", ("[goal] success_threshold_m = 5e-324", "out of range")),
    ],
)
def test_reward_weights_and_threshold_are_bounded(
    refused: Callable[..., str], text: str, parts: tuple[str, ...]
) -> None:
    """A subnormal threshold divided rewards to inf; weights are bounded so rewards stay finite."""
    refused(text, *parts)


def test_integrator_option_of_the_wrong_type_names_its_key(refused: Callable[..., str]) -> None:
    """rtol = "x" failed inside the integrator with a TypeError that named no key."""
    text = '[simulation]\nintegrator = "adaptive_rk"\n[simulation.options]\nrtol = "x"\n'
    refused(text, "[simulation.options] rtol = 'x': must be a number")
    text = '[simulation]\nintegrator = "implicit_euler"\n[simulation.options]\nmax_iter = 2.5\n'
    refused(text, "[simulation.options] max_iter = 2.5: must be an integer")
    text = '[simulation]\nintegrator = "adaptive_rk"\n[simulation.options]\nrtol = -1.0\n'
    refused(text, "[simulation.options]", "rtol = -1.0 is out of range")
    refused(
        '[simulation]\nintegrator = "adaptive_rk"\n',
        "[simulation.options] rtol = True: must be a number",
        "(set by the override 'simulation.options.rtol' = True)",
        overrides={"simulation.options.rtol": True},
    )


def test_integrator_options_are_stored_as_their_types() -> None:
    scene = load_scene(
        "sphere", {"simulation.integrator": "adaptive_rk", "simulation.options.rtol": np.float32(1e-4)}
    )
    assert type(scene.simulation.options["rtol"]) is float


@pytest.mark.parametrize("name", ["../x", "a/b", "..", "", "with space", "x" * 65, "caf\u00e9", "/abs"])
def test_scene_name_is_a_safe_identifier(refused: Callable[..., str], name: str) -> None:
    """The name names output files: '../x' wrote outside --out; now only letters, digits, _ and -."""
    refused(f"name = {name!r}\n", f"name = {name!r}: not allowed", "[A-Za-z0-9_-]{1,64}")


def test_unknown_mesh_params_are_refused_with_a_mesh_file_too(refused: Callable[..., str]) -> None:
    """They were silently ignored when [mesh] file was set."""
    refused(
        '[mesh]\nfile = "organ.obj"\n[mesh.params]\nradius = 0.05\n',
        "[mesh.params] unknown key(s) radius",
        "a mesh file ([mesh] file = 'organ.obj') takes none",
    )


def test_all_defaults_load_and_build() -> None:
    """parse_scene({}) is a valid scene: the default patch radius was below the default mesh's minimum."""
    from cavity_env.envs.task import Task
    from cavity_env.scene import build_scene

    built = build_scene(parse_scene({}))
    Task.from_built(built)  # the env's own checks (patch radius, markers, probe region) pass


def test_a_scene_file_of_only_a_name_makes_an_env(scene_file: Callable[..., Path]) -> None:
    import gymnasium as gym

    import cavity_env  # noqa: F401  (registers CavityReach-v0)

    env = gym.make("CavityReach-v0", scenario=str(scene_file('name = "x"\n')))
    try:
        obs, _ = env.reset(seed=0)
        obs, reward, *_ = env.step(env.action_space.sample())
        assert np.isfinite(reward) and all(np.isfinite(v).all() for v in obs.values())
    finally:
        env.close()
