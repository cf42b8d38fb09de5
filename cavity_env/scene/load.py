"""Find and load scene files (strict TOML) into frozen :class:`~cavity_env.scene.spec.Scene` objects.

Scenes are looked up by name in the scenario folder or taken from a path. The folder is
``$CAVITY_ENV_SCENARIOS`` when set, else the scenes shipped inside the package: the repository's
top-level ``scenarios/`` is mapped at build time into the data package ``cavity_env.scenarios``
(``pyproject.toml``), found through the import system like any installed package data. An editable
install or a bare checkout has no such package on disk (setuptools' editable finder does not map
folders without code), so there the same files are read from the checkout's ``scenarios/``.

Dotted overrides (``{"material.ks": 100.0}``) are applied to the raw table before validation, so they
are checked exactly like the file. After the per-key checks of the strict loader come the cross-field
checks (:func:`check_scene`) and the normalisation of every direction to a unit vector.
"""

from __future__ import annotations

import importlib.util
import inspect
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, get_type_hints

from cavity_env.mesh import unit_vector
from cavity_env.scene.errors import SceneError
from cavity_env.scene.spec import (
    MAX_RECORDS,
    MAX_RUN_STEPS,
    MAX_SETTLE_STEPS,
    Scene,
    SimulationSpec,
    Vec3,
)
from cavity_env.scene.strict import apply_overrides, convert, from_dict

DEFAULT_SCENARIO = "sphere"
"""The built-in default scene: a small, fast sphere."""

SCENARIO_DIR_ENV = "CAVITY_ENV_SCENARIOS"


SHIPPED_PACKAGE = "cavity_env.scenarios"
"""The data package that holds the shipped scenes (and ``agents/`` hyper-parameters) in a wheel."""


def shipped_dir() -> Path:
    """The folder of the shipped scenes: the installed data package, else the checkout's ``scenarios/``."""
    # The folder has no __init__.py (numbers only), so it imports as a namespace package, whose
    # importlib.resources view (a MultiplexedPath) has no public path; its spec names the folder.
    spec = importlib.util.find_spec(SHIPPED_PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        return Path(__file__).resolve().parents[2] / "scenarios"
    return Path(next(iter(spec.submodule_search_locations)))


def scenario_dir() -> Path:
    """The folder searched for scene names: ``$CAVITY_ENV_SCENARIOS``, else :func:`shipped_dir`."""
    env = os.environ.get(SCENARIO_DIR_ENV)
    return Path(env) if env else shipped_dir()


def list_scenarios() -> list[str]:
    """Names of the scene files in :func:`scenario_dir`."""
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


def resolve_scenario(name_or_path: str | os.PathLike[str]) -> Path:
    """Path of a scene given by name (``"stomach"``) or by path; clear error if missing."""
    text = os.fspath(name_or_path)
    candidate = Path(text)
    if candidate.suffix == ".toml" or os.sep in text:
        if not candidate.is_file():
            raise SceneError(f"scene file {text!r} does not exist")
        return candidate
    path = scenario_dir() / f"{text}.toml"
    if not path.is_file():
        raise SceneError(f"unknown scenario {text!r}; available: {', '.join(list_scenarios()) or 'none'}")
    return path


def load_scene(
    name_or_path: str | os.PathLike[str] = DEFAULT_SCENARIO, overrides: Mapping[str, Any] | None = None
) -> Scene:
    """Load, override and validate a scene."""
    path = resolve_scenario(name_or_path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path}: not valid TOML: {err}") from err
    except UnicodeDecodeError as err:  # TOML is UTF-8 by definition; tomllib lets this escape
        raise SceneError(f"{path}: not valid TOML: not UTF-8 text ({err})") from err
    return parse_scene(data, source=str(path), overrides=overrides)


def parse_scene(
    data: Mapping[str, Any], *, source: str = "<dict>", overrides: Mapping[str, Any] | None = None
) -> Scene:
    """Validate a raw scene table (as read from TOML) into a :class:`Scene`."""
    overrides = overrides or {}
    try:
        raw = apply_overrides(dict(data), overrides, source=source, error=SceneError)
        if "source" in raw:
            raise SceneError(
                f"{source}: top level: 'source' is set by the loader, not by the file", ["source"]
            )
        scene = from_dict(Scene, raw, source=source, error=SceneError)
        scene = replace(scene, source=source)
        scene = normalise_directions(scene)
        check_scene(scene)
        scene = check_integrator_options(scene)
    except SceneError as err:
        blamed = _override_behind(err, overrides)
        if blamed is None:
            raise
        raise SceneError(f"{err} (set by the override {blamed!r} = {overrides[blamed]!r})", err.keys) from err
    return scene


def _override_behind(err: SceneError, overrides: Mapping[str, Any]) -> str | None:
    """The dotted override that set a key the error blames, if any (the file is not to blame)."""
    for dotted in overrides:
        if any(key == dotted or key.startswith(dotted + ".") for key in err.keys):
            return dotted
    if err.keys:
        return None
    message = str(err)  # an error that names no keys: look for the key in its words
    for dotted in overrides:
        *tables, key = dotted.split(".")
        where = f"[{'.'.join(tables)}]" if tables else "top level:"
        if f"{where} {key} " in message or f"{where} {key}:" in message:
            return dotted
        if where in message and "unknown key" in message and re.search(rf"\b{re.escape(key)}\b", message):
            return dotted
    return None


def _directions(scene: Scene) -> list[tuple[str, str, Vec3]]:
    """(table, key, vector) of every direction the scene gives."""
    probes = scene.probes
    found = [
        ("support", "direction", scene.support.direction),
        ("probes", "region_direction", probes.region_direction),
        *(("probes", f"directions[{i}]", d) for i, d in enumerate(probes.directions)),
    ]
    if scene.press is not None:
        found += [
            ("press", "direction", scene.press.direction),
            ("press", "patch_direction", scene.press.patch_direction),
        ]
    if scene.tools is not None:
        found += [
            ("tools", "axis", scene.tools.axis),
            ("tools", "region_direction", scene.tools.region_direction),
        ]
    found += [("planes", f"normals[{i}]", n) for i, n in enumerate(scene.planes.normals)]
    return found


def normalise_directions(scene: Scene) -> Scene:
    """The scene with every direction as a unit vector; a zero vector is refused, naming its key.

    :func:`cavity_env.mesh.unit_vector` scales by the largest component first, so ``[0, 0, -1e200]``
    (whose plain norm overflows) and ``[1e-300, 0, 0]`` (whose squared norm underflows) are accepted.
    """
    units: dict[tuple[str, str], Vec3] = {}
    for table, key, vec in _directions(scene):
        try:
            units[table, key] = unit_vector(vec)
        except ValueError as err:
            raise SceneError(
                f"{scene.source}: [{table}] {key} = {list(vec)}: {err}", [f"{table}.{key.split('[')[0]}"]
            ) from err
    probes = replace(
        scene.probes,
        region_direction=units["probes", "region_direction"],
        directions=tuple(units["probes", f"directions[{i}]"] for i in range(len(scene.probes.directions))),
    )
    press = scene.press
    if press is not None:
        press = replace(
            press, direction=units["press", "direction"], patch_direction=units["press", "patch_direction"]
        )
    support = replace(scene.support, direction=units["support", "direction"])
    tools = scene.tools
    if tools is not None:
        tools = replace(
            tools, axis=units["tools", "axis"], region_direction=units["tools", "region_direction"]
        )
    normals = tuple(units["planes", f"normals[{i}]"] for i in range(len(scene.planes.normals)))
    planes = replace(scene.planes, normals=normals)
    return replace(scene, support=support, probes=probes, press=press, tools=tools, planes=planes)


def _check_steps(src: str, table: str, key: str, duration_s: float, dt_s: float, limit: int) -> None:
    """Refuse ``[table] key = duration_s`` when it needs more than ``limit`` physics steps of ``dt_s``."""
    steps = duration_s / dt_s
    if not steps <= limit:
        raise SceneError(
            f"{src}: [{table}] {key} = {duration_s!r}: needs {steps:.3g} physics steps of dt_s = {dt_s:g} s;"
            f" allowed: <= {limit} steps, i.e. {key} <= {limit * dt_s:.6g} s at this step",
            [f"{table}.{key}", "simulation.dt_s"],
        )


def check_step_counts(scene: Scene) -> None:
    """Refuse durations that need more physics steps (or samples) than a run may take, naming the key.

    Called at load with the file's ``dt_s`` and again by ``build_scene`` once a preset has chosen its
    step; the counts are ratios of floats, so a tiny ``dt_s`` gives ``inf`` here, never an overflow.
    """
    src, dt = scene.source, scene.simulation.dt_s
    _check_steps(src, "goal", "settle_time_s", scene.goal.settle_time_s, dt, MAX_SETTLE_STEPS)
    _check_steps(src, "episode", "start_settle_s", scene.episode.start_settle_s, dt, MAX_SETTLE_STEPS)
    press = scene.press
    if press is None:
        return
    _check_steps(src, "press", "duration_s", press.duration_s, dt, MAX_RUN_STEPS)
    records = press.duration_s / press.record_every_s
    if not records <= MAX_RECORDS:
        raise SceneError(
            f"{src}: [press] record_every_s = {press.record_every_s!r}: gives {records:.3g} samples over"
            f" duration_s = {press.duration_s:g} s; allowed: <= {MAX_RECORDS} samples, i.e. record_every_s"
            f" >= {press.duration_s / MAX_RECORDS:.6g} s",
            ["press.record_every_s", "press.duration_s"],
        )


def _check_range(src: str, table: str, key: str, pair: tuple[float, float]) -> None:
    """Refuse a ``[lo, hi]`` range whose low end exceeds its high end."""
    lo, hi = pair
    if lo > hi:
        raise SceneError(
            f"{src}: [{table}] {key} = {[lo, hi]}: the low end exceeds the high end", [f"{table}.{key}"]
        )


def check_contact(scene: Scene) -> None:
    """Cross-field checks of ``[tools]`` and ``[planes]``: which kinds take tools, matching plane lists,
    a support plane with a support to lie under."""
    src, tools, planes = scene.source, scene.tools, scene.planes
    if scene.kind == "tool_reach" and tools is None:
        raise SceneError(f"{src}: top level: kind = 'tool_reach' needs a [tools] table", ("kind",))
    if scene.kind != "tool_reach" and tools is not None:
        raise SceneError(
            f"{src}: [tools]: only a kind = 'tool_reach' scene (`CavityToolReach-v0`) has tools; this one is"
            f" kind = {scene.kind!r}",
            ("tools", "kind"),
        )
    if len(planes.points_m) != len(planes.normals):
        raise SceneError(
            f"{src}: [planes] points_m and normals: {len(planes.points_m)} points and {len(planes.normals)}"
            " normals; give one normal per point",
            ("planes.points_m", "planes.normals"),
        )
    if planes.support and scene.support.pin not in ("cap", "both_ends"):
        raise SceneError(
            f"{src}: [planes] support = true: needs a pinned cap to lie under ([support] pin = 'cap' or"
            f" 'both_ends'), got pin = {scene.support.pin!r}",
            ("planes.support", "support.pin"),
        )
    if tools is not None:
        _check_range(src, "tools", "goal_depth_range_m", tools.goal_depth_range_m)
        _check_range(src, "tools", "standoff_range_m", tools.standoff_range_m)


def check_scene(scene: Scene) -> None:
    """Cross-field checks that a single key's range cannot express."""
    if scene.kind == "experiment" and scene.press is None:
        raise SceneError(f"{scene.source}: top level: kind = 'experiment' needs a [press] table", ("kind",))
    check_contact(scene)
    src = scene.source
    probes = scene.probes
    if probes.placement == "fixed" and len(probes.directions) != probes.count:
        raise SceneError(
            f"{src}: [probes] directions: {len(probes.directions)} given, placement = 'fixed' needs one per"
            f" probe (count = {probes.count})",
            ["probes.directions", "probes.count", "probes.placement"],
        )
    if scene.support.pin == "indices" and not scene.support.indices:
        raise SceneError(
            f"{src}: [support] indices: empty, but pin = 'indices' needs at least one vertex",
            ["support.indices", "support.pin"],
        )
    _check_range(src, "goal", "force_fraction_range", scene.goal.force_fraction_range)
    if scene.episode.start_settle_s > 0.0 and scene.kind != "reach":
        raise SceneError(
            f"{src}: [episode] start_settle_s = {scene.episode.start_settle_s:g}: a settled start is for"
            f" kind = 'reach' scenes (this one is {scene.kind!r}); set it to 0",
            ["episode.start_settle_s", "kind"],
        )
    if scene.kind == "reach" and scene.goal.min_goal_m > 0.0 and scene.goal.force_fraction_range[1] == 0.0:
        raise SceneError(
            f"{src}: [goal] min_goal_m = {scene.goal.min_goal_m:g}: no goal can reach it,"
            " force_fraction_range = [0, 0] leaves every goal at rest; set min_goal_m = 0 or allow goal"
            " forces",
            ["goal.min_goal_m", "goal.force_fraction_range"],
        )
    if scene.reward.goal_distance_scale == "tolerance" and not (
        scene.goal.success_fraction > 0.0 and scene.goal.min_goal_m > 0.0
    ):
        raise SceneError(
            f"{src}: [reward] goal_distance_scale = 'tolerance': a goal's tolerance needs [goal]"
            f" success_fraction > 0 and min_goal_m > 0 (they are {scene.goal.success_fraction:g} and"
            f" {scene.goal.min_goal_m:g}); set them or use 'threshold'",
            ["reward.goal_distance_scale", "goal.success_fraction", "goal.min_goal_m"],
        )
    if scene.press is not None and not scene.press.press_s < scene.press.duration_s:
        raise SceneError(
            f"{src}: [press] press_s = {scene.press.press_s}: must be shorter than duration_s ="
            f" {scene.press.duration_s}",
            ["press.press_s", "press.duration_s"],
        )
    check_step_counts(scene)
    from cavity_env.mesh import PRIMITIVES

    # Checked with a mesh file too: a key no primitive knows would be silently ignored there.
    allowed = list(inspect.signature(PRIMITIVES[scene.mesh.primitive]).parameters)
    unknown = sorted(set(scene.mesh.params) - set(allowed))
    if unknown:
        shown = ", ".join(unknown)
        if scene.mesh.file:
            raise SceneError(
                f"{src}: [mesh.params] unknown key(s) {shown}: [mesh.params] holds the parameters of the"
                f" primitive {scene.mesh.primitive!r} ({', '.join(allowed)}), and a mesh file ([mesh] file ="
                f" {scene.mesh.file!r}) takes none; scale it with [mesh] scale",
                [f"mesh.params.{k}" for k in unknown],
            )
        raise SceneError(
            f"{src}: [mesh.params] unknown key(s) {shown} for primitive"
            f" {scene.mesh.primitive!r}; allowed keys: {', '.join(allowed)}",
            [f"mesh.params.{k}" for k in unknown],
        )


def _option_hints(sim: SimulationSpec) -> dict[str, Any]:
    """The annotated type of each option of the scene's integrator (its factory's parameters)."""
    from cavity_env.physics.integrators import INTEGRATORS

    info = INTEGRATORS.get(sim.integrator)
    if info is None:
        return {}
    factory = info.factory
    try:
        hints = get_type_hints(factory.__init__ if inspect.isclass(factory) else factory)  # type: ignore[misc]
    except (NameError, TypeError):  # an annotation that does not resolve: leave the types to physics
        return {}
    return {name: hints[name] for name in info.options if name in hints}


def check_integrator_options(scene: Scene) -> Scene:
    """The scene with its ``[simulation.options]`` typed and accepted by the integrator, else refused.

    Each option's type is its factory parameter's annotation, checked here so that ``rtol = "x"`` is
    refused naming ``rtol`` (the integrators check ranges, not types); the values must then build the
    integrator (:func:`cavity_env.physics.integrators.make_integrator`).
    """
    from cavity_env.physics.integrators import make_integrator

    src, sim = scene.source, scene.simulation
    hints = _option_hints(sim)
    options = {
        key: value
        if key not in hints
        else convert(
            value,
            hints[key],
            {},
            f"{src}: [simulation.options] {key}",
            key=f"simulation.options.{key}",
            error=SceneError,
        )
        for key, value in sim.options.items()
    }
    try:
        make_integrator(sim.integrator, **options)
    except (ValueError, TypeError) as err:
        keys = [f"simulation.options.{k}" for k in options if re.search(rf"\b{re.escape(k)}\b", str(err))]
        raise SceneError(f"{src}: [simulation.options] {err}", keys or ["simulation.options"]) from err
    return replace(scene, simulation=replace(sim, options=options))
