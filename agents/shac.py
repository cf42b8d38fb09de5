"""A first-order policy learner for the reach task: short-horizon backpropagation through the physics.

APG-style analytic policy gradients (the short-horizon rollouts of SHAC, without its learned critic):
a small MLP policy ``obs -> tanh(...)`` in [-1, 1] is trained by Adam on the gradient of the task's own
reward terms, differentiated by autograd through the scene's physics on the torch backend.

One training round: ``num_envs`` episodes start from the native vector env's reset
(:class:`~cavity_env.envs.vector.CavityReachVectorEnv`, so probe sites, goals, the first observation and
the seeding are exactly the task's); their state, contact frames and patch weights are carried into
torch (:class:`DifferentiableReach`). The episodes then run ``episode_steps`` control periods on the
torch twin of the env's step: the observation (:meth:`~cavity_env.envs.task.Task.observe`), the
policy's action, the probe forces (:func:`agents.gradient_planner.action_to_forces`, the env's map),
the patch spreading and the scene's own integrator and substeps (:func:`~cavity_env.physics.
torch_backend.advance`). Every ``horizon`` periods the loss - minus the sum over that window of the
reward terms ``goal_distance`` and ``effort`` (:meth:`~cavity_env.envs.task.GoalTask.goal_terms`,
:meth:`~cavity_env.envs.task.Task.effort`), mean over the envs - is backpropagated through the window
(actions, observations and states inside it), Adam steps, and the state goes on detached. The
``success`` bonus is a step function (no gradient) and ``unstable`` has none either; they are left out
of the loss, and a window whose loss is not finite stops training with an error (divergence is never
skipped silently).

No critic: the value beyond the window is not estimated (SHAC's critic is left out). On the reach
scenes the body settles within a control period or two and PPO's tuned discount is 0.2, so a window of
one or two periods already sees nearly all of an action's effect.

Deterministic for a seed: torch's CPU kernels are, the network starts from ``torch.manual_seed(seed)``
and training episode ``i`` resets with seed ``seed * SEED_STRIDE + i`` (below the validation and test
seeds of :mod:`agents.evaluate`).

The trained :class:`ShacPolicy` has the evaluation loop's policy interface
(:class:`agents.policies.Policy`) and acts deterministically on the env's float32 observation.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from agents.evaluate import VALIDATION_SEED, Episode, aggregate, eval_seeds, run_episodes
from agents.gradient_planner import action_to_forces
from cavity_env.envs.task import Task
from cavity_env.envs.vector import CavityReachVectorEnv
from cavity_env.physics.torch_backend import TorchModel, advance
from cavity_env.scene import DEFAULT_SCENARIO

Tensor = torch.Tensor

Carried = tuple[Tensor, Tensor, Tensor]
"""What a rollout carries from one control period to the next: positions and velocities (B, N, 3) and
the last probe forces (B, K, 3), which the observation reports."""

SEED_STRIDE = 100_000
"""Training episodes per learner seed: episode ``i`` of seed ``s`` resets with ``s * SEED_STRIDE + i``."""


@dataclass(frozen=True)
class ShacConfig:
    """Hyper-parameters of one training run."""

    scenario: str = DEFAULT_SCENARIO
    """Reach scene name (``CavityReach-v0``)."""
    seed: int = 0
    """Network initialisation and training episodes (0 .. 9: training seeds stay below validation's)."""
    num_envs: int = 16
    """Envs B simulated together (a batch of episodes per round)."""
    horizon: int = 1
    """Control periods H per backpropagation window."""
    episode_steps: int = 10
    """Control periods of a training episode before new goals (the env's episodes are longer; the body
    settles within a few periods, so later periods teach little new)."""
    env_steps: int = 20_000
    """Budget: env control periods simulated (each ``[simulation] substeps`` integrator steps)."""
    learning_rate: float = 3e-3
    """Adam's step size at the start."""
    lr_final_fraction: float = 0.1
    """Step size at the end as a fraction of the start (linear decay over the budget)."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the MLP (tanh activations)."""
    max_grad_norm: float = 1.0
    """Gradient norm clip of each update."""
    dtype: str = "float32"
    """Precision of the torch rollout and the network: ``float32`` (measured on the sphere: 1.45x the speed
    of ``float64``, learning the same; docs/gradients.md) or ``float64`` (what the tests check against
    the env's step to round-off)."""
    eval_every: int = 2_000
    """Env steps between periodic validation evaluations (0: none)."""
    eval_episodes: int = 40
    """Validation episodes per periodic evaluation (seeds from :data:`agents.evaluate.VALIDATION_SEED`)."""
    stop_at: float = 0.0
    """Stop at the first periodic validation evaluation with at least this success rate (0: train the
    whole budget)."""

    def __post_init__(self) -> None:
        if not 0 <= self.seed < 10:
            raise ValueError(f"seed {self.seed}: allowed 0..9 (training episodes stay below the eval seeds)")
        if self.num_envs < 1 or self.horizon < 1 or self.episode_steps < self.horizon:
            raise ValueError("num_envs >= 1, horizon >= 1 and episode_steps >= horizon are required")
        if not 0.0 <= self.stop_at <= 1.0:
            raise ValueError(f"stop_at {self.stop_at}: a success rate in [0, 1] (0: no early stop)")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype {self.dtype!r}: expected 'float32' or 'float64'")


@dataclass(frozen=True)
class EpisodeTensors:
    """What a training round's episodes fix, as tensors (B envs)."""

    frames: Tensor
    """Contact frames (n, t1, t2) of the probe sites, (B, K, 3, 3)."""
    weights: Tensor
    """Force share of every vertex for each probe, (B, K, N)."""
    site_part: Tensor
    """The observation's probe sites and normals, (B, 6 K)."""
    desired: Tensor
    """Scaled goal marker displacements, (B, 3 M) (the env's float32 values)."""


class DifferentiableReach:
    """The reach task's step on the torch backend: observation, probe forces, physics, reward terms.

    The same arithmetic as the env's step (:meth:`cavity_env.envs.task.Task.act`,
    :meth:`~cavity_env.envs.task.Task.observe`, the scene's simulator and
    :meth:`~cavity_env.envs.task.Task.evaluate`), differentiable in the state and the action."""

    def __init__(self, task: Task, dtype: str = "float64") -> None:
        self.task = task
        self.tm = TorchModel.from_model(task.model, dtype=dtype)
        self.dtype = self.tm.rest_positions.dtype
        sim = task.scene.simulation
        self.dt_s, self.substeps, self.integrator = sim.dt_s, sim.substeps, sim.integrator
        self.markers = torch.as_tensor(np.asarray(task.markers), dtype=torch.long)
        self.marker_rest = torch.as_tensor(np.asarray(task.marker_rest), dtype=self.dtype)
        self.max_force_n = task.scene.probes.max_force_n

    def tensor(self, a: Any) -> Tensor:
        """``a`` as a tensor of the rollout's dtype."""
        return torch.as_tensor(np.asarray(a), dtype=self.dtype)

    def episodes(self, batch: Any) -> EpisodeTensors:
        """The episodes of a reach batch (:class:`~cavity_env.envs.batch.ReachBatch`) as tensors."""
        task, b = self.task, batch.sites.shape[0]
        site_part = np.concatenate(
            [task.site_positions[batch.sites].reshape(b, -1), task.normals[batch.sites].reshape(b, -1)],
            axis=1,
        )
        return EpisodeTensors(
            frames=self.tensor(batch.frames),
            weights=self.tensor(batch.weights),
            site_part=self.tensor(site_part),
            desired=self.tensor(batch.desired),
        )

    def achieved(self, x: Tensor) -> Tensor:
        """Scaled marker displacements (B, 3 M) from positions (B, N, 3), m."""
        return (x[:, self.markers] - self.marker_rest).reshape(x.shape[0], -1) / self.task.length_scale_m

    def observe(self, x: Tensor, v: Tensor, ep: EpisodeTensors, forces: Tensor) -> Tensor:
        """The flat observation (B, 6 M + 9 K) of :meth:`~cavity_env.envs.task.Task.observe`."""
        b = x.shape[0]
        velocity = v[:, self.markers].reshape(b, -1) * self.task.velocity_scale
        return torch.cat(
            [self.achieved(x), velocity, ep.site_part, forces.reshape(b, -1) / self.max_force_n], dim=1
        )

    def step(self, x: Tensor, v: Tensor, ep: EpisodeTensors, action: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """One control period under actions (B, K * P) in [-1, 1]: ``(x, v, probe forces (B, K, 3))``."""
        forces = action_to_forces(self.task, ep.frames, action)
        f_ext = torch.einsum("bkn,bkc->bnc", ep.weights, forces)
        x, v = advance(self.tm, x, v, self.dt_s, self.substeps, self.integrator, f_ext)
        return x, v, forces

    def reward_terms(self, x: Tensor, ep: EpisodeTensors, forces: Tensor) -> dict[str, Tensor]:
        """The differentiable weighted reward terms ``goal_distance`` and ``effort``, each (B,)."""
        task = self.task
        diff = (self.achieved(x) - ep.desired).reshape(x.shape[0], -1, 3)
        # RMS error; the tiny floor keeps sqrt's derivative finite at an exact hit.
        error_m = torch.sqrt((diff * diff).sum(-1).mean(-1) + 1e-20) * task.length_scale_m
        f = forces / self.max_force_n
        effort = (f * f).sum(-1).mean(-1)
        w = task.scene.reward
        # the env's divisor: the threshold, or each goal's own tolerance ([reward] goal_distance_scale)
        scale = task.goal_distance_scale_m(ep.desired.detach().cpu().numpy())
        scale = torch.as_tensor(scale, dtype=error_m.dtype, device=error_m.device)
        return {
            "goal_distance": -w.goal_distance_weight * error_m / scale,
            "effort": -w.effort_weight * effort,
        }


class PolicyNet(torch.nn.Module):
    """MLP ``(observation, desired goal, desired - achieved) -> action`` in [-1, 1] (tanh output)."""

    def __init__(self, task: Task, hidden: tuple[int, ...], dtype: torch.dtype) -> None:
        super().__init__()
        self.goal_dim = task.goal_dim
        sizes = (task.obs_dim + 2 * task.goal_dim, *hidden)
        layers: list[torch.nn.Module] = []
        for n_in, n_out in itertools.pairwise(sizes):
            layers += [torch.nn.Linear(n_in, n_out, dtype=dtype), torch.nn.Tanh()]
        out = torch.nn.Linear(sizes[-1], task.action_dim, dtype=dtype)
        with torch.no_grad():
            out.weight.mul_(0.1)
            out.bias.zero_()
            if task.scene.probes.mode == "push":
                # A push's normal component acts only above 0 (the env clips it): start mid-range, where
                # its gradient is alive, as the gradient planner's first guess does.
                out.bias[0 :: task.components] = math.atanh(0.5)
        self.body = torch.nn.Sequential(*layers, out)

    def forward(self, observation: Tensor, desired: Tensor) -> Tensor:
        """Actions (B, A) from observations (B, obs_dim) and desired goals (B, 3 M)."""
        achieved = observation[:, : self.goal_dim]
        return torch.tanh(self.body(torch.cat([observation, desired, desired - achieved], dim=1)))


class ShacPolicy:
    """A trained :class:`PolicyNet` with the evaluation loop's policy interface (deterministic)."""

    name = "shac"

    def __init__(self, net: PolicyNet) -> None:
        self.net = net
        self.dtype = next(net.parameters()).dtype

    def reset(self, obs: dict[str, np.ndarray], seed: int) -> None:
        """Nothing to reset (the MLP has no memory)."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The action (A,) float32 for one env's Dict observation."""
        with torch.no_grad():
            o = torch.as_tensor(obs["observation"], dtype=self.dtype)[None]
            d = torch.as_tensor(obs["desired_goal"], dtype=self.dtype)[None]
            return self.net(o, d)[0].numpy().astype(np.float32)


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    policy: ShacPolicy
    """The trained policy."""
    config: ShacConfig
    """The run's config."""
    env_steps: int
    """Env control periods simulated in training."""
    episodes: int
    """Training episodes started."""
    updates: int
    """Adam steps."""
    train_wall_s: float
    """Training wall-clock, s (periodic evaluations excluded)."""
    train_cpu_s: float
    """Training CPU time of this process, s (evaluations excluded)."""
    losses: list[float] = field(default_factory=list)
    """Loss of every update."""
    curve: list[dict[str, float]] = field(default_factory=list)
    """Periodic validation evaluations (the :data:`agents.curves.CURVE_FIELDS` columns)."""


def window_loss(
    net: PolicyNet, sim: DifferentiableReach, ep: EpisodeTensors, state: Carried, horizon: int
) -> tuple[Tensor, Carried]:
    """Minus the sum over ``horizon`` control periods of the differentiable reward terms (mean over
    the envs) from ``state``, and the state reached."""
    x, v, forces = state
    loss = torch.zeros((), dtype=sim.dtype)
    for _ in range(horizon):
        action = net(sim.observe(x, v, ep, forces), ep.desired)
        x, v, forces = sim.step(x, v, ep, action)
        terms = sim.reward_terms(x, ep, forces)
        loss = loss - (terms["goal_distance"] + terms["effort"]).mean()
    return loss, (x, v, forces)


def validate(policy: ShacPolicy, env: Any, episodes: int, seed: int = VALIDATION_SEED) -> list[Episode]:
    """``episodes`` episodes of ``env`` from ``seed`` (the evaluation loop of :mod:`agents.evaluate`)."""
    return run_episodes(env, policy, eval_seeds(episodes, seed))


def train(
    config: ShacConfig,
    eval_env: Any | None = None,
    log: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train a policy on ``config.scenario`` (see the module docstring); with ``eval_env`` (a
    ``CavityReach-v0`` env of the same scene) evaluate it every ``eval_every`` env steps on the
    validation seeds."""
    torch.manual_seed(config.seed)
    venv = CavityReachVectorEnv(num_envs=config.num_envs, scenario=config.scenario)
    task: Task = venv.task
    sim = DifferentiableReach(task, config.dtype)
    net = PolicyNet(task, config.hidden, sim.dtype)
    policy = ShacPolicy(net)
    opt = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    per_update = config.num_envs * config.horizon
    total_updates = max(1, math.ceil(config.env_steps / per_update))
    result = TrainResult(policy, config, 0, 0, 0, 0.0, 0.0)

    def evaluate_now() -> None:
        if eval_env is None or config.eval_every <= 0:
            return
        t0 = time.perf_counter()
        summary = aggregate(
            validate(policy, eval_env, config.eval_episodes), config.scenario, "shac", VALIDATION_SEED, 0.0
        )
        row = {
            "timesteps": float(result.env_steps),
            "episodes": float(result.episodes),
            "wall_s": result.train_wall_s,
            "success_rate": summary["success_rate"],
            "goal_error_mm": summary["goal_error_mm"],
            "effort": summary["effort"],
            "steps_to_success": summary["steps_to_success"] or float("nan"),
            "eval_wall_s": time.perf_counter() - t0,
        }
        result.curve.append(row)
        if log is not None:
            log(
                f"  {config.scenario} seed {config.seed}: {result.env_steps} env steps,"
                f" {result.train_wall_s:.0f} s: validation success {row['success_rate']:.0%},"
                f" error {row['goal_error_mm']:.3f} mm"
            )

    evaluate_now()
    next_eval = config.eval_every
    while result.updates < total_updates:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        first = config.seed * SEED_STRIDE + result.episodes
        if first + config.num_envs > (config.seed + 1) * SEED_STRIDE:
            raise RuntimeError(f"more than {SEED_STRIDE} training episodes for one seed")
        venv.reset(seed=[first + b for b in range(config.num_envs)])
        result.episodes += config.num_envs
        ep = sim.episodes(venv.batch)
        x, v = sim.tensor(venv.batch.physics.x), sim.tensor(venv.batch.physics.v)
        forces = torch.zeros(ep.frames.shape[:-1], dtype=sim.dtype)
        for _ in range(config.episode_steps // config.horizon):
            lr = config.learning_rate * (
                1.0 - (1.0 - config.lr_final_fraction) * result.updates / total_updates
            )
            for group in opt.param_groups:
                group["lr"] = lr
            loss, (x, v, forces) = window_loss(net, sim, ep, (x, v, forces), config.horizon)
            if not torch.isfinite(loss):
                raise RuntimeError(
                    f"{config.scenario} seed {config.seed}: non-finite loss at update {result.updates}"
                    " (the torch rollout diverged)"
                )
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), config.max_grad_norm)
            opt.step()
            x, v, forces = x.detach(), v.detach(), forces.detach()
            result.losses.append(float(loss.detach()) / config.horizon)
            result.updates += 1
            result.env_steps += per_update
            if result.updates >= total_updates:
                break
        result.train_wall_s += time.perf_counter() - wall0
        result.train_cpu_s += time.process_time() - cpu0
        if config.eval_every > 0 and (result.env_steps >= next_eval or result.updates >= total_updates):
            evaluate_now()
            while next_eval <= result.env_steps:
                next_eval += config.eval_every
            if result.curve and 0.0 < config.stop_at <= result.curve[-1]["success_rate"]:
                break
    venv.close()
    return result


def config_dict(config: ShacConfig) -> dict[str, Any]:
    """The config as a JSON-ready dict."""
    out = asdict(config)
    out["hidden"] = list(config.hidden)
    return out
