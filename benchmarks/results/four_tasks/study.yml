config: zoo_configs/four_tasks.yml
budget: cpu
study:
  name: four_tasks
  description: QTransformer vs SAC on hammer / reach-wall / door-unlock / plate-slide,
    --protocol paper-small
  base:
    protocol: paper-small
    hyperparams: {}
  grid:
    algo:
    - sac
    - qtransformer
    task:
    - hammer-v3
    - reach-wall-v3
    - door-unlock-v3
    - plate-slide-v3
  budgets:
    smoke:
      timesteps: 400
      seeds: 1
      eval_freq: 200
      eval_episodes: 1
      grid:
        task:
        - door-unlock-v3
      hyperparams:
        learning_starts: 100
        batch_size: 32
    cpu:
      timesteps: 200000
      seeds: 3
      eval_freq: 10000
      eval_episodes: 10
  figure:
    kind: curves
    panels: task
    lines: algo
