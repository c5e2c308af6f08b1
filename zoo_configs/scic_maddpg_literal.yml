# SCIC-MADDPG with the causal-influence estimator of the SCIC paper's method section as written (Du et al.,
# AAAI 2024): estimator_preset 'literal' turns off this project's six corrections of the estimator (the point
# mass at zero of the forward models, the decay of their action weights and its held-out validation, the
# behaviour context, the residual features of MINE's statistics networks, and unclipped per-state estimates:
# here every per-state CI the bonus uses is clipped at 0). Each switch, and the measurement behind the
# corrected default, is documented at sb3_scic.scic.bonus.ESTIMATOR_PRESETS. Use it with the scic_maddpg
# algorithm:
#   python -m sb3_scic.train --algo scic_maddpg -conf zoo_configs/scic_maddpg_literal.yml --env ...
# Runs land in logs/scic_maddpg/ like the full method's, so give them their own log folder (-f) to keep
# the two apart. Every other value is that of zoo_configs/scic_maddpg.yml (see the comment there for
# where each comes from, and for the 100-step schedule of the MADDPG reference code as a variant): only
# `estimator_preset` is added.

sb3_scic/Navigation3-v0: &scic-literal
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    max_cycles: 25
  n_envs: 1
  learning_rate: !!float 1e-3
  critic_learning_rate: !!float 1e-3
  buffer_size: 1000000
  batch_size: 1024
  learning_starts: 25600
  gamma: 0.95
  tau: 0.01
  train_freq: [1, "episode"]
  gradient_steps: 1
  exploration_std: 0.1
  max_grad_norm: 0.5
  alpha: 0.01
  n_samples: 64
  mi_estimator: 'mine'
  intervention: 'uniform'
  estimator_preset: 'literal'

sb3_scic/Navigation4-v0:
  <<: *scic-literal

sb3_scic/Navigation5-v0:
  <<: *scic-literal

sb3_scic/Line3-v0:
  <<: *scic-literal

sb3_scic/Line5-v0:
  <<: *scic-literal

sb3_scic/PredatorPrey3-v0:
  <<: *scic-literal
  n_timesteps: !!float 2e6

sb3_scic/PredatorPrey4-v0:
  <<: *scic-literal
  n_timesteps: !!float 2e6

sb3_scic/PredatorPrey5-v0:
  <<: *scic-literal
  n_timesteps: !!float 2e6
