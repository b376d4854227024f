# Fig. 4 (a, c): Gaussian reward noise with mean 0 and growing sigma, plain (eq. 12-13) and with the
# median robust reward of 100 readings (eq. 14-15). Zoo-style: env_wrapper = NoisyReward.
name: noise_fixed_mean
description: "Fig. 4 - noise with fixed mean mu = 0, sigma in {0.1, 1, 5, 10}; plain vs robust, door-unlock-v3"
base:
  protocol: paper         # the paper's own setup: budgets and x-axis in raw env steps of one agent
  task: door-unlock-v3
  noise_mean: 0.0
  hyperparams: {}
grid:
  robust: [false, true]
  noise_std: [0.1, 1.0, 5.0, 10.0]
budgets:
  smoke:                 # CI-sized: checks the plumbing, learns nothing
    timesteps: 400
    seeds: 1
    eval_freq: 200
    eval_episodes: 1
    hyperparams: {learning_starts: 100, batch_size: 32, policy_kwargs: {n_bins: 16, d_model: 16, n_heads: 2, net_arch: [32]}}
  reduced:
    timesteps: 15000
    seeds: 1
    eval_freq: 3000
    eval_episodes: 5
  learning:              # a 2-core machine, where learning shows: two sigmas, plain and robust
    protocol: paper-small  # the paper protocol with the width-64 network (protocols.py)
    grid: {noise_std: [1.0, 10.0]}
    timesteps: 100000
    seeds: 3
    eval_freq: 10000
    eval_episodes: 10
  paper:                 # section 6: 1 agent, 600,000 env steps
    timesteps: 600000
    seeds: 6
    eval_freq: 10000
    eval_episodes: 10
figure: {kind: curves, panels: robust, lines: noise_std}
