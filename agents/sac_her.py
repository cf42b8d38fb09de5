"""SAC with hindsight experience replay (HER) on an RL scene, with the hyper-parameters of ``sac.yml``.

    python -m agents.sac_her --scenario sphere --timesteps 60000 --seed 0 --out-dir runs/sac_her

The numbers are the shipped rl-zoo3 file's (``scenarios/zoo/sac.yml``, the entry of the scene's env id,
read with PyYAML as rl-zoo3 reads it), so this trainer and ``python -m rl_zoo3.train --algo sac`` train
the same agent; only ``n_timesteps`` is replaced by the budget asked for. Every registered RL scene
trains (:data:`SCENE_IDS`): the reach scenes (``CavityReach-*``) and the tool scenes
(``CavityToolReach-*``), whose envs offer the same goal-conditioned Dict observation. SB3's ``SAC``
learns on a ``DummyVecEnv`` of that Dict env (``HerReplayBuffer`` calls the env's vectorised
``compute_reward`` through ``env_method``), in ``VecNormalize`` (observations only) when the file says
``normalize``. Every ``eval_freq`` env steps :class:`agents.callbacks.FixedSeedEval` evaluates the
deterministic policy on the first validation episodes and appends a row to ``eval_curve.csv``, the
same curve the PPO runs write. A run folder (``<out_dir>/<scenario>/seed<S>/``) receives:

* ``sac_her.json``: the scene, seed, budget and the resolved hyper-parameters, written before training;
* ``model.zip`` and ``vecnormalize.pkl``: the final policy and its observation statistics (no replay
  buffer); ``best_model.zip`` / ``best_vecnormalize.pkl``: the best periodic evaluation's;
* ``eval_curve.csv``: the learning curve; ``metadata.json``: versions, seeds, wall-clock and CPU time,
  env steps per second, the final evaluation.

``python -m agents.evaluate --policy sac:<run folder>`` evaluates it (:func:`agents.policies.load_sac`).
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

from agents.policies import SAC_SETTINGS
from cavity_env import REACH_IDS, TOOL_IDS
from cavity_env.scene import DEFAULT_SCENARIO, load_scene

PROG = "python -m agents.sac_her"
CONFIG_NAME = SAC_SETTINGS
"""The resolved settings of a run, in its folder (read back by :func:`agents.policies.load_sac`)."""

SAC_KEYS = ("buffer_size", "batch_size", "gamma", "learning_rate", "tau", "learning_starts")
"""Keys of a ``sac.yml`` entry passed to ``SAC`` as they are."""

KNOWN_KEYS = {
    *SAC_KEYS,
    "n_timesteps",
    "policy",
    "normalize",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "policy_kwargs",
}
"""Every key this trainer reads; any other key of the entry is refused rather than dropped."""

SCENE_IDS = {**REACH_IDS, **TOOL_IDS}
"""The env id of every registered RL scene this trainer takes (reach scenes, then tool scenes)."""


def scene_env_id(scenario: str) -> str:
    """The registered env id of ``scenario`` (a scene name, or a scene file whose ``name`` is one), whose
    ``sac.yml`` entry is read; any other scene (an experiment scene, an unknown name or file) is a
    ``ValueError`` naming it and the scenes allowed."""
    is_file = scenario.endswith(".toml") or os.sep in scenario  # as cavity_env.scene.resolve_scenario
    scene = load_scene(scenario).name if is_file else scenario
    if scene not in SCENE_IDS:
        shown = f"scenario {scenario!r} (scene {scene!r})" if is_file else f"scenario {scene!r}"
        raise ValueError(f"{shown} is not an RL scene; SAC + HER trains one of {', '.join(SCENE_IDS)}")
    return SCENE_IDS[scene]


def _call_kwargs(text: str, key: str) -> dict[str, Any]:
    """The keyword arguments of rl-zoo3's ``"dict(a=1, b='x')"`` strings, without ``eval``: literals only."""
    tree = ast.parse(text, mode="eval").body
    if not (isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict"):
        raise ValueError(f"sac.yml {key}: expected dict(...) of literals, got {text!r}")
    if tree.args:
        raise ValueError(f"sac.yml {key}: positional arguments in {text!r}")
    return {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords if kw.arg is not None}


def hyperparameters(scenario: str, path: Path | None = None) -> dict[str, Any]:
    """The ``sac.yml`` entry of ``scenario``'s env id, parsed: ``policy_kwargs`` and ``replay_buffer_kwargs``
    as dicts, ``normalize`` as a bool (the shipped file unless ``path``)."""
    import yaml

    if path is None:
        from cavity_env.zoo import config_path

        path = config_path("sac")
    env_id = scene_env_id(scenario)
    entries = yaml.safe_load(Path(path).read_text())
    if env_id not in entries:
        raise KeyError(f"{path}: no entry for {env_id!r} (scenario {scenario!r})")
    entry = dict(entries[env_id])
    unknown = set(entry) - KNOWN_KEYS
    if unknown:
        raise ValueError(f"{path} {env_id}: keys this trainer does not read: {sorted(unknown)}")
    if entry.get("replay_buffer_class", "HerReplayBuffer") != "HerReplayBuffer":
        raise ValueError(f"{path} {env_id}: replay_buffer_class must be HerReplayBuffer")
    entry["policy_kwargs"] = _call_kwargs(entry.get("policy_kwargs", "dict()"), "policy_kwargs")
    entry["replay_buffer_kwargs"] = _call_kwargs(
        entry.get("replay_buffer_kwargs", "dict()"), "replay_buffer_kwargs"
    )
    entry["normalize"] = bool(entry.get("normalize", False))
    for key in ("learning_rate", "tau", "gamma"):
        entry[key] = float(entry[key])
    for key in ("buffer_size", "batch_size", "learning_starts"):
        entry[key] = int(entry[key])
    entry["env_id"] = env_id
    return entry


def build_model(scenario: str, seed: int, params: dict[str, Any], n_envs: int = 1) -> Any:
    """A fresh SAC + HER of ``params`` (:func:`hyperparameters`) on a normalised ``DummyVecEnv``."""
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    from agents.envs import make_env

    venv: Any = VecMonitor(DummyVecEnv([lambda: make_env(scenario)] * n_envs), info_keywords=("is_success",))
    if params["normalize"]:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, gamma=params["gamma"])
    return SAC(
        params["policy"],
        venv,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(params["replay_buffer_kwargs"]),
        policy_kwargs=dict(params["policy_kwargs"]),
        **{k: params[k] for k in SAC_KEYS},
        seed=seed,  # seeds torch, numpy, the action space and the envs (env i: seed + i)
        device="cpu",
        verbose=0,
    )


def train_sac_her(
    scenario: str = DEFAULT_SCENARIO,
    seed: int = 0,
    timesteps: int = 60_000,
    out_dir: Path | str = "runs/sac_her",
    *,
    eval_freq: int = 5000,
    eval_episodes: int = 40,
    config_file: Path | None = None,
    torch_threads: int = 1,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Train SAC + HER on ``scenario`` for ``timesteps`` env steps; returns the run's ``metadata.json``.

    The run folder is ``out_dir/<scene>/seed<seed>``; ``config_file`` replaces the shipped ``sac.yml``.
    """
    import torch

    from agents.callbacks import FixedSeedEval
    from agents.envs import make_env
    from agents.evaluate import VALIDATION_SEED
    from agents.train import _cpu_s, git_commit, versions

    torch.set_num_threads(torch_threads)
    params = hyperparameters(scenario, config_file)  # refuses a scene that is not an RL scene
    scene = load_scene(scenario).name
    run_dir = Path(out_dir) / scene / f"seed{seed}"
    if (run_dir / "model.zip").exists() and not overwrite:
        raise FileExistsError(f"{run_dir} already holds a trained model (overwrite=True replaces it)")
    if (run_dir / "eval_curve.csv").exists():
        (run_dir / "eval_curve.csv").unlink()  # a fresh curve: the evaluator appends
    run_dir.mkdir(parents=True, exist_ok=True)
    settings = {
        "algo": "sac_her",
        "scenario": scene,
        "seed": seed,
        "timesteps": timesteps,
        "eval_freq": eval_freq,
        "eval_episodes": eval_episodes,
        "hyperparameters_file": str(config_file) if config_file else "scenarios/zoo/sac.yml",
        "hyperparameters": params,
    }
    (run_dir / CONFIG_NAME).write_text(json.dumps(settings, indent=1) + "\n")
    model = build_model(scenario, seed, params)
    eval_env = make_env(scenario)
    evaluator = FixedSeedEval(eval_env, run_dir, scene, eval_freq, eval_episodes)
    wall0, cpu0 = time.perf_counter(), _cpu_s()
    model.learn(total_timesteps=timesteps, callback=evaluator)
    final = evaluator.final()
    wall, cpu = time.perf_counter() - wall0, _cpu_s() - cpu0
    model.save(run_dir / "model.zip", exclude=["replay_buffer"])
    norm = model.get_vec_normalize_env()
    if norm is not None:
        norm.save(str(run_dir / "vecnormalize.pkl"))
    train_wall = wall - evaluator.eval_wall_s
    meta = {
        "algo": "sac_her",
        "scenario": scene,
        "seed": seed,
        "env_seeds": [seed],
        "eval_seed": VALIDATION_SEED,
        "eval_episodes": eval_episodes,
        "timesteps": model.num_timesteps,
        "training_episodes": evaluator.episodes_done,
        "wall_s": round(wall, 3),
        "train_wall_s": round(train_wall, 3),
        "eval_wall_s": round(evaluator.eval_wall_s, 3),
        "cpu_s": round(cpu, 3),
        "env_steps_per_s": round(model.num_timesteps / train_wall, 1) if train_wall > 0 else None,
        "env_steps_per_cpu_s": round(model.num_timesteps / cpu, 1) if cpu > 0 else None,
        "torch_threads": torch_threads,
        "final_eval": final,
        "versions": versions(),
        "git_commit": git_commit(),
        "host": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "argv": sys.argv,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    (run_dir / "metadata.json").write_text(json.dumps(meta, indent=1) + "\n")
    model.get_env().close()
    eval_env.close()
    return meta


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--scenario", default=DEFAULT_SCENARIO, help="RL scene, reach or tool (default: %(default)s)"
    )
    p.add_argument("--timesteps", type=int, default=60_000, help="env steps (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="training seed (default: %(default)s)")
    p.add_argument("--out-dir", default="runs/sac_her", help="folder of runs (default: %(default)s)")
    p.add_argument("--eval-freq", type=int, default=5000, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=40, help="validation episodes per evaluation")
    p.add_argument("--config-file", type=Path, help="a sac.yml to read instead of the shipped one")
    p.add_argument("--force", action="store_true", help="overwrite a run folder that holds a model")
    args = p.parse_args(argv)
    meta = train_sac_her(
        args.scenario,
        args.seed,
        args.timesteps,
        args.out_dir,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        config_file=args.config_file,
        overwrite=args.force,
    )
    final = meta["final_eval"]
    print(
        f"{meta['scenario']} seed {meta['seed']}: {meta['timesteps']} steps in {meta['train_wall_s']:.0f} s"
        f" ({meta['env_steps_per_s']} env-steps/s, {meta['cpu_s']:.0f} CPU s); validation success"
        f" {final['success_rate']:.0%}, goal error {final['goal_error_mm']:.3f} mm"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
