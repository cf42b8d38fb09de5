"""Baseline agents: PPO training and evaluation on the reach task, with reference policies.

* :mod:`agents.config`: the typed training config (defaults, ``scenarios/agents/<scene>.toml``,
  command-line overrides);
* :mod:`agents.train` / :mod:`agents.evaluate` / :mod:`agents.report`: the command-line scripts;
* :mod:`agents.policies` (random, zero, expert, saved PPO) and :mod:`agents.expert` (the model-based
  planner); :mod:`agents.gradient_planner` (planners on the torch backend's gradients) and
  :mod:`agents.shac` (a first-order policy learner: short-horizon backpropagation through the physics);
* :mod:`agents.envs` (vector envs), :mod:`agents.callbacks` and :mod:`agents.curves` (periodic
  evaluation and the learning curve); :mod:`agents.sb3_vec` (the native vector env's SB3 adapter).

Importing the package does no work; see ``docs/agents.md``.
"""
