# rl-baselines3-zoo hyperparameters for QTransformer (used by `python -m sb3_qtransformer.train`
# when -conf is not given). One entry per env id; `default` serves every other id.
#
# The optional reward noise of the paper (eq. 12-15) is a zoo env_wrapper, e.g.
#   env_wrapper:
#     - sb3_qtransformer.wrappers.NoisyReward: {mean: 0.0, std: 1.0, n_samples: 100, aggregate: median}
# DQT with n agents: add `-params n_envs:4` and `--vec-env subproc` (LRScheduleCallback takes n from n_envs).
# (zoo_configs/ holds the paper's studies, with the noise switched on.)
# QTransformer's default action_repeat=2 plays each chosen action for 2 env steps while training (one stored
# decision; n_timesteps and evaluation stay per env step); -params action_repeat:1 turns it off. The same
# repeat in the env (evaluation repeats too): -params protocol:"'repeat2'" (n_timesteps counts raw env steps).

default: &metaworld
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_envs: 1
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.98
  n_steps: 3
  tau: 0.005
  target_update_interval: 10
  train_freq: 1
  gradient_steps: 1
  exploration_fraction: 0.1
  exploration_final_eps: 0.05
  td_loss: huber
  regularizer: cql
  eta: 0.0
  max_grad_norm: 20.0
  policy_kwargs: "dict(n_bins=256, d_model=64, n_layers=1, n_heads=2, n_q_heads=2)"

MetaWorld/door-unlock-v3:
  <<: *metaworld
  callback:
    - sb3_qtransformer.schedules.LRScheduleCallback:
        name: linear

MetaWorld/hammer-v3:
  <<: *metaworld
  n_timesteps: !!float 6e5
  callback:
    - sb3_qtransformer.schedules.LRScheduleCallback:
        name: linear

MetaWorld/reach-wall-v3:
  <<: *metaworld
  n_timesteps: !!float 6e5
  callback:
    - sb3_qtransformer.schedules.LRScheduleCallback:
        name: linear

MetaWorld/plate-slide-v3:
  <<: *metaworld
  n_timesteps: !!float 6e5
  callback:
    - sb3_qtransformer.schedules.LRScheduleCallback:
        name: linear

Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  learning_starts: 1000
  batch_size: 256
  exploration_fraction: 0.2
  policy_kwargs: "dict(n_bins=64)"

# The paper's own setup (200-step episodes with action repeat 2, last-step success, n_timesteps in raw
# env steps of one agent, batch 512 x n_envs, its network): hyperparams/qtransformer_paper.yml,
# used with `-conf hyperparams/qtransformer_paper.yml`; its `protocol: paper` key switches it on.
