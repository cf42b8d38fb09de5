"""PPO from Ray RLlib (new API stack) on the native vector env: one batched env per env runner.

Each RLlib env runner builds its envs with ``gym.make_vec(..., vectorization_mode="vector_entry_point")``,
so it gets one :class:`cavity_env.envs.CavityReachVectorEnv` of ``--envs-per-runner`` envs (one physics
call steps them all) instead of a loop over single envs. The env creator flattens the goal-conditioned
Dict observation with Gymnasium's vector ``FlattenObservation``, because RLlib's default encoders take a
Box only. The vector env keeps Gymnasium's default ``NEXT_STEP`` autoreset, the one RLlib's sampler
expects (the observation after an episode's end is the next episode's first).

Install it in its own venv: ``ray[rllib]`` pins its own Gymnasium (1.2.2 for ray 2.61), and RLlib needs
torch::

    python -m venv .venv-rllib
    .venv-rllib/bin/pip install "ray[rllib]==2.61.0" torch cavity-env   # or -e . in a checkout

Run it in-process (a local Ray instance is started and stopped)::

    .venv-rllib/bin/python examples/rllib_ppo.py --iterations 20

or against a running cluster: ``ray start --head`` on this machine (``--address auto``), or on a
multi-node cluster's head, with ``ray start --address HEAD:6379`` on each worker node (every node needs
the same venv, with cavity-env installed); then ``--address HEAD:6379 --num-env-runners 16``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from typing import Any

ENV_NAME = "cavity-reach-flat"
"""The name the env creator is registered under with Ray."""


def make_flat_vector_env(env_config: dict[str, Any]) -> Any:
    """RLlib's env creator: the native vector env of ``num_envs`` envs with a flat Box observation.

    RLlib calls it with ``env_config`` plus ``num_envs``; ``env_id`` names the CavityReach id,
    ``env_kwargs`` goes to ``gym.make_vec`` (``scenario``, ``overrides``, ...) and ``numba_threads``
    (default 1) sets the physics kernels' threads. Imports inside, because it
    runs in each env runner's process, on whichever node Ray placed it.
    """
    import gymnasium as gym
    import numba

    import cavity_env  # noqa: F401 (registers the ids in this worker)

    # An env runner holds one CPU: more kernel threads would only spin against the runner's own work.
    threads = min(int(env_config.get("numba_threads", 1)), numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    numba.set_num_threads(threads)

    venv = gym.make_vec(
        env_config.get("env_id", "CavityReach-v0"),
        num_envs=int(env_config.get("num_envs", 1)),
        vectorization_mode="vector_entry_point",
        **dict(env_config.get("env_kwargs", {})),
    )
    return gym.wrappers.vector.FlattenObservation(venv)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join (HOST:PORT, or 'auto' for one started here with 'ray start --head');"
        " default: start a local Ray instance for this run",
    )
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local instance (no --address)")
    p.add_argument("--env-id", default="CavityReach-Sphere-v0", help="registered CavityReach id")
    p.add_argument("--num-env-runners", type=int, default=1, help="remote env runners (1 CPU each)")
    p.add_argument("--envs-per-runner", type=int, default=16, help="envs in each runner's vector env")
    p.add_argument("--iterations", type=int, default=10, help="training iterations")
    p.add_argument("--train-batch-size", type=int, default=2048, help="env steps per iteration")
    p.add_argument("--minibatch-size", type=int, default=128)
    p.add_argument("--num-epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.2, help="short horizon: the body settles in ~1 step")
    p.add_argument("--lambda", dest="lambda_", type=float, default=0.9, help="GAE lambda")
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256], help="MLP widths")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--checkpoint", default=None, help="save the trained algorithm here (pickles: load only your own)"
    )
    return p.parse_args(argv)


def build_config(args: argparse.Namespace) -> Any:
    """The ``PPOConfig`` of the run (the new API stack is RLlib's default)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"env_id": args.env_id})
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.envs_per_runner,
            gym_env_vectorize_mode="vector_entry_point",
            rollout_fragment_length="auto",
        )
        .learners(num_learners=0)  # one local learner in the driver (CPU); raise it on a cluster
        .training(
            train_batch_size_per_learner=args.train_batch_size,
            minibatch_size=args.minibatch_size,
            num_epochs=args.num_epochs,
            lr=args.lr,
            gamma=args.gamma,
            lambda_=args.lambda_,
        )
        .rl_module(
            model_config=DefaultModelConfig(
                fcnet_hiddens=list(args.hidden), fcnet_activation="tanh", vf_share_layers=False
            )
        )
        .debugging(seed=args.seed)
    )


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Train for ``--iterations``; print one line per iteration and return a summary."""
    args = parse_args(argv)
    import ray
    from ray.tune.registry import register_env

    t0 = time.perf_counter()
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.num_cpus)
    register_env(ENV_NAME, make_flat_vector_env)
    algo = build_config(args).build_algo()
    build_s = time.perf_counter() - t0
    iteration_s: list[float] = []
    result: dict[str, Any] = {}
    for i in range(1, args.iterations + 1):
        t = time.perf_counter()
        result = algo.train()
        iteration_s.append(time.perf_counter() - t)
        runners = result.get("env_runners", {})
        print(
            f"iteration {i}/{args.iterations}  env steps {runners.get('num_env_steps_sampled_lifetime')}"
            f"  episode return mean {runners.get('episode_return_mean')}  {iteration_s[-1]:.1f} s",
            flush=True,
        )
    runners = result.get("env_runners", {})
    summary: dict[str, Any] = {
        "iterations": args.iterations,
        "env_steps": runners.get("num_env_steps_sampled_lifetime"),
        "episodes": runners.get("num_episodes_lifetime"),
        "episode_return_mean": runners.get("episode_return_mean"),
        "build_s": build_s,
        "iteration_s": iteration_s,
        "cluster_cpus": ray.cluster_resources().get("CPU"),
    }
    if args.checkpoint:
        summary["checkpoint"] = str(algo.save_to_path(args.checkpoint))
    algo.stop()
    ray.shutdown()
    return summary


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:])))
