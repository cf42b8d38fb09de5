"""The typed training configuration: defaults, per-scene hyper-parameter files, command-line overrides.

Precedence, lowest first: the field defaults of :class:`TrainConfig`, then the scene's file
``scenarios/agents/<scenario>.toml`` (hyper-parameters only: numbers, booleans and arrays of
numbers, at the top level), then ``--set key=value`` pairs and explicit flags on the command line.
An unknown key, a wrong type or an out-of-range value fails with the file (or ``--set``), the key
and what is allowed.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from cavity_env.scene import DEFAULT_SCENARIO, scenario_dir, shipped_dir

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


class ConfigError(ValueError):
    """A configuration key or value that is not allowed; the message names where it came from."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a PPO training run; saved beside the model as ``config.toml``."""

    scenario: str = DEFAULT_SCENARIO
    """Scene name in ``scenarios/`` (or a path to a scene TOML file)."""
    total_timesteps: int = 100_000
    """Env steps to train for, summed over all envs."""
    seed: int = 0
    """Training seed: torch, the policy's action noise, and the envs (env ``i`` gets ``seed + i``)."""
    n_envs: int = 8
    """Envs stepped together in one vector env."""
    vec_env: str = "native"
    """Vector env: ``native`` (the batched core through ``agents.sb3_vec``), ``dummy`` (SB3's
    ``DummyVecEnv`` of single envs, in process) or ``subproc`` (``SubprocVecEnv``, one process each)."""
    policy: str = "MultiInputPolicy"
    """SB3 policy: ``MultiInputPolicy`` on the Dict observation, or ``MlpPolicy`` on the flattened one."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layer widths, shared by the policy and value networks (separate weights)."""
    activation: str = "tanh"
    """Hidden activation: ``tanh`` or ``relu``."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy (0 = std 1 on the [-1, 1] action box)."""
    learning_rate: float = 3e-4
    """Adam step size at the start."""
    lr_final_fraction: float = 1.0
    """Step size at the end as a fraction of ``learning_rate``, reached linearly over the run
    (1 = constant, 0 = linear decay to zero)."""
    n_steps: int = 2048
    """Env steps per env between updates (the rollout is ``n_steps * n_envs``)."""
    batch_size: int = 64
    """Minibatch size of each gradient step; should divide ``n_steps * n_envs``."""
    n_epochs: int = 10
    """Passes over each rollout."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE bias-variance trade-off."""
    clip_range: float = 0.2
    """PPO's probability-ratio clip."""
    ent_coef: float = 0.0
    """Entropy bonus weight."""
    vf_coef: float = 0.5
    """Value loss weight."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    target_kl: float = 0.0
    """Stop an update's epochs early once the KL to the old policy exceeds this (0 = never)."""
    use_sde: bool = False
    """Generalised state-dependent exploration (gSDE): noise that is a function of the observation,
    redrawn every ``sde_sample_freq`` steps, instead of fresh noise every step."""
    sde_sample_freq: int = -1
    """Steps between gSDE noise draws (-1: only at the start of each rollout)."""
    normalize_obs: bool = True
    """Normalise observations with running statistics (``VecNormalize``; saved with the model)."""
    normalize_reward: bool = True
    """Scale rewards by a running estimate of the discounted return's spread (``VecNormalize``)."""
    clip_obs: float = 10.0
    """Clip normalised observations to ``[-clip_obs, clip_obs]``."""
    eval_freq: int = 10_000
    """Env steps (all envs together) between periodic evaluations (0 = none)."""
    eval_episodes: int = 30
    """Episodes of each periodic evaluation, on the fixed evaluation seeds."""
    checkpoint_freq: int = 50_000
    """Env steps (all envs together) between checkpoints of model and normaliser (0 = none)."""
    out_dir: str = "runs/agents"
    """Where runs go: ``<out_dir>/<run_name>/``."""
    run_name: str = ""
    """Run folder name; empty means ``<scenario>/seed<seed>``."""
    device: str = "cpu"
    """Torch device; always ``cpu`` (small MLPs: a GPU would only add transfer time)."""
    torch_threads: int = 1
    """Torch intra-op threads (1: the env, not the network, is the cost; more threads fight it)."""
    numba_threads: int = 1
    """Threads of the physics kernels. One by default: on a shared 2-core machine a second thread per
    process fights the other jobs (native batch of 8: ~2,500 env-steps per CPU-second with one
    thread, ~900 with two)."""
    progress_bar: bool = True
    """Show SB3's progress bar (tqdm + rich) while training."""
    verbose: int = 0
    """SB3 verbosity (0 silent, 1 update tables)."""

    def __post_init__(self) -> None:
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


_RANGES: dict[str, tuple[float, float]] = {
    "total_timesteps": (1, 1e12),
    "n_envs": (1, 1024),
    "learning_rate": (1e-8, 1.0),
    "lr_final_fraction": (0.0, 1.0),
    "n_steps": (2, 1e7),
    "batch_size": (2, 1e8),
    "n_epochs": (1, 1000),
    "gamma": (0.0, 1.0),
    "gae_lambda": (0.0, 1.0),
    "clip_range": (1e-4, 10.0),
    "ent_coef": (0.0, 10.0),
    "vf_coef": (0.0, 100.0),
    "max_grad_norm": (1e-6, 1e6),
    "target_kl": (0.0, 100.0),
    "log_std_init": (-20.0, 5.0),
    "clip_obs": (1e-3, 1e6),
    "eval_freq": (0, 1e12),
    "eval_episodes": (1, 1e6),
    "checkpoint_freq": (0, 1e12),
    "torch_threads": (1, 256),
    "numba_threads": (1, 256),
    "sde_sample_freq": (-1, 1e9),
    "verbose": (0, 2),
}
_CHOICES: dict[str, tuple[str, ...]] = {
    "vec_env": VEC_ENVS,
    "policy": POLICIES,
    "activation": ACTIVATIONS,
    "device": ("cpu",),
}


def check(config: TrainConfig, where: str) -> None:
    """Raise :class:`ConfigError` for a value out of its range or choices."""
    for key, (lo, hi) in _RANGES.items():
        value = getattr(config, key)
        if not lo <= value <= hi:
            raise ConfigError(f"{where}: {key} = {value!r}: out of range; allowed {lo:g}..{hi:g}")
    for key, choices in _CHOICES.items():
        if getattr(config, key) not in choices:
            raise ConfigError(f"{where}: {key} = {getattr(config, key)!r}: not one of {list(choices)}")
    if not config.net_arch or any(w < 1 for w in config.net_arch):
        raise ConfigError(f"{where}: net_arch = {list(config.net_arch)}: needs one or more widths >= 1")
    if config.batch_size > config.rollout_size:
        raise ConfigError(
            f"{where}: batch_size = {config.batch_size}: larger than the rollout n_steps * n_envs ="
            f" {config.rollout_size}"
        )


def field_types() -> dict[str, Any]:
    """Each field's type as a Python type (``tuple`` for ``net_arch``)."""
    hints = {"int": int, "float": float, "str": str, "bool": bool, "tuple[int, ...]": tuple}
    return {f.name: hints[str(f.type)] for f in fields(TrainConfig)}


def _coerce(key: str, value: Any, where: str) -> Any:
    """``value`` as field ``key``'s type; TOML/JSON ints are accepted for floats, nothing else converts."""
    types = field_types()
    if key not in types:
        raise ConfigError(f"{where}: unknown key {key!r}; allowed: {', '.join(sorted(types))}")
    kind = types[key]
    bad = ConfigError(f"{where}: {key} = {value!r}: expected {kind.__name__}")
    if kind is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int | float) or int(value) != value:
            raise bad
        return int(value)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad
        return float(value)
    if kind is tuple:
        if not isinstance(value, list | tuple) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(f"{where}: {key} = {value!r}: expected an array of integers")
        return tuple(int(v) for v in value)
    if not isinstance(value, str):
        raise bad
    return value


def parse_value(key: str, text: str) -> Any:
    """A ``--set key=value`` string as field ``key``'s type (TOML syntax, bare words for strings)."""
    types = field_types()
    if types.get(key) is str:
        return text
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raise ConfigError(f"--set {key}={text}: not a TOML value") from None


def parse_sets(pairs: list[str]) -> dict[str, Any]:
    """``["key=value", ...]`` from the command line as typed overrides."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep:
            raise ConfigError(f"--set {pair}: expected key=value")
        out[key.strip()] = parse_value(key.strip(), text.strip())
    return out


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


def read_hyperparameters(path: Path) -> dict[str, Any]:
    """A scene's hyper-parameter file as checked overrides (hyper-parameters only, see the module)."""
    with open(path, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{path}: not valid TOML: {err}") from None
    out = {}
    for key, value in data.items():
        if key in STRING_FIELDS:
            raise ConfigError(
                f"{path}: {key}: a hyper-parameter file holds numbers only; set {key} on the command line"
            )
        out[key] = _coerce(key, value, str(path))
    return out


def apply(config: TrainConfig, overrides: Mapping[str, Any], where: str) -> TrainConfig:
    """A new config with ``overrides`` applied, each checked against its field's type and range."""
    typed = {key: _coerce(key, value, where) for key, value in overrides.items()}
    try:
        new = dataclasses.replace(config, **typed)
    except ConfigError as err:
        raise ConfigError(f"{where}: {str(err).removeprefix('TrainConfig: ')}") from None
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
    if config_file is not None:
        config = load_resolved(config_file)
        if scenario:
            config = apply(config, {"scenario": scenario}, "command line")
    else:
        config = TrainConfig(scenario=scenario or DEFAULT_SCENARIO)
        path = hyperparameter_file(config.scenario)
        if path is not None:
            config = apply(config, read_hyperparameters(path), str(path))
    return apply(config, overrides, "command line")


def load_config_file(path: Path) -> dict[str, Any]:
    """Every key of a resolved ``config.toml`` (as :meth:`TrainConfig.to_toml` writes it), checked."""
    with open(path, "rb") as f:
        data = tomllib.load(f)
    return {key: _coerce(key, value, str(path)) for key, value in data.items()}


def load_resolved(path: Path) -> TrainConfig:
    """A config saved beside a model (``config.toml``), exactly as it ran."""
    return apply(TrainConfig(), load_config_file(path), str(path))
