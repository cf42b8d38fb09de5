"""PPO on the native vector env in one file, laid out as CleanRL's ``ppo_continuous_action.py``.

An ``Args`` dataclass, an ``Agent`` with separate actor and critic MLPs, one rollout buffer, GAE, the
clipped surrogate, and a loop of ``num_iterations`` updates; torch on the CPU. What differs from CleanRL,
and why:

* The envs are ``CavityReach``'s native vector env (``gym.make_vec(..., vectorization_mode=
  "vector_entry_point")``: one batched physics call steps all ``num_envs`` envs) instead of a
  ``SyncVectorEnv`` of single envs, wrapped with Gymnasium's *vector* wrappers: ``FlattenObservation``
  (the goal-conditioned Dict becomes one Box), ``ClipAction``, ``NormalizeObservation`` (with a clip to
  +-10) and ``NormalizeReward`` (with a clip to +-10), as CleanRL does per env.
* The vector env resets in Gymnasium 1.x's ``NEXT_STEP`` mode (the only one ``NormalizeObservation``
  accepts): the step that ends an episode returns that episode's last observation, and the *next*
  step resets the env, ignores its action and returns reward 0. Those reset steps are masked out of
  the loss, and GAE bootstraps a truncated episode from the value of its real last observation
  (``V(final obs)``), while a terminated one does not bootstrap.
* Defaults are the tuned PPO numbers of the sphere scene (a short horizon, gamma 0.2: the body settles
  within about one control step), not CleanRL's MuJoCo defaults.

Run ``python examples/cleanrl_ppo.py --help``; e.g. ``python examples/cleanrl_ppo.py --env-id
CavityReach-Colon-v0 --total-timesteps 100000``. It needs ``torch`` (the ``train`` extra).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import random
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numba
import numpy as np
import torch
from torch import nn
from torch.distributions.normal import Normal

import cavity_env  # noqa: F401 (registers the CavityReach ids)


@dataclass
class Args:
    """Every setting of a run; each field is a ``--kebab-case`` command-line option."""

    exp_name: str = "cleanrl_ppo"
    """Name of the experiment (the run folder is ``<exp_name>__<env_id>__<seed>``)."""
    seed: int = 1
    """Seed of python, numpy, torch and the envs (env ``b`` gets ``seed + b``)."""
    torch_deterministic: bool = True
    """``torch.backends.cudnn.deterministic`` (kept from CleanRL; the run is on the CPU)."""
    torch_threads: int = 1
    """Torch intra-op threads: the env, not the small MLP, is the cost; more threads fight it."""
    numba_threads: int = 1
    """Threads of the physics kernels. With more, their OpenMP threads spin between calls and take the
    CPU from torch's update: on two shared cores that made whole runs 10x slower."""
    tensorboard: bool = False
    """Write TensorBoard scalars under ``runs/`` (needs the ``tensorboard`` package)."""
    save_model: bool = False
    """Save the agent's weights and the observation normaliser's statistics at the end."""

    env_id: str = "CavityReach-Sphere-v0"
    """A registered CavityReach id (``CavityReach-v0``, ``CavityReach-Stomach-v0``, ...)."""
    total_timesteps: int = 200_000
    """Env steps of the whole run (all envs together)."""
    learning_rate: float = 1e-3
    """Adam step size at the start."""
    num_envs: int = 16
    """Envs in the native vector env (one batched physics call)."""
    num_steps: int = 128
    """Steps per env in each rollout."""
    anneal_lr: bool = True
    """Decay the step size linearly to zero over the run."""
    gamma: float = 0.2
    """Discount factor."""
    gae_lambda: float = 0.9
    """GAE bias-variance trade-off."""
    num_minibatches: int = 16
    """Minibatches per epoch."""
    update_epochs: int = 10
    """Passes over each rollout."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    clip_coef: float = 0.2
    """Surrogate clipping coefficient."""
    clip_vloss: bool = True
    """Clip the value loss as in the PPO paper's implementation."""
    ent_coef: float = 0.0
    """Entropy bonus weight."""
    vf_coef: float = 0.5
    """Value loss weight."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    target_kl: float | None = None
    """Stop an update's epochs early once the approximate KL exceeds this (None: never)."""
    hidden_size: int = 256
    """Width of the two hidden tanh layers of actor and critic."""
    log_std_init: float = -1.0
    """Initial log standard deviation of the Gaussian policy."""

    # Filled in at run time.
    batch_size: int = 0
    """``num_envs * num_steps``."""
    minibatch_size: int = 0
    """``batch_size // num_minibatches``."""
    num_iterations: int = 0
    """``total_timesteps // batch_size``."""


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """``Args`` from the command line (CleanRL uses tyro; argparse keeps the dependencies to torch)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for field in dataclasses.fields(Args):
        if field.name in ("batch_size", "minibatch_size", "num_iterations"):
            continue
        flag = "--" + field.name.replace("_", "-")
        default = field.default
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default)
        elif field.name == "target_kl":
            parser.add_argument(flag, type=float, default=default)
        else:
            parser.add_argument(flag, type=type(default), default=default)
    return Args(**vars(parser.parse_args(argv)))


def make_envs(args: Args) -> gym.vector.VectorEnv:
    """The native vector env with CleanRL's wrappers, as their vector versions."""
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs, vectorization_mode="vector_entry_point")
    envs = gym.wrappers.vector.FlattenObservation(envs)  # Dict -> Box (NEXT_STEP or DISABLED only)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs = gym.wrappers.vector.ClipAction(envs)
    envs = gym.wrappers.vector.NormalizeObservation(envs)  # requires NEXT_STEP
    envs = gym.wrappers.vector.TransformObservation(envs, lambda obs: np.clip(obs, -10, 10))
    envs = gym.wrappers.vector.NormalizeReward(envs, gamma=args.gamma)
    envs = gym.wrappers.vector.ClipReward(envs, min_reward=-10.0, max_reward=10.0)
    return envs


def layer_init(layer: nn.Linear, std: float = float(np.sqrt(2)), bias_const: float = 0.0) -> nn.Linear:
    """Orthogonal weights, constant bias (CleanRL's initialisation)."""
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    """Separate actor (Gaussian mean, state-independent log std) and critic MLPs."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, log_std_init: float) -> None:
        super().__init__()
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_dim, hidden)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden, hidden)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden, 1), std=1.0),
        )
        self.actor_mean = nn.Sequential(
            layer_init(nn.Linear(obs_dim, hidden)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden, hidden)),
            nn.Tanh(),
            layer_init(nn.Linear(hidden, act_dim), std=0.01),
        )
        self.actor_logstd = nn.Parameter(torch.full((1, act_dim), float(log_std_init)))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        """V(x), (B, 1)."""
        return self.critic(x)

    def get_action_and_value(
        self, x: torch.Tensor, action: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """A sampled (or the given) action, its log-probability, the entropy and V(x)."""
        action_mean = self.actor_mean(x)
        action_std = torch.exp(self.actor_logstd.expand_as(action_mean))
        probs = Normal(action_mean, action_std)
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action).sum(1), probs.entropy().sum(1), self.critic(x)


def main(args: Args) -> dict[str, Any]:
    """Train; return a summary (iterations, env steps, steps/s, the last episodes' return and success)."""
    args.batch_size = int(args.num_envs * args.num_steps)
    args.minibatch_size = int(args.batch_size // args.num_minibatches)
    args.num_iterations = args.total_timesteps // args.batch_size
    if args.num_iterations < 1 or args.minibatch_size < 1:
        raise ValueError(
            f"total_timesteps {args.total_timesteps} must be >= num_envs * num_steps = {args.batch_size},"
            f" and num_minibatches {args.num_minibatches} <= that"
        )
    run_name = f"{args.exp_name}__{args.env_id}__{args.seed}__{int(time.time())}"
    writer: Any = None
    if args.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(f"runs/{run_name}")
        table = "\n".join(f"|{k}|{v}|" for k, v in vars(args).items())
        writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{table}")

    random.seed(args.seed)
    rng = np.random.default_rng(args.seed)  # minibatch shuffles
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    torch.set_num_threads(args.torch_threads)
    numba.set_num_threads(min(args.numba_threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    device = torch.device("cpu")

    envs = make_envs(args)
    assert isinstance(envs.single_action_space, gym.spaces.Box), "only continuous actions are supported"
    assert isinstance(envs.single_observation_space, gym.spaces.Box), "FlattenObservation gives a Box"
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    act_dim = int(np.prod(envs.single_action_space.shape))
    agent = Agent(obs_dim, act_dim, args.hidden_size, args.log_std_init).to(device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    # Rollout storage: row t holds the observation before step t and what step t returned.
    obs = torch.zeros((args.num_steps, args.num_envs, obs_dim))
    actions = torch.zeros((args.num_steps, args.num_envs, act_dim))
    logprobs = torch.zeros((args.num_steps, args.num_envs))
    rewards = torch.zeros((args.num_steps, args.num_envs))
    terminated = torch.zeros((args.num_steps, args.num_envs))
    ended = torch.zeros((args.num_steps, args.num_envs))  # terminated or truncated at step t
    reset_step = torch.zeros((args.num_steps, args.num_envs), dtype=torch.bool)  # NEXT_STEP reset step
    values = torch.zeros((args.num_steps, args.num_envs))

    global_step = 0
    start_time = time.time()
    next_obs_np, _ = envs.reset(seed=args.seed)
    next_obs = torch.as_tensor(next_obs_np, dtype=torch.float32)
    next_autoreset = torch.zeros(args.num_envs, dtype=torch.bool)  # the next step resets these envs
    episodic_returns: list[float] = []
    episodic_success: list[float] = []

    for iteration in range(1, args.num_iterations + 1):
        if args.anneal_lr:
            frac = 1.0 - (iteration - 1.0) / args.num_iterations
            optimizer.param_groups[0]["lr"] = frac * args.learning_rate

        for step in range(args.num_steps):
            global_step += args.num_envs
            obs[step] = next_obs
            reset_step[step] = next_autoreset
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
                values[step] = value.flatten()
            actions[step] = action
            logprobs[step] = logprob

            next_obs_np, reward, term, trunc, infos = envs.step(action.numpy())
            done = np.logical_or(term, trunc)
            rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
            terminated[step] = torch.as_tensor(term, dtype=torch.float32)
            ended[step] = torch.as_tensor(done, dtype=torch.float32)
            next_obs = torch.as_tensor(next_obs_np, dtype=torch.float32)
            next_autoreset = torch.as_tensor(done)

            if "_episode" in infos:
                for b in np.flatnonzero(infos["_episode"]):
                    episodic_returns.append(float(infos["episode"]["r"][b]))
                    episodic_success.append(float(infos["is_success"][b]))
                    if writer is not None:
                        writer.add_scalar("charts/episodic_return", infos["episode"]["r"][b], global_step)
                        writer.add_scalar("charts/episodic_length", infos["episode"]["l"][b], global_step)
                        writer.add_scalar("charts/is_success", float(infos["is_success"][b]), global_step)

        # GAE over the real steps. Row t's successor observation is obs[t + 1] (next_obs after the
        # last row); after an episode end it is that episode's final observation (NEXT_STEP), so a
        # truncated episode bootstraps from it and a terminated one does not.
        with torch.no_grad():
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages = torch.zeros_like(rewards)
            lastgaelam = torch.zeros(args.num_envs)
            for t in reversed(range(args.num_steps)):
                nextvalues = next_value[0] if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * (1.0 - terminated[t]) - values[t]
                lastgaelam = delta + args.gamma * args.gae_lambda * (1.0 - ended[t]) * lastgaelam
                lastgaelam = torch.where(reset_step[t], 0.0, lastgaelam)
                advantages[t] = lastgaelam
            returns = advantages + values

        # Flatten the batch and keep the real steps only (reset steps carry no decision).
        valid = ~reset_step.reshape(-1)
        b_obs = obs.reshape((-1, obs_dim))[valid]
        b_logprobs = logprobs.reshape(-1)[valid]
        b_actions = actions.reshape((-1, act_dim))[valid]
        b_advantages = advantages.reshape(-1)[valid]
        b_returns = returns.reshape(-1)[valid]
        b_values = values.reshape(-1)[valid]
        n_valid = len(b_obs)

        b_inds = np.arange(n_valid)
        clipfracs: list[float] = []
        approx_kl = old_approx_kl = pg_loss = v_loss = entropy_loss = torch.zeros(())
        for _epoch in range(args.update_epochs):
            rng.shuffle(b_inds)
            for mb_inds in np.array_split(b_inds, args.num_minibatches):
                if len(mb_inds) < 2:
                    continue
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                    b_obs[mb_inds], b_actions[mb_inds]
                )
                logratio = newlogprob - b_logprobs[mb_inds]
                ratio = logratio.exp()

                with torch.no_grad():
                    # calculate approx_kl http://joschu.net/blog/kl-approx.html
                    old_approx_kl = (-logratio).mean()
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs += [((ratio - 1.0).abs() > args.clip_coef).float().mean().item()]

                mb_advantages = b_advantages[mb_inds]
                if args.norm_adv:
                    mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)

                # Policy loss
                pg_loss1 = -mb_advantages * ratio
                pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
                pg_loss = torch.max(pg_loss1, pg_loss2).mean()

                # Value loss
                newvalue = newvalue.view(-1)
                if args.clip_vloss:
                    v_loss_unclipped = (newvalue - b_returns[mb_inds]) ** 2
                    v_clipped = b_values[mb_inds] + torch.clamp(
                        newvalue - b_values[mb_inds], -args.clip_coef, args.clip_coef
                    )
                    v_loss_clipped = (v_clipped - b_returns[mb_inds]) ** 2
                    v_loss = 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
                else:
                    v_loss = 0.5 * ((newvalue - b_returns[mb_inds]) ** 2).mean()

                entropy_loss = entropy.mean()
                loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef

                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

            if args.target_kl is not None and approx_kl > args.target_kl:
                break

        y_pred, y_true = b_values.numpy(), b_returns.numpy()
        var_y = np.var(y_true)
        explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y
        sps = int(global_step / (time.time() - start_time))
        recent = episodic_success[-4 * args.num_envs :]
        print(
            f"iteration {iteration}/{args.num_iterations}  step {global_step}  SPS {sps}"
            f"  episodes {len(episodic_returns)}"
            f"  success (last {len(recent)}) {np.mean(recent) if recent else float('nan'):.2f}"
        )
        if writer is not None:
            writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], global_step)
            writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
            writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
            writer.add_scalar("losses/entropy", entropy_loss.item(), global_step)
            writer.add_scalar("losses/old_approx_kl", old_approx_kl.item(), global_step)
            writer.add_scalar("losses/approx_kl", approx_kl.item(), global_step)
            writer.add_scalar("losses/clipfrac", float(np.mean(clipfracs)) if clipfracs else 0.0, global_step)
            writer.add_scalar("losses/explained_variance", explained_var, global_step)
            writer.add_scalar("charts/SPS", sps, global_step)

    summary: dict[str, Any] = {
        "iterations": args.num_iterations,
        "global_step": global_step,
        "steps_per_s": global_step / (time.time() - start_time),
        "episodes": len(episodic_returns),
        "mean_return_last": float(np.mean(episodic_returns[-args.num_envs :])) if episodic_returns else None,
        "success_rate_last": float(np.mean(episodic_success[-4 * args.num_envs :]))
        if episodic_success
        else None,
    }
    if args.save_model:
        path = Path("runs") / run_name / f"{args.exp_name}.cleanrl_model"
        path.parent.mkdir(parents=True, exist_ok=True)
        norm = envs
        while not isinstance(norm, gym.wrappers.vector.NormalizeObservation):
            norm = norm.env  # type: ignore[attr-defined]
        rms = norm.obs_rms
        # Plain tensors and arrays only: load with torch.load(path, weights_only=True).
        torch.save(
            {
                "agent": agent.state_dict(),
                "obs_mean": torch.as_tensor(rms.mean),
                "obs_var": torch.as_tensor(rms.var),
            },
            path,
        )
        summary["model_path"] = str(path)
    envs.close()
    if writer is not None:
        writer.close()
    return summary


if __name__ == "__main__":
    print(json.dumps(main(parse_args(sys.argv[1:]))))
