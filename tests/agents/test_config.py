"""TrainConfig: defaults, per-scene files, command-line overrides, errors that name where and what."""

from __future__ import annotations

from pathlib import Path

import numpy as np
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
from cavity_env.scene import DEFAULT_SCENARIO, SceneError, StrictError
from cavity_env.scene.strict import field_docs

from .conftest import SCENARIOS


def test_every_field_has_a_doc_and_a_range() -> None:
    """Each field is declared with spec(doc=..., ...) like the scene's, and every number has a range."""
    docs = field_docs(TrainConfig)
    assert {d.key for d in docs} == set(TrainConfig.__dataclass_fields__)
    for doc in docs:
        assert doc.doc, f"TrainConfig.{doc.key} has no doc"
        if doc.type in ("int", "float", "[int, ...]"):
            assert doc.allowed != "any", f"TrainConfig.{doc.key}: give it a range in spec(...)"
    assert {d.key: d.allowed for d in docs}["vec_env"] == "one of 'native', 'dummy', 'subproc'"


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
        (["gama=0.5"], r"unknown key\(s\) gama \(did you mean gamma\?\); allowed keys: scenario"),
        (["gamma=1.5"], "gamma = 1.5: out of range"),
        (["n_envs=2.5"], "n_envs = 2.5: must be an integer; allowed: >= 1 and <= 1024"),
        (["vec_env=threads"], "vec_env = 'threads': not an allowed choice; allowed: one of 'native'"),
        (["use_sde=1"], "use_sde = 1: must be true or false"),
        (["gamma"], "expected KEY=VALUE"),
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
    with pytest.raises(ConfigError, match=r"x\.toml: top level: unknown key\(s\) learning_rat"):
        read_hyperparameters(bad)


def test_resolved_config_round_trips(tmp_path: Path) -> None:
    """config.toml as written beside a model reads back to an equal config."""
    config = load_config("colon", {"seed": 7, "net_arch": (64,), "out_dir": str(tmp_path)})
    path = tmp_path / "config.toml"
    path.write_text(config.to_toml())
    assert load_resolved(path) == config


def test_config_errors_are_the_strict_loaders() -> None:
    """One loader: a ConfigError is a StrictError, caught at the command boundary like a SceneError."""
    assert issubclass(ConfigError, StrictError) and issubclass(SceneError, StrictError)


def test_numpy_scalars_are_accepted_and_stored_as_python_numbers() -> None:
    """np.int64 seeds and np.float32 rates were refused as "expected int/float"."""
    config = load_config(
        "sphere", {"seed": np.int64(3), "learning_rate": np.float32(0.5), "use_sde": np.bool_(True)}
    )
    assert config.seed == 3 and type(config.seed) is int
    assert config.learning_rate == 0.5 and type(config.learning_rate) is float and config.use_sde is True
    assert TrainConfig(n_envs=np.int64(2), batch_size=np.int64(4)).n_envs == 2  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="seed = True: must be an integer"):
        load_config("sphere", {"seed": np.bool_(True)})


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"seed": -1}, r"command line: seed = -1: out of range; allowed: >= 0 and <= 2147483647"),
        ({"total_timesteps": 0}, r"total_timesteps = 0: out of range; allowed: >= 1 and <= 1e\+12"),
        ({"total_timesteps": -5}, r"total_timesteps = -5: out of range"),
        (
            {"total_timesteps": 10**13},
            r"total_timesteps = 10000000000000: out of range; allowed: >= 1 and <= 1e\+12",
        ),
        (
            {"run_name": "../../elsewhere"},
            r"run_name = '../../elsewhere': not allowed; allowed: text matching",
        ),
        ({"run_name": "/tmp/x"}, r"run_name = '/tmp/x': not allowed"),
        ({"net_arch": []}, r"net_arch = \[\]: needs one or more widths"),
        ({"net_arch": [64, 0]}, r"net_arch\[1\] = 0: out of range; allowed: >= 1"),
    ],
)
def test_out_of_range_values_name_the_value_and_the_limit(overrides: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_config("sphere", overrides)


def test_run_name_may_be_a_relative_folder() -> None:
    config = load_config("sphere", {"run_name": "sweep-1/a_b.2", "out_dir": "out"})
    assert config.run_dir == Path("out/sweep-1/a_b.2")


def test_an_unknown_scene_is_refused_when_the_config_is_made() -> None:
    """It was found only after the run folder was made, inside SB3."""
    with pytest.raises(SceneError, match="unknown scenario 'spehre'; available: "):
        load_config("spehre")
    with pytest.raises(SceneError, match="unknown scenario"):
        load_config(None, {"scenario": "nope"})


def test_a_missing_or_broken_config_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.toml: no such config file"):
        load_resolved(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = \n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_resolved(bad)


def test_set_pairs_take_text_fields_literally() -> None:
    """One --set parser (cavity_env.scene.strict.parse_sets), typed by TrainConfig's fields."""
    assert parse_sets(["run_name=a/b", "out_dir=1e3", "seed=4", "net_arch=[8]"]) == {
        "run_name": "a/b",
        "out_dir": "1e3",
        "seed": 4,
        "net_arch": [8],
    }
