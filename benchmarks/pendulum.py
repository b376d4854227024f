"""Sanity check of learning on a small budget: QTransformer on Pendulum-v1 (one action dimension).

python benchmarks/pendulum.py --steps 15000 --seed 0
"""

import argparse
import time

import gymnasium as gym
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_qtransformer import QTransformer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--every", type=int, default=5_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = QTransformer("MlpPolicy", "Pendulum-v1", seed=args.seed)
    eval_env = Monitor(gym.make("Pendulum-v1"))
    start = time.perf_counter()
    while model.num_timesteps < args.steps:
        model.learn(args.every, reset_num_timesteps=False)
        mean, std = evaluate_policy(model, eval_env, n_eval_episodes=5)
        print(f"step {model.num_timesteps}: mean return {mean:.1f} +- {std:.1f} ({time.perf_counter() - start:.0f}s)")


if __name__ == "__main__":
    main()
