"""TrainConfig: defaults, per-scene files, command-line overrides, errors that name where and what."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.config import (
    ConfigError,
    TrainConfig,
    hyperparameter_file,
    load_config,
    load_resolved,
    parse_sets,
    read_hyperparameters,
)
from cavity_env.scene import DEFAULT_SCENARIO

from .conftest import SCENARIOS


def test_every_field_has_a_docstring() -> None:
    """Each field is documented right under its declaration (the attribute-docstring convention)."""
    import ast
    import inspect
    import itertools

    import agents.config as module

    tree = ast.parse(inspect.getsource(module))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "TrainConfig")
    body = cls.body
    documented = {
        stmt.target.id
        for stmt, nxt in itertools.pairwise(body)
        if isinstance(stmt, ast.AnnAssign)
        and isinstance(stmt.target, ast.Name)
        and isinstance(nxt, ast.Expr)
        and isinstance(nxt.value, ast.Constant)
        and isinstance(nxt.value.value, str)
    }
    fields = set(TrainConfig.__dataclass_fields__)
    assert fields - documented == set()


def test_frozen_and_cpu() -> None:
    """The config cannot be mutated, and the device is always the CPU."""
    config = TrainConfig()
    with pytest.raises(AttributeError):
        config.seed = 3  # type: ignore[misc]
    with pytest.raises(ConfigError, match="device"):
        TrainConfig(device="cuda")


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scene_has_a_valid_hyperparameter_file(name: str) -> None:
    """Each shipped scene has its file; it loads, and its values reach the config."""
    path = hyperparameter_file(name)
    assert path is not None and path.is_file(), path
    values = read_hyperparameters(path)
    config = load_config(name)
    assert config.scenario == name
    for key, value in values.items():
        assert getattr(config, key) == value


def test_default_scenario_when_omitted() -> None:
    """No scenario means the env's default scene."""
    assert load_config().scenario == DEFAULT_SCENARIO


def test_overrides_take_precedence_and_are_typed() -> None:
    """--set pairs parse as the field's type and override the scene's file."""
    sets = parse_sets(["gamma=0.5", "net_arch=[32, 16]", "use_sde=false", "vec_env=dummy", "n_envs=3"])
    config = load_config("sphere", sets)
    assert config.gamma == 0.5 and config.net_arch == (32, 16) and config.use_sde is False
    assert config.vec_env == "dummy" and config.n_envs == 3


@pytest.mark.parametrize(
    ("pairs", "match"),
    [
        (["gama=0.5"], "unknown key 'gama'"),
        (["gamma=1.5"], "gamma = 1.5: out of range"),
        (["n_envs=2.5"], "n_envs = 2.5: expected int"),
        (["vec_env=threads"], "not one of"),
        (["use_sde=1"], "expected bool"),
        (["gamma"], "expected key=value"),
        (["batch_size=100000"], "larger than the rollout"),
    ],
)
def test_bad_overrides_name_the_key(pairs: list[str], match: str) -> None:
    """Every bad override fails with the key and what is allowed."""
    with pytest.raises(ConfigError, match=match):
        load_config("sphere", parse_sets(pairs))


def test_hyperparameter_file_refuses_strings_and_unknown_keys(tmp_path: Path) -> None:
    """A scene's file holds hyper-parameters only; the error names the file and key."""
    bad = tmp_path / "x.toml"
    bad.write_text('vec_env = "dummy"\n')
    with pytest.raises(ConfigError, match=r"x\.toml: vec_env: a hyper-parameter file holds numbers only"):
        read_hyperparameters(bad)
    bad.write_text("learning_rat = 1e-3\n")
    with pytest.raises(ConfigError, match=r"x\.toml: unknown key 'learning_rat'"):
        read_hyperparameters(bad)


def test_resolved_config_round_trips(tmp_path: Path) -> None:
    """config.toml as written beside a model reads back to an equal config."""
    config = load_config("colon", {"seed": 7, "net_arch": (64,), "out_dir": str(tmp_path)})
    path = tmp_path / "config.toml"
    path.write_text(config.to_toml())
    assert load_resolved(path) == config
