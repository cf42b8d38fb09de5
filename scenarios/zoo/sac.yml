# rl-zoo3 hyper-parameters for SAC with hindsight experience replay (HER), one entry per env id.
#
#   python -m rl_zoo3.train --algo sac --env CavityReach-Sphere-v0 --gym-packages cavity_env \
#       --conf-file "$(python -m cavity_env.zoo sac)"
#
# The observation is a goal-conditioned Dict and the env's compute_reward is vectorised, so SB3's
# HerReplayBuffer relabels goals ('future' strategy, 4 relabelled goals per transition); the policy is
# MultiInputPolicy. The numbers follow rl-zoo3's goal-env entries (Fetch*, parking) scaled to these
# short episodes (25-40 steps): a short horizon (gamma 0.5: the body settles within about one control
# step, as for PPO), a small buffer and early learning. They are a working starting point, not tuned
# on these scenes the way the PPO numbers are.

CavityReach-Sphere-v0: &sac-her-defaults
  n_timesteps: !!float 1e5
  policy: 'MultiInputPolicy'
  buffer_size: 200000
  batch_size: 256
  gamma: 0.5
  learning_rate: !!float 1e-3
  tau: 0.05
  learning_starts: 1000
  normalize: True
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
  policy_kwargs: "dict(net_arch=[256, 256])"

# The default id is the sphere scene.
CavityReach-v0:
  <<: *sac-her-defaults

CavityReach-Stomach-v0:
  <<: *sac-her-defaults

CavityReach-Colon-v0:
  <<: *sac-her-defaults

CavityReach-Balloon-v0:
  <<: *sac-her-defaults

CavityReach-StomachInclusion-v0:
  <<: *sac-her-defaults

CavityReach-StomachOnTable-v0:
  <<: *sac-her-defaults

# The tool scenes (CavityToolReach-*): the same numbers but a longer horizon (gamma 0.95), since the
# approach delays the reward by several steps, and 40-80-step episodes. Not run here: a starting point.
CavityToolReach-Sphere-v0: &sac-her-tools
  <<: *sac-her-defaults
  gamma: 0.95

CavityToolReach-v0:
  <<: *sac-her-tools

CavityToolReach-Stomach-v0:
  <<: *sac-her-tools

CavityToolReach-StomachPlane-v0:
  <<: *sac-her-tools
