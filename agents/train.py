"""Train PPO on a scene: ``python -m agents.train --scenario NAME --timesteps N --seed S``.

The config is resolved by :func:`agents.config.load_config` (defaults, the scene's
``scenarios/agents/<scene>.toml``, then ``--set key=value`` and the explicit flags). A run folder
(``<out_dir>/<scenario>/seed<S>/`` unless ``--run-name``) receives:

* ``config.toml`` / ``config.json``: the resolved config, written before training starts;
* ``model.zip`` and ``vecnormalize.pkl``: the final policy and its observation/reward statistics;
* ``best_model.zip`` / ``best_vecnormalize.pkl``: the best periodic evaluation's;
* ``checkpoints/``: every ``checkpoint_freq`` steps, model and normaliser;
* ``eval_curve.csv``: the periodic evaluations on the fixed validation seeds (the learning curve);
* ``tb/``: tensorboard logs (``tensorboard --logdir runs/agents``);
* ``metadata.json``: versions, seeds, wall-clock and CPU time, env steps per second, final evaluation.

``--resume RUN`` continues a run (its folder or a checkpoint ``.zip``) to ``--timesteps`` in total.

Bad input (a config key or value, an unknown scene, a file where the run folder should go, a finished
run without ``--force``) is one line on stderr and exit status 2, found before any folder is made; a
run folder this command made is removed again if setting up the run fails. A run that fails while
training keeps its folder (its checkpoints are what ``--resume`` continues from).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from agents.config import ConfigError, TrainConfig, load_config, parse_sets
from cavity_env.cli import USER_ERRORS, ArgumentParser, report_error

PROG = "python -m agents.train"


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (subproc envs), user + system."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def versions() -> dict[str, str]:
    """Versions of Python and the libraries that decide a run's numbers."""
    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    import cavity_env

    return {
        "python": platform.python_version(),
        "cavity_env": cavity_env.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
    }


def git_commit() -> str:
    """The checkout's commit (with ``+dirty`` if it has uncommitted changes), or ``unknown``."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "agents", "cavity_env", "scenarios"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def policy_kwargs(config: TrainConfig) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` of the config: separate policy/value MLPs, activation, initial log std."""
    import torch

    arch = list(config.net_arch)
    return {
        "net_arch": {"pi": arch, "vf": arch},
        "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[config.activation],
        "log_std_init": config.log_std_init,
    }


def _learning_rate(config: TrainConfig) -> Any:
    """A constant step size, or SB3's schedule of progress remaining (1 -> 0) for a linear decay."""
    if config.lr_final_fraction == 1.0:
        return config.learning_rate
    lr, final = config.learning_rate, config.lr_final_fraction
    return lambda remaining: lr * (final + (1.0 - final) * remaining)


def build_model(config: TrainConfig, venv: Any) -> Any:
    """A fresh PPO of ``config`` on ``venv`` (already normalised as the config says), untrained."""
    from stable_baselines3 import PPO

    return PPO(
        config.policy,
        venv,
        learning_rate=_learning_rate(config),
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm,
        target_kl=config.target_kl or None,
        use_sde=config.use_sde,
        sde_sample_freq=config.sde_sample_freq,
        policy_kwargs=policy_kwargs(config),
        tensorboard_log=str(config.run_dir / "tb"),
        seed=config.seed,  # seeds torch, numpy, the action space and the envs (env i: seed + i)
        device=config.device,
        verbose=config.verbose,
    )


def write_config(config: TrainConfig, run_dir: Path) -> None:
    """Save the resolved config as TOML and JSON."""
    (run_dir / "config.toml").write_text(config.to_toml())
    (run_dir / "config.json").write_text(json.dumps(config.to_dict(), indent=1) + "\n")


def resolve_resume(path: Path) -> Any:
    """The files of the run ``--resume`` names (:func:`agents.policies.resolve_run`), or ConfigError."""
    from agents.policies import resolve_run

    try:
        return resolve_run(path)
    except FileNotFoundError as err:
        raise ConfigError(f"--resume {path}: {err}") from None


def _first_missing(run_dir: Path, config: TrainConfig) -> Path | None:
    """The outermost folder of ``run_dir`` that does not exist yet (None if it does); a file in the way
    is refused."""
    missing = None
    for folder in (run_dir, *run_dir.parents):
        if folder.exists():
            if not folder.is_dir():
                raise ConfigError(
                    f"run folder {str(run_dir)!r}: {str(folder)!r} is a file, not a folder (out_dir ="
                    f" {config.out_dir!r}, run_name = {config.run_name!r})",
                    ["out_dir", "run_name"],
                )
            return missing
        missing = folder
    return missing


def train(config: TrainConfig, resume: Path | None = None, force: bool = False) -> dict[str, Any]:
    """Run PPO as ``config`` says; returns the metadata written to ``metadata.json``.

    Everything that can be checked is checked before the run folder is made (the envs are built
    first); a folder made here is removed again if the set-up after it fails.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.callbacks import FixedSeedEval
    from agents.envs import make_env, make_vec_env, normalize
    from agents.evaluate import VALIDATION_SEED

    torch.set_num_threads(config.torch_threads)
    import numba

    numba.set_num_threads(min(config.numba_threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    run_dir = config.run_dir
    created = _first_missing(run_dir, config)
    if resume is None and (run_dir / "model.zip").exists() and not force:
        raise ConfigError(f"{run_dir} already holds a trained model; pass --force to overwrite or --resume")
    files = None if resume is None else resolve_resume(resume)
    venv = make_vec_env(config)  # a scene that does not build fails here, before any folder exists
    eval_env = None
    try:
        eval_env = make_env(config.scenario)
        run_dir.mkdir(parents=True, exist_ok=True)
        write_config(config, run_dir)
        previous: dict[str, Any] = {}
        if files is not None:
            if files.normalizer is not None:
                venv = VecNormalize.load(str(files.normalizer), venv)
            model = PPO.load(files.model, env=venv, device="cpu", tensorboard_log=str(run_dir / "tb"))
            meta_path = run_dir / "metadata.json"
            previous = json.loads(meta_path.read_text()) if meta_path.exists() else {}
        else:
            model = build_model(config, normalize(config, venv))
        evaluator = FixedSeedEval(
            eval_env,
            run_dir,
            config.scenario_name,
            config.eval_freq,
            config.eval_episodes,
            start_episodes=int(previous.get("training_episodes", 0)),
            start_wall_s=float(previous.get("train_wall_s", 0.0)),
        )
        callbacks: list[BaseCallback] = [evaluator]
        if config.checkpoint_freq > 0:
            # CheckpointCallback counts calls (one per vector step), so divide the env-step period by n_envs.
            every = max(1, config.checkpoint_freq // config.n_envs)
            callbacks.append(
                CheckpointCallback(
                    every, str(run_dir / "checkpoints"), name_prefix="rl", save_vecnormalize=True
                )
            )
    except BaseException:
        venv.close()
        if eval_env is not None:
            eval_env.close()
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)  # leave no half-made run behind
        raise
    remaining = config.total_timesteps - model.num_timesteps
    wall0, cpu0, steps0 = time.perf_counter(), _cpu_s(), model.num_timesteps
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=CallbackList(callbacks),
            progress_bar=config.progress_bar,
            tb_log_name="ppo",
            reset_num_timesteps=resume is None,
        )
    final = evaluator.final()
    wall, cpu = time.perf_counter() - wall0, _cpu_s() - cpu0
    steps = model.num_timesteps - steps0

    model.save(run_dir / "model.zip")
    norm = model.get_vec_normalize_env()
    if norm is not None:
        norm.save(str(run_dir / "vecnormalize.pkl"))
    train_wall = wall - evaluator.eval_wall_s
    meta = {
        "scenario": config.scenario_name,
        "seed": config.seed,
        "env_seeds": [config.seed + i for i in range(config.n_envs)],
        "eval_seed": VALIDATION_SEED,
        "eval_episodes": config.eval_episodes,
        "timesteps": model.num_timesteps,
        "training_episodes": evaluator.episodes_done,
        "wall_s": round(float(previous.get("wall_s", 0.0)) + wall, 3),
        "train_wall_s": round(float(previous.get("train_wall_s", 0.0)) + train_wall, 3),
        "eval_wall_s": round(float(previous.get("eval_wall_s", 0.0)) + evaluator.eval_wall_s, 3),
        "cpu_s": round(float(previous.get("cpu_s", 0.0)) + cpu, 3),
        "env_steps_per_s": round(steps / train_wall, 1) if train_wall > 0 else None,
        "env_steps_per_cpu_s": round(steps / cpu, 1) if cpu > 0 else None,
        "vec_env": config.vec_env,
        "n_envs": config.n_envs,
        "final_eval": final,
        "resumed_from": str(resume) if resume is not None else previous.get("resumed_from"),
        "versions": versions(),
        "git_commit": git_commit(),
        "host": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "argv": sys.argv,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    (run_dir / "metadata.json").write_text(json.dumps(meta, indent=1) + "\n")
    venv.close()
    eval_env.close()
    return meta


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", help="scene name (default: sphere, or the --config file's)")
    p.add_argument("--timesteps", type=int, help="total env steps (total_timesteps)")
    p.add_argument("--seed", type=int, help="training seed")
    p.add_argument("--n-envs", type=int, help="envs per vector env")
    p.add_argument("--vec-env", choices=("native", "dummy", "subproc"), help="vector env backend")
    p.add_argument("--out-dir", help="folder of runs (default runs/agents)")
    p.add_argument("--run-name", help="run folder under --out-dir (default <scenario>/seed<S>)")
    p.add_argument("--config", type=Path, help="start from a saved config.toml instead of the scene's file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--resume", type=Path, help="continue a run folder or checkpoint .zip to --timesteps")
    p.add_argument("--force", action="store_true", help="overwrite a run folder that holds a model")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the metadata as one JSON line at the end")
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The resolved config of parsed command-line arguments."""
    overrides = parse_sets(args.set)
    flags = {
        "total_timesteps": args.timesteps,
        "seed": args.seed,
        "n_envs": args.n_envs,
        "vec_env": args.vec_env,
        "out_dir": args.out_dir,
        "run_name": args.run_name,
    }
    overrides.update({k: v for k, v in flags.items() if v is not None})
    if args.no_progress:
        overrides["progress_bar"] = False
    config_file = args.config
    if args.resume is not None and config_file is None:
        config_file = resolve_resume(args.resume).config
    return load_config(args.scenario, overrides, config_file)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        config = config_from_args(args)
        meta = train(config, resume=args.resume, force=args.force)
    except USER_ERRORS as err:  # bad input (ConfigError, SceneError, MeshError); a bug keeps its traceback
        return report_error(PROG, err)
    final = meta["final_eval"]
    print(
        f"{meta['scenario']} seed {meta['seed']}: {meta['timesteps']} steps in {meta['train_wall_s']:.0f} s"
        f" ({meta['env_steps_per_s']} env-steps/s, {meta['cpu_s']:.0f} CPU s); eval success"
        f" {final['success_rate']:.0%}, goal error {final['goal_error_mm']:.3f} mm -> {config.run_dir}"
    )
    if args.json:
        print(json.dumps(meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
