# rl-baselines3-zoo hyperparameters for QTransformer under the paper's protocol
# (sb3_qtransformer.protocols.PROTOCOLS["paper"]): `protocol: paper` sets up the env (200 raw steps an
# episode, action repeat 2, last-step success), counts n_timesteps in raw env steps of ONE agent, and puts
# the paper's hyperparameters under the ones listed here (batch_size and learning_starts are per agent; the
# learning rate is not divided by n_envs, unlike the seed code's: see protocols.py). Use: -conf hyperparams/qtransformer_paper.yml [-params n_envs:4]
#
#   python -m sb3_qtransformer.train --algo qtransformer --env MetaWorld/door-unlock-v3 \
#       --gym-packages sb3_qtransformer.envs -conf hyperparams/qtransformer_paper.yml
#
# The CPU-sized variant (the small default network, batch 256 per agent): add -params protocol:"'paper-small'"

default: &paper
  protocol: paper
  policy: 'MlpPolicy'
  n_envs: 1
  n_timesteps: !!float 3e5
  callback:
    - sb3_qtransformer.schedules.LRScheduleCallback:
        name: linear

MetaWorld/door-unlock-v3:
  <<: *paper

MetaWorld/hammer-v3:
  <<: *paper
  n_timesteps: !!float 6e5

MetaWorld/reach-wall-v3:
  <<: *paper
  n_timesteps: !!float 6e5

MetaWorld/plate-slide-v3:
  <<: *paper
  n_timesteps: !!float 6e5
