config: zoo_configs/lr_schedules_agents.yml
budget: paper-start
study:
  name: lr_schedules_agents
  description: Fig. 2 - LR schedules x agents (DQT), door-unlock-v3, reward and success
    vs step
  base:
    protocol: paper
    task: door-unlock-v3
    hyperparams: {}
  grid:
    lr_schedule:
    - linear
    - log_curve
    - linear_log_n
    - linear_n
    agents:
    - 1
    - 4
    - 7
    - 11
  budgets:
    smoke:
      timesteps: 400
      seeds: 1
      eval_freq: 200
      eval_episodes: 1
      hyperparams:
        learning_starts: 100
        batch_size: 32
        policy_kwargs:
          n_bins: 16
          d_model: 16
          n_heads: 2
          state_net_arch:
          - 32
    reduced:
      timesteps: 15000
      seeds: 1
      eval_freq: 3000
      eval_episodes: 5
    learning:
      protocol: paper-small
      grid:
        lr_schedule:
        - linear
        - log_curve
        agents:
        - 1
        - 4
      timesteps: 100000
      seeds: 1
      eval_freq: 10000
      eval_episodes: 10
    paper-start:
      protocol: paper-small
      grid:
        lr_schedule:
        - linear
        - log_curve
        agents:
        - 1
        - 4
      timesteps: 100000
      schedule_timesteps: 300000
      seeds: 3
      eval_freq: 10000
      eval_episodes: 10
    paper:
      timesteps: 300000
      seeds: 6
      eval_freq: 10000
      eval_episodes: 10
  figure:
    kind: curves
    panels: lr_schedule
    lines: agents
