# Fig. 4 (b, d): Gaussian reward noise with sigma 1 and growing mean, plain, robust (median) and robust
# with reward centering (--debias, sb3_qtransformer.debias), which removes the bias the median keeps.
name: noise_fixed_sigma
description: "Fig. 4 - noise with fixed sigma = 1, mu in {1, 10, 14, 18, 20, 50, 100}; plain / median / median+debias, door-unlock-v3"
base:
  protocol: paper         # the paper's own setup: budgets and x-axis in raw env steps of one agent
  task: door-unlock-v3
  noise_std: 1.0
  hyperparams: {}
grid:
  reward:                 # the three arms: one noisy reading, the median of 100 (eq. 14-15), the median centered
    plain: {robust: false, debias: false}
    median: {robust: true, debias: false}
    median+debias: {robust: true, debias: true}
  noise_mean: [1.0, 10.0, 14.0, 18.0, 20.0, 50.0, 100.0]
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
  small:                 # this 2-core machine: the paper protocol with the width-64 network, 200,000 steps
    protocol: paper-small
    timesteps: 200000
    seeds: 3
    eval_freq: 10000
    eval_episodes: 10
  paper:                 # section 6: 1 agent, 600,000 env steps
    timesteps: 600000
    seeds: 6
    eval_freq: 10000
    eval_episodes: 10
figure: {kind: auc, panels: reward, lines: noise_mean, groups: noise_mean, bars: reward}
