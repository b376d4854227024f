# rl-baselines3-zoo hyperparameters for QTransformer, the default of `sb3-qtransformer-zoo` when -conf is not
# given. Only what differs from QTransformer's own defaults is listed: one entry per env id, `default` for the rest.
# n_timesteps defaults to the protocol's budget (sb3_qtransformer.protocols).
#
# The paper's reward noise (eq. 12-15) is a zoo env_wrapper, e.g.
#   env_wrapper:
#     - sb3_qtransformer.wrappers.NoisyReward: {mean: 0.0, std: 1.0, n_samples: 100, aggregate: median}
# DQT with n agents: -params n_envs:4 --vec-env subproc. The paper's protocol: -conf with qtransformer_paper.yml.

default: &metaworld
  policy: 'MlpPolicy'

MetaWorld/door-unlock-v3: &linear_lr
  <<: *metaworld
  callback:
    - sb3_qtransformer.schedules.LRScheduleCallback:
        name: linear

MetaWorld/hammer-v3: *linear_lr
MetaWorld/reach-wall-v3: *linear_lr
MetaWorld/plate-slide-v3: *linear_lr

Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  exploration_fraction: 0.2
  policy_kwargs: "dict(n_bins=64)"
