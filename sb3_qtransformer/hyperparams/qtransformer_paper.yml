# rl-baselines3-zoo hyperparameters for QTransformer under the paper's protocol (sb3_qtransformer.protocols):
# `protocol: paper` sets up the env (200 raw steps an episode, action repeat 2, last-step success), counts
# n_timesteps in raw env steps of ONE agent (default: the protocol's 200,000) and puts the protocol's
# hyperparameters under any listed here. The CPU-sized variant: -params protocol:"'paper-small'"
#
#   sb3-qtransformer-zoo --algo qtransformer --env MetaWorld/door-unlock-v3 \
#       --gym-packages sb3_qtransformer.envs -conf "$(python -m sb3_qtransformer.zoo --paper-config)"

default: &paper
  protocol: paper
  policy: 'MlpPolicy'
  callback:
    - sb3_qtransformer.schedules.LRScheduleCallback:
        name: linear

MetaWorld/door-unlock-v3: *paper
MetaWorld/hammer-v3: *paper
MetaWorld/reach-wall-v3: *paper
MetaWorld/plate-slide-v3: *paper
