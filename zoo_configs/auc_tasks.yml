# Fig. 5: AUC of the success rate over 600,000 steps on the paper's four tasks, noisy vs robust reward,
# and the robust reward centered (--debias), and a noise with a bias (mu = 20).
name: auc_tasks
description: "Fig. 5 - AUC of success, hammer / reach-wall / door-unlock / plate-slide, plain / median / median+debias, sigma 1 / sigma 10 / mu 20"
base:
  protocol: paper         # the paper's own setup: budgets and x-axis in raw env steps of one agent
  hyperparams: {}
grid:
  task: [hammer-v3, reach-wall-v3, door-unlock-v3, plate-slide-v3]
  noise:                  # the paper's sigma 1 and 10 (mean 0), and a bias the median keeps
    sigma1: {noise_mean: 0.0, noise_std: 1.0}
    sigma10: {noise_mean: 0.0, noise_std: 10.0}
    mu20-sigma1: {noise_mean: 20.0, noise_std: 1.0}
  reward:                 # the three arms: one noisy reading, the median of 100 (eq. 14-15), the median centered
    plain: {robust: false, debias: false}
    median: {robust: true, debias: false}
    median+debias: {robust: true, debias: true}
budgets:
  smoke:                 # CI-sized: checks the plumbing, learns nothing
    timesteps: 400
    seeds: 1
    eval_freq: 200
    eval_episodes: 1
    hyperparams: {learning_starts: 100, batch_size: 32, policy_kwargs: {n_bins: 16, d_model: 16, n_heads: 2, state_net_arch: [32]}}
  reduced:
    timesteps: 20000
    seeds: 1
    eval_freq: 4000
    eval_episodes: 5
  paper:                 # section 6: AUC over 600,000 steps, 6 seeds
    timesteps: 600000
    seeds: 6
    eval_freq: 20000
    eval_episodes: 10
figure: {kind: auc, panels: task, lines: reward, groups: task, bars: reward, auc_panels: noise}
