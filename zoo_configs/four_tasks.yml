# The paper's four MetaWorld tasks on one protocol: QTransformer against SB3's SAC (same envs, evaluation,
# seeds and files; SAC with batch 256, one update per decision, its other defaults).
name: four_tasks
description: "QTransformer vs SAC on hammer / reach-wall / door-unlock / plate-slide, --protocol paper-small"
base:
  protocol: paper-small   # the paper's env protocol with the small default network: budgets in raw env steps of one agent
  hyperparams: {}
grid:
  algo: [sac, qtransformer]
  task: [hammer-v3, reach-wall-v3, door-unlock-v3, plate-slide-v3]
budgets:
  smoke:                  # CI-sized: checks the plumbing, learns nothing
    timesteps: 400
    seeds: 1
    eval_freq: 200
    eval_episodes: 1
    grid: {task: [door-unlock-v3]}
    hyperparams: {learning_starts: 100, batch_size: 32}
  cpu:                    # what a 2-core machine runs: 200k env steps, 3 seeds (about 30 min a run on one core)
    timesteps: 200000
    seeds: 3
    eval_freq: 10000
    eval_episodes: 10
figure: {kind: curves, panels: task, lines: algo}
