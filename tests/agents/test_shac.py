"""The first-order policy learner: its training rollout is the env's step (float64, to round-off), its
updates lower the loss on a fixed batch, a seed fixes its parameters, and its policy runs in the
evaluation loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from agents.envs import make_env  # noqa: E402
from agents.evaluate import run_episodes  # noqa: E402
from agents.shac import (  # noqa: E402
    DifferentiableReach,
    PolicyNet,
    ShacConfig,
    ShacPolicy,
    train,
    window_loss,
)
from cavity_env.envs.vector import CavityReachVectorEnv  # noqa: E402

TINY = ShacConfig(num_envs=4, episode_steps=2, env_steps=16, eval_every=0, hidden=(16,))


@pytest.mark.parametrize(
    ("scenario", "overrides"),
    [
        ("sphere", {}),  # frictionless push
        ("stomach", {}),  # push with friction
        ("sphere", {"reward.goal_distance_scale": "tolerance"}),  # each goal's own scale
    ],
)
def test_rollout_is_the_envs_step(scenario: str, overrides: dict[str, object]) -> None:
    """From the vector env's reset, three periods of the torch twin (float64) under the same actions give
    the env's observations, probe forces, states and reward terms."""
    venv = CavityReachVectorEnv(num_envs=3, scenario=scenario, overrides=overrides)
    obs, _ = venv.reset(seed=[11, 12, 13])
    task = venv.task
    sim = DifferentiableReach(task, "float64")
    ep = sim.episodes(venv.batch)
    x, v = sim.tensor(venv.batch.physics.x), sim.tensor(venv.batch.physics.v)
    forces = torch.zeros(ep.frames.shape[:-1], dtype=torch.float64)
    rng = np.random.default_rng(0)
    for _ in range(3):
        got_obs = sim.observe(x, v, ep, forces).numpy()
        # The env casts its float64 observation to float32: equal to that rounding.
        np.testing.assert_allclose(got_obs, obs["observation"], rtol=6e-8, atol=1e-12)
        np.testing.assert_array_equal(ep.desired.numpy(), obs["desired_goal"])
        action = rng.uniform(-1.0, 1.0, (3, task.action_dim)).astype(np.float32)  # the action space's
        x, v, forces = sim.step(x, v, ep, torch.as_tensor(action.astype(np.float64)))
        obs, _, _, _, info = venv.step(action)
        np.testing.assert_allclose(forces.numpy(), venv.batch.forces, rtol=1e-14, atol=1e-16)
        scale = np.abs(venv.batch.physics.x).max()
        np.testing.assert_allclose(x.numpy(), venv.batch.physics.x, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(v.numpy(), venv.batch.physics.v, rtol=1e-9, atol=1e-12)
        terms = sim.reward_terms(x, ep, forces)
        np.testing.assert_allclose(terms["effort"].numpy(), info["reward_effort"], rtol=1e-12)
        # The env's error reads the float32 observation: equal to float32 rounding.
        np.testing.assert_allclose(terms["goal_distance"].numpy(), info["reward_goal_distance"], rtol=2e-5)
    venv.close()


def test_updates_lower_the_loss_on_a_fixed_batch() -> None:
    """Twenty Adam steps on one batch of episodes from rest lower its one-period loss."""
    torch.manual_seed(0)
    venv = CavityReachVectorEnv(num_envs=8, scenario="sphere")
    venv.reset(seed=list(range(8)))
    sim = DifferentiableReach(venv.task, "float64")
    ep = sim.episodes(venv.batch)
    x, v = sim.tensor(venv.batch.physics.x), sim.tensor(venv.batch.physics.v)
    start = (x, v, torch.zeros(ep.frames.shape[:-1], dtype=torch.float64))
    net = PolicyNet(venv.task, (32,), torch.float64)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(20):
        loss, _ = window_loss(net, sim, ep, start, 1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.9 * losses[0]
    venv.close()


def test_same_seed_same_parameters() -> None:
    """Two runs of a seed end with equal parameters and losses; another seed does not."""
    a, b = train(TINY), train(TINY)
    c = train(replace(TINY, seed=1))
    assert a.updates == 4 and a.env_steps == 16 and a.episodes == 8
    assert a.losses == b.losses
    for name, pa in a.policy.net.state_dict().items():
        assert torch.equal(pa, b.policy.net.state_dict()[name]), name
    other = c.policy.net.state_dict()
    assert not all(torch.equal(pa, other[name]) for name, pa in a.policy.net.state_dict().items())


def test_policy_runs_in_the_evaluation_loop() -> None:
    """The trained policy acts in [-1, 1] (float32) and the evaluation loop runs its episodes, the same
    for the same seed; the periodic validation fills the learning curve."""
    env = make_env("sphere")
    result = train(replace(TINY, eval_every=8, eval_episodes=1), env)
    assert [row["timesteps"] for row in result.curve] == [0.0, 8.0, 16.0]
    obs, _ = env.reset(seed=5)
    action = result.policy.act(obs)
    assert action.dtype == np.float32 and action.shape == env.action_space.shape
    assert np.all(np.abs(action) <= 1.0)
    first, again = (run_episodes(env, result.policy, [2_000_000]) for _ in range(2))
    assert first == again and first[0].steps == env.unwrapped.task.scene.episode.max_steps
    env.close()


def test_training_stops_at_the_first_validation_at_its_level() -> None:
    """With ``stop_at``, training ends at the first periodic validation at or above it: the same run as
    without, cut after that evaluation; a level never met spends the whole budget."""
    env = make_env("sphere")
    full = train(replace(TINY, env_steps=48, eval_every=8, eval_episodes=4), env)
    rates = [row["success_rate"] for row in full.curve]
    k = next(i for i in range(1, len(rates)) if rates[i] > 0.0)  # an untrained policy succeeds now and then
    stopped = train(replace(TINY, env_steps=48, eval_every=8, eval_episodes=4, stop_at=rates[k]), env)
    assert stopped.curve == [
        {**row, "wall_s": got["wall_s"], "eval_wall_s": got["eval_wall_s"]}
        for row, got in zip(full.curve[: k + 1], stopped.curve, strict=False)
    ]
    assert len(stopped.curve) == k + 1 and stopped.env_steps == full.curve[k]["timesteps"]
    never = train(replace(TINY, env_steps=48, eval_every=8, eval_episodes=4, stop_at=1.0), env)
    assert max(rates) < 1.0 and never.env_steps == 48
    env.close()
    with pytest.raises(ValueError, match="stop_at"):
        ShacConfig(stop_at=1.5)


def test_push_policy_starts_mid_range() -> None:
    """A push's normal component starts near 0.5 (where the env's clip leaves its gradient alive)."""
    venv = CavityReachVectorEnv(num_envs=2, scenario="sphere")
    obs, _ = venv.reset(seed=[0, 1])
    torch.manual_seed(0)
    policy = ShacPolicy(PolicyNet(venv.task, (16,), torch.float64))
    actions = np.stack([policy.act({k: v[i] for k, v in obs.items()}) for i in range(2)])
    assert np.all(np.abs(actions - 0.5) < 0.2)
    venv.close()
