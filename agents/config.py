"""The typed training configuration: defaults, per-scene hyper-parameter files, command-line overrides.

Precedence, lowest first: the field defaults of :class:`TrainConfig`, then the scene's file
``scenarios/agents/<scenario>.toml`` (hyper-parameters only: numbers, booleans and arrays of
numbers, at the top level), then ``--set key=value`` pairs and explicit flags on the command line.
The fields declare doc, unit and range with :func:`cavity_env.scene.strict.spec`, and everything is
loaded by the same strict loader as the scenes: an unknown key, a wrong type or an out-of-range value
fails with the file (or ``--set``), the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from cavity_env.scene import DEFAULT_SCENARIO, resolve_scenario, scenario_dir, shipped_dir
from cavity_env.scene.strict import StrictError, convert_fields, spec, validate_fields
from cavity_env.scene.strict import parse_sets as _parse_sets

VEC_ENVS = ("native", "dummy", "subproc")
POLICIES = ("MultiInputPolicy", "MlpPolicy")
ACTIVATIONS = ("tanh", "relu")
STRING_FIELDS = (
    "scenario",
    "vec_env",
    "policy",
    "activation",
    "out_dir",
    "run_name",
    "device",
)
"""Fields a scene's hyper-parameter file may not set: they choose what runs and where, not how it learns."""
RUN_NAME_PATTERN = r"([A-Za-z0-9_-][A-Za-z0-9_.-]*(/[A-Za-z0-9_-][A-Za-z0-9_.-]*)*)?"
"""``run_name``: empty, or a relative folder path whose parts start with a letter, digit, _ or - (so
never ``..``, never absolute): the run folder stays inside ``out_dir``."""
MAX_SEED = 2**31 - 1
"""Largest training seed: env ``i`` gets ``seed + i``, and NumPy's legacy seeding (SB3) needs < 2**32."""


class ConfigError(StrictError):
    """A configuration key or value that is not allowed; the message names where it came from."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a PPO training run; saved beside the model as ``config.toml``."""

    scenario: str = spec(
        DEFAULT_SCENARIO, doc="Scene name in ``scenarios/`` (or a path to a scene TOML file)."
    )
    total_timesteps: int = spec(
        100_000, doc="Env steps to train for, summed over all envs.", unit="env steps", ge=1, le=1e12
    )
    seed: int = spec(
        0,
        doc="Training seed: torch, the policy's action noise, and the envs (env ``i`` gets ``seed + i``).",
        ge=0,
        le=MAX_SEED,
    )
    n_envs: int = spec(8, doc="Envs stepped together in one vector env.", ge=1, le=1024)
    vec_env: str = spec(
        "native",
        doc="Vector env: ``native`` (the batched core through ``agents.sb3_vec``), ``dummy`` (SB3's"
        " ``DummyVecEnv`` of single envs, in process) or ``subproc`` (``SubprocVecEnv``, one process each).",
        choices=VEC_ENVS,
    )
    policy: str = spec(
        "MultiInputPolicy",
        doc="SB3 policy: ``MultiInputPolicy`` on the Dict observation, or ``MlpPolicy`` on the flattened"
        " one.",
        choices=POLICIES,
    )
    net_arch: tuple[int, ...] = spec(
        (128, 128),
        doc="Hidden layer widths (one or more), shared by the policy and value networks (separate weights).",
        ge=1,
        le=65_536,
    )
    activation: str = spec("tanh", doc="Hidden activation: ``tanh`` or ``relu``.", choices=ACTIVATIONS)
    log_std_init: float = spec(
        0.0,
        doc="Initial log standard deviation of the Gaussian policy (0 = std 1 on the [-1, 1] action box).",
        ge=-20.0,
        le=5.0,
    )
    learning_rate: float = spec(3e-4, doc="Adam step size at the start.", ge=1e-8, le=1.0)
    lr_final_fraction: float = spec(
        1.0,
        doc="Step size at the end as a fraction of ``learning_rate``, reached linearly over the run"
        " (1 = constant, 0 = linear decay to zero).",
        ge=0.0,
        le=1.0,
    )
    n_steps: int = spec(
        2048,
        doc="Env steps per env between updates (the rollout is ``n_steps * n_envs``).",
        unit="env steps",
        ge=2,
        le=1e7,
    )
    batch_size: int = spec(
        64,
        doc="Minibatch size of each gradient step; at most, and best a divisor of, ``n_steps * n_envs``.",
        ge=2,
        le=1e8,
    )
    n_epochs: int = spec(10, doc="Passes over each rollout.", ge=1, le=1000)
    gamma: float = spec(0.99, doc="Discount factor.", ge=0.0, le=1.0)
    gae_lambda: float = spec(0.95, doc="GAE bias-variance trade-off.", ge=0.0, le=1.0)
    clip_range: float = spec(0.2, doc="PPO's probability-ratio clip.", ge=1e-4, le=10.0)
    ent_coef: float = spec(0.0, doc="Entropy bonus weight.", ge=0.0, le=10.0)
    vf_coef: float = spec(0.5, doc="Value loss weight.", ge=0.0, le=100.0)
    max_grad_norm: float = spec(0.5, doc="Gradient norm clip.", ge=1e-6, le=1e6)
    target_kl: float = spec(
        0.0,
        doc="Stop an update's epochs early once the KL to the old policy exceeds this (0 = never).",
        ge=0.0,
        le=100.0,
    )
    use_sde: bool = spec(
        False,
        doc="Generalised state-dependent exploration (gSDE): noise that is a function of the observation,"
        " redrawn every ``sde_sample_freq`` steps, instead of fresh noise every step.",
    )
    sde_sample_freq: int = spec(
        -1,
        doc="Steps between gSDE noise draws (-1: only at the start of each rollout).",
        unit="env steps",
        ge=-1,
        le=1e9,
    )
    normalize_obs: bool = spec(
        True, doc="Normalise observations with running statistics (``VecNormalize``; saved with the model)."
    )
    normalize_reward: bool = spec(
        True, doc="Scale rewards by a running estimate of the discounted return's spread (``VecNormalize``)."
    )
    clip_obs: float = spec(
        10.0, doc="Clip normalised observations to ``[-clip_obs, clip_obs]``.", ge=1e-3, le=1e6
    )
    eval_freq: int = spec(
        10_000,
        doc="Env steps (all envs together) between periodic evaluations (0 = none).",
        unit="env steps",
        ge=0,
        le=1e12,
    )
    eval_episodes: int = spec(
        30, doc="Episodes of each periodic evaluation, on the fixed validation seeds.", ge=1, le=1e6
    )
    checkpoint_freq: int = spec(
        50_000,
        doc="Env steps (all envs together) between checkpoints of model and normaliser (0 = none).",
        unit="env steps",
        ge=0,
        le=1e12,
    )
    out_dir: str = spec("runs/agents", doc="Where runs go: ``<out_dir>/<run_name>/``.")
    run_name: str = spec(
        "",
        doc="Run folder under ``out_dir``, a relative path without ``..``; empty means"
        " ``<scenario>/seed<seed>``.",
        pattern=RUN_NAME_PATTERN,
    )
    device: str = spec(
        "cpu",
        doc="Torch device; always ``cpu`` (small MLPs: a GPU would only add transfer time).",
        choices=("cpu",),
    )
    torch_threads: int = spec(
        1,
        doc="Torch intra-op threads (1: the env, not the network, is the cost; more threads fight it).",
        ge=1,
        le=256,
    )
    numba_threads: int = spec(
        1,
        doc="Threads of the physics kernels. One by default: on a shared 2-core machine a second thread"
        " per process fights the other jobs (native batch of 8: ~2,500 env-steps per CPU-second with one"
        " thread, ~900 with two).",
        ge=1,
        le=256,
    )
    progress_bar: bool = spec(True, doc="Show SB3's progress bar (tqdm + rich) while training.")
    verbose: int = spec(0, doc="SB3 verbosity (0 silent, 1 update tables, 2 debug).", ge=0, le=2)

    def __post_init__(self) -> None:
        validate_fields(self, source="TrainConfig", error=ConfigError)
        check(self, "TrainConfig")

    @property
    def scenario_name(self) -> str:
        """The scene's short name (the stem of a path)."""
        return Path(self.scenario).stem

    @property
    def run_dir(self) -> Path:
        """The run's folder."""
        return Path(self.out_dir) / (self.run_name or f"{self.scenario_name}/seed{self.seed}")

    @property
    def rollout_size(self) -> int:
        """Transitions per update, ``n_steps * n_envs``."""
        return self.n_steps * self.n_envs

    def to_dict(self) -> dict[str, Any]:
        """Plain values (tuples as lists), for TOML and JSON."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in fields(self)}

    def to_toml(self) -> str:
        """The config as a TOML document that :func:`load_config_file` reads back to an equal config."""
        lines = ["# Resolved training config (agents.config.TrainConfig); reload with --config."]
        for key, value in self.to_dict().items():
            lines.append(f"{key} = {json.dumps(value)}")  # JSON scalars/arrays of numbers are valid TOML
        return "\n".join(lines) + "\n"


def check(config: TrainConfig, where: str) -> None:
    """Raise :class:`ConfigError` for what one field's range cannot say (each field's own: the loader)."""
    if not config.net_arch:
        raise ConfigError(f"{where}: net_arch = []: needs one or more widths >= 1", ["net_arch"])
    if config.batch_size > config.rollout_size:
        raise ConfigError(
            f"{where}: batch_size = {config.batch_size}: larger than the rollout n_steps * n_envs ="
            f" {config.rollout_size}",
            ["batch_size", "n_steps", "n_envs"],
        )
    name = config.scenario_name
    if not name or name.startswith("."):
        raise ConfigError(
            f"{where}: scenario = {config.scenario!r}: its name {name!r} would name the run folder; give a"
            " scene name or a .toml path",
            ["scenario"],
        )


def parse_sets(pairs: Iterable[str]) -> dict[str, Any]:
    """``["key=value", ...]`` from the command line as overrides of :class:`TrainConfig` fields.

    The one ``--set`` parser of the house (:func:`cavity_env.scene.strict.parse_sets`): a TOML value, or
    the bare text for a text field; keys and values are checked when the overrides are applied.
    """
    return _parse_sets(pairs, TrainConfig, error=ConfigError)


def hyperparameter_file(scenario: str) -> Path | None:
    """The scene's ``agents/<scene name>.toml`` in the scenario folder, or ``None`` where it has none.

    A scene of your own (a path, or a name in ``$CAVITY_ENV_SCENARIOS``) may have none: then the
    defaults hold. A shipped scene always has one, inside the package (``cavity_env.scenarios``), so
    a missing file there is a broken install and raises :class:`ConfigError` rather than train with
    untuned defaults.
    """
    name = Path(scenario).stem
    path = scenario_dir() / "agents" / f"{name}.toml"
    if path.is_file():
        return path
    shipped = shipped_dir() / "agents" / f"{name}.toml"
    if Path(scenario).name == scenario and (shipped_dir() / f"{name}.toml").is_file():
        if shipped.is_file():
            return shipped
        raise ConfigError(
            f"{shipped}: the shipped scene {name!r} has no hyper-parameter file (broken install)"
        )
    return None


def _read_toml(path: Path) -> dict[str, Any]:
    """A TOML file's table, or :class:`ConfigError` naming the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: a folder, not a config file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None


def _convert(overrides: Mapping[str, Any], where: str) -> dict[str, Any]:
    """``overrides`` as :class:`TrainConfig` field values, checked by the strict loader."""
    return convert_fields(TrainConfig, overrides, source=where, error=ConfigError)


def read_hyperparameters(path: Path) -> dict[str, Any]:
    """A scene's hyper-parameter file as checked overrides (hyper-parameters only, see the module)."""
    data = _read_toml(path)
    for key in data:
        if key in STRING_FIELDS:
            raise ConfigError(
                f"{path}: {key}: a hyper-parameter file holds numbers only; set {key} on the command line",
                [key],
            )
    return _convert(data, str(path))


def apply(config: TrainConfig, overrides: Mapping[str, Any], where: str) -> TrainConfig:
    """A new config with ``overrides`` applied, each checked against its field's type and range."""
    typed = _convert(overrides, where)
    try:
        new = dataclasses.replace(config, **typed)
    except ConfigError as err:
        raise ConfigError(f"{where}: {str(err).removeprefix('TrainConfig: ')}", err.keys) from None
    return new


def load_config(
    scenario: str | None = None, overrides: Mapping[str, Any] | None = None, config_file: Path | None = None
) -> TrainConfig:
    """Defaults and the scene's file (or a saved ``config_file``), then ``overrides`` on top.

    ``scenario`` may also come in ``overrides``; with ``config_file`` the saved config is taken as it
    ran (its scene's file is not read again).
    """
    overrides = dict(overrides or {})
    scenario = overrides.pop("scenario", None) or scenario
    if scenario:
        resolve_scenario(scenario)  # an unknown scene fails here, naming the ones there are
    if config_file is not None:
        config = load_resolved(config_file)
        if scenario:
            config = apply(config, {"scenario": scenario}, "command line")
    else:
        config = apply(TrainConfig(), {"scenario": scenario or DEFAULT_SCENARIO}, "command line")
        path = hyperparameter_file(config.scenario)
        if path is not None:
            config = apply(config, read_hyperparameters(path), str(path))
    return apply(config, overrides, "command line")


def load_config_file(path: Path) -> dict[str, Any]:
    """Every key of a resolved ``config.toml`` (as :meth:`TrainConfig.to_toml` writes it), checked."""
    return _convert(_read_toml(path), str(path))


def load_resolved(path: Path) -> TrainConfig:
    """A config saved beside a model (``config.toml``), exactly as it ran."""
    return apply(TrainConfig(), load_config_file(path), str(path))
