"""Find and load scene files (strict TOML) into frozen :class:`~cavity_env.scene.spec.Scene` objects.

Scenes are looked up by name in the scenario folder or taken from a path. The folder is
``$CAVITY_ENV_SCENARIOS`` when set, else the scenes shipped inside the package: the repository's
top-level ``scenarios/`` is mapped at build time into the data package ``cavity_env.scenarios``
(``pyproject.toml``), found through the import system like any installed package data. An editable
install or a bare checkout has no such package on disk (setuptools' editable finder does not map
folders without code), so there the same files are read from the checkout's ``scenarios/``.

Dotted overrides (``{"material.ks": 100.0}``) are applied to the raw table before validation, so they
are checked exactly like the file.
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
from typing import Any

from cavity_env.scene.schema import SceneError, apply_overrides, from_dict
from cavity_env.scene.spec import Scene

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
    raw = apply_overrides(dict(data), overrides, source=source)
    if "source" in raw:
        raise SceneError(f"{source}: top level: 'source' is set by the loader, not by the file")
    try:
        scene = from_dict(Scene, raw, source=source)
        scene = replace(scene, source=source)
        check_scene(scene)
    except SceneError as err:
        blamed = _override_behind(str(err), overrides)
        if blamed is None:
            raise
        raise SceneError(f"{err} (set by the override {blamed!r} = {overrides[blamed]!r})") from err
    return scene


def _override_behind(message: str, overrides: Mapping[str, Any]) -> str | None:
    """The dotted override whose key a validation ``message`` names, if any (the file is not to blame)."""
    for dotted in overrides:
        *tables, key = dotted.split(".")
        where = f"[{'.'.join(tables)}]" if tables else "top level:"
        if f"{where} {key} " in message or f"{where} {key}:" in message:
            return dotted
        if where in message and "unknown key" in message and re.search(rf"\b{re.escape(key)}\b", message):
            return dotted
    return None


def check_scene(scene: Scene) -> None:
    """Cross-field checks that a single key's range cannot express."""
    src = scene.source
    probes = scene.probes
    if probes.placement == "fixed" and len(probes.directions) != probes.count:
        raise SceneError(
            f"{src}: [probes] directions: {len(probes.directions)} given, placement = 'fixed' needs one per"
            f" probe (count = {probes.count})"
        )
    for table, key, vec in (
        ("support", "direction", scene.support.direction),
        ("probes", "region_direction", probes.region_direction),
        *(("probes", f"directions[{i}]", d) for i, d in enumerate(probes.directions)),
        *(
            (
                ("press", "direction", scene.press.direction),
                ("press", "patch_direction", scene.press.patch_direction),
            )
            if scene.press
            else ()
        ),
    ):
        if sum(c * c for c in vec) == 0.0:
            raise SceneError(f"{src}: [{table}] {key} = {list(vec)}: must be a non-zero vector")
    if scene.support.pin == "indices" and not scene.support.indices:
        raise SceneError(f"{src}: [support] indices: empty, but pin = 'indices' needs at least one vertex")
    lo, hi = scene.goal.force_fraction_range
    if lo > hi:
        raise SceneError(f"{src}: [goal] force_fraction_range = {[lo, hi]}: the low end exceeds the high end")
    if scene.press is not None and not scene.press.press_s < scene.press.duration_s:
        raise SceneError(
            f"{src}: [press] press_s = {scene.press.press_s}: must be shorter than duration_s ="
            f" {scene.press.duration_s}"
        )
    if scene.mesh.file == "":
        from cavity_env.mesh import PRIMITIVES

        allowed = list(inspect.signature(PRIMITIVES[scene.mesh.primitive]).parameters)
        unknown = sorted(set(scene.mesh.params) - set(allowed))
        if unknown:
            raise SceneError(
                f"{src}: [mesh.params] unknown key(s) {', '.join(unknown)} for primitive"
                f" {scene.mesh.primitive!r}; allowed keys: {', '.join(allowed)}"
            )
    from cavity_env.physics.integrators import make_integrator

    try:
        make_integrator(scene.simulation.integrator, **scene.simulation.options)
    except (ValueError, TypeError) as err:
        raise SceneError(f"{src}: [simulation.options] {err}") from err
