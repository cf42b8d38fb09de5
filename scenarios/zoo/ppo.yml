# rl-zoo3 hyper-parameters for PPO, one entry per env id (numbers only).
#
#   python -m rl_zoo3.train --algo ppo --env CavityReach-Sphere-v0 --gym-packages cavity_env \
#       --conf-file "$(python -m cavity_env.zoo ppo)"
#
# The same numbers as the tuned agents configs in scenarios/agents/<scene>.toml (python -m agents.train),
# written in rl-zoo3's keys: a short horizon (gamma 0.2, because the body settles within about one
# control step), a linearly decaying step size (lin_1e-3), separate 256x256 tanh policy and value
# networks, an initial log std of -1, and VecNormalize on observations and rewards (the zoo gives it
# the algorithm's gamma). The zoo steps the envs in its own DummyVecEnv of single envs, not the native
# vector env, so it is slower per step than agents.train.
# The observation is a Dict (observation, achieved_goal, desired_goal): MultiInputPolicy.

CavityReach-Sphere-v0: &ppo-defaults
  n_timesteps: !!float 2e5
  policy: 'MultiInputPolicy'
  n_envs: 16
  n_steps: 128
  batch_size: 128
  n_epochs: 10
  learning_rate: lin_1e-3
  gamma: 0.2
  gae_lambda: 0.9
  normalize: "dict(norm_obs=True, norm_reward=True, clip_obs=10.0)"
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"

# The default id is the sphere scene.
CavityReach-v0:
  <<: *ppo-defaults

CavityReach-Stomach-v0:
  <<: *ppo-defaults
  n_timesteps: !!float 1e5

CavityReach-Colon-v0:
  <<: *ppo-defaults
  n_timesteps: !!float 1e5

CavityReach-Balloon-v0:
  <<: *ppo-defaults
  n_timesteps: !!float 1e5

CavityReach-StomachInclusion-v0:
  <<: *ppo-defaults
  n_timesteps: !!float 1e5

CavityReach-StomachOnTable-v0:
  <<: *ppo-defaults
  n_timesteps: !!float 1e5

# The tool scenes (CavityToolReach-*): the numbers of scenarios/agents/sphere_tool.toml. A tool starts
# off the surface, so approaching, touching and pushing take several steps before the reward answers:
# a discount of 0.97 (a horizon of about 30 steps) rather than 0.2, a constant-to-zero linear step size
# from 3e-4, an initial log std of -0.5; rewards and observations normalised as above.
CavityToolReach-Sphere-v0: &ppo-tools
  n_timesteps: !!float 5e5
  policy: 'MultiInputPolicy'
  n_envs: 16
  n_steps: 128
  batch_size: 256
  n_epochs: 10
  learning_rate: lin_3e-4
  gamma: 0.97
  gae_lambda: 0.95
  normalize: "dict(norm_obs=True, norm_reward=True, clip_obs=10.0)"
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-0.5)"

# The default tool id is the sphere_tool scene.
CavityToolReach-v0:
  <<: *ppo-tools

CavityToolReach-Stomach-v0:
  <<: *ppo-tools
  n_timesteps: !!float 3e5

CavityToolReach-StomachPlane-v0:
  <<: *ppo-tools
  n_timesteps: !!float 3e5
