# Fig. 5: AUC of success on the paper's four tasks, noise-free and under noise, with the plain noisy reward, the
# median of 100 readings (eq. 14-15), and the median centered (--debias); sigma 1 and 10 (mu 0) and a bias (mu 20).
name: auc_tasks
description: "Fig. 5 - AUC of success, hammer / reach-wall / door-unlock / plate-slide, plain / median / median+debias"
base:
  protocol: paper         # the paper's own setup: budgets and x-axis in raw env steps of one agent
  hyperparams: {}
grid:
  task: [hammer-v3, reach-wall-v3, door-unlock-v3, plate-slide-v3]
  arm:                    # noise (mu, sigma) x reward (one noisy reading, the median, the median centered)
    noise-free: {noise_mean: 0.0, noise_std: 0.0, robust: false, debias: false}
    sigma1-plain: {noise_mean: 0.0, noise_std: 1.0, robust: false, debias: false}
    sigma1-median: {noise_mean: 0.0, noise_std: 1.0, robust: true, debias: false}
    sigma1-median+debias: {noise_mean: 0.0, noise_std: 1.0, robust: true, debias: true}
    sigma10-plain: {noise_mean: 0.0, noise_std: 10.0, robust: false, debias: false}
    sigma10-median: {noise_mean: 0.0, noise_std: 10.0, robust: true, debias: false}
    sigma10-median+debias: {noise_mean: 0.0, noise_std: 10.0, robust: true, debias: true}
    mu20-plain: {noise_mean: 20.0, noise_std: 1.0, robust: false, debias: false}
    mu20-median: {noise_mean: 20.0, noise_std: 1.0, robust: true, debias: false}
    mu20-median+debias: {noise_mean: 20.0, noise_std: 1.0, robust: true, debias: true}
budgets:
  smoke:                 # CI-sized: checks the plumbing, learns nothing
    timesteps: 400
    seeds: 1
    eval_freq: 200
    eval_episodes: 1
    hyperparams: {learning_starts: 100, batch_size: 32, policy_kwargs: {n_bins: 16, d_model: 16, n_heads: 2, net_arch: [32]}}
  cpu:                   # a 2-core machine: paper-small, 200,000 env steps, 2 seeds, six arms (about 30-60 min a run)
    protocol: paper-small
    timesteps: 200000
    seeds: 2
    eval_freq: 10000
    eval_episodes: 10
    grid: {arm: [noise-free, sigma10-plain, sigma10-median, mu20-plain, mu20-median, mu20-median+debias]}
  paper:                 # section 6: AUC over 600,000 steps, 6 seeds
    timesteps: 600000
    seeds: 6
    eval_freq: 20000
    eval_episodes: 10
figure: {kind: auc, panels: task, lines: arm, groups: task, bars: arm}
