# Fig. 5: AUC of the success rate over 600,000 steps on the paper's four tasks, noisy vs robust reward.
name: auc_tasks
description: "Fig. 5 - AUC of success, hammer / reach-wall / door-unlock / plate-slide, noisy vs robust"
base:
  protocol: paper         # the paper's own setup: budgets and x-axis in raw env steps of one agent
  noise_mean: 0.0
  hyperparams: {}
grid:
  task: [hammer-v3, reach-wall-v3, door-unlock-v3, plate-slide-v3]
  noise_std: [1.0, 10.0]
  robust: [false, true]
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
figure: {kind: auc, panels: task, lines: robust, groups: task, bars: robust, auc_panels: noise_std}
