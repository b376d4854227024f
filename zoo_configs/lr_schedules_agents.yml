# Fig. 2: the four learning-rate schedules of section 4.2 x the number of agents, on door-unlock.
# Each cell is zoo-style: n_envs = agents, callback = LRScheduleCallback(lr_schedule).
name: lr_schedules_agents
description: "Fig. 2 - LR schedules x agents (DQT), door-unlock-v3, reward and success vs step"
base:
  protocol: paper         # the paper's own setup: budgets and x-axis in raw env steps of one agent
  task: door-unlock-v3
  hyperparams: {}        # QTransformer kwargs, as in hyperparams/qtransformer.yml (defaults if empty)
grid:
  lr_schedule: [linear, log_curve, linear_log_n, linear_n]
  agents: [1, 4, 7, 11]
budgets:
  smoke:                 # CI-sized: checks the plumbing, learns nothing
    timesteps: 400
    seeds: 1
    eval_freq: 200
    eval_episodes: 1
    hyperparams: {learning_starts: 100, batch_size: 32, policy_kwargs: {n_bins: 16, d_model: 16, n_heads: 2, net_arch: [32]}}
  reduced:               # what a 2-core machine runs in about an hour (see docs/results.md)
    timesteps: 15000
    seeds: 1
    eval_freq: 3000
    eval_episodes: 5
  learning:              # a 2-core machine, where learning shows: Fig. 2's linear and log_curve for 1 and 4 agents
    protocol: paper-small  # the paper protocol with the width-64 network and batch 256 x n (protocols.py)
    grid: {lr_schedule: [linear, log_curve], agents: [1, 4]}   # log_curve is linear at n = 1 (section 4.2)
    timesteps: 100000    # the schedules run their course over these 100k (the paper's: over 300k)
    seeds: 1
    eval_freq: 10000
    eval_episodes: 10
  paper-start:           # the first 100k of the paper's runs: the schedules laid out for its T = 300k, so at
    protocol: paper-small  # each x the LR is the paper's; the rest as `learning`
    grid: {lr_schedule: [linear, log_curve], agents: [1, 4]}
    timesteps: 100000
    schedule_timesteps: 300000
    seeds: 3
    eval_freq: 10000
    eval_episodes: 10
  paper:                 # section 5: T = 300,000, 6 seeds
    timesteps: 300000
    seeds: 6
    eval_freq: 10000
    eval_episodes: 10
figure: {kind: curves, panels: lr_schedule, lines: agents}
