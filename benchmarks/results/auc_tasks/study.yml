config: zoo_configs/auc_tasks.yml
budget: cpu
study:
  name: auc_tasks
  description: Fig. 5 - AUC of success, hammer / reach-wall / door-unlock / plate-slide,
    plain / median / median+debias
  base:
    protocol: paper
    hyperparams: {}
  grid:
    task:
    - hammer-v3
    - reach-wall-v3
    - door-unlock-v3
    - plate-slide-v3
    arm:
      noise-free:
        noise_mean: 0.0
        noise_std: 0.0
        robust: false
        debias: false
      sigma1-plain:
        noise_mean: 0.0
        noise_std: 1.0
        robust: false
        debias: false
      sigma1-median:
        noise_mean: 0.0
        noise_std: 1.0
        robust: true
        debias: false
      sigma1-median+debias:
        noise_mean: 0.0
        noise_std: 1.0
        robust: true
        debias: true
      sigma10-plain:
        noise_mean: 0.0
        noise_std: 10.0
        robust: false
        debias: false
      sigma10-median:
        noise_mean: 0.0
        noise_std: 10.0
        robust: true
        debias: false
      sigma10-median+debias:
        noise_mean: 0.0
        noise_std: 10.0
        robust: true
        debias: true
      mu20-plain:
        noise_mean: 20.0
        noise_std: 1.0
        robust: false
        debias: false
      mu20-median:
        noise_mean: 20.0
        noise_std: 1.0
        robust: true
        debias: false
      mu20-median+debias:
        noise_mean: 20.0
        noise_std: 1.0
        robust: true
        debias: true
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
          net_arch:
          - 32
    cpu:
      protocol: paper-small
      timesteps: 200000
      seeds: 2
      eval_freq: 10000
      eval_episodes: 10
      grid:
        arm:
        - noise-free
        - sigma10-plain
        - sigma10-median
        - mu20-plain
        - mu20-median
        - mu20-median+debias
    paper:
      timesteps: 600000
      seeds: 6
      eval_freq: 20000
      eval_episodes: 10
  figure:
    kind: auc
    panels: task
    lines: arm
    groups: task
    bars: arm
