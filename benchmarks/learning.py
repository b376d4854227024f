"""Learning benchmark: deterministic eval success rate over training steps, QTransformer vs SAC.

Same env, batch size, update ratio (1 gradient step per env step) and eval protocol for both;
each algorithm otherwise keeps its defaults. Prints one line per evaluation and a summary table,
and writes every evaluation to ``--out`` (CSV: algo, seed, step, mean_reward, success_rate, ...).

    python benchmarks/learning.py --task door-unlock-v3 --steps 50000 --seeds 0 1 2
"""

import argparse
import time
from pathlib import Path

import pandas as pd
import torch as th
from stable_baselines3 import SAC

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.evaluation import EvalCSVCallback

ALGOS = {"qtransformer": QTransformer, "sac": SAC}


def run(algo: str, task: str, steps: int, seed: int, eval_freq: int, eval_episodes: int, out_dir: Path) -> pd.DataFrame:
    env = make_agents(task, 1, seed=seed)
    eval_env = make_agents(task, 1, seed=10_000 + seed)
    csv_path = out_dir / f"{algo}_seed{seed}.csv"
    csv_path.unlink(missing_ok=True)
    callback = EvalCSVCallback(eval_env, csv_path, eval_freq=eval_freq, n_eval_episodes=eval_episodes)
    model = ALGOS[algo]("MlpPolicy", env, batch_size=256, train_freq=1, gradient_steps=1, seed=seed)
    start = time.perf_counter()
    model.learn(steps, callback=callback)
    frame = pd.DataFrame(callback.rows).assign(algo=algo, seed=seed)
    print(f"{algo} seed {seed}: {steps} steps in {time.perf_counter() - start:.0f}s", flush=True)
    return frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="door-unlock-v3")
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    parser.add_argument("--eval-freq", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/learning"))
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    frames = [
        run(algo, args.task, args.steps, seed, args.eval_freq, args.eval_episodes, args.out)
        for seed in args.seeds
        for algo in args.algos
    ]
    table = pd.concat(frames).pivot_table(index="step", columns="algo", values="success_rate", aggfunc="mean")
    print(f"\nmean deterministic success rate on {args.task} over seeds {args.seeds}:")
    print(table.to_string(float_format=lambda x: f"{x:.2f}"))


if __name__ == "__main__":
    main()
