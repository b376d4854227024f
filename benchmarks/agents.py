"""DQT scaling: env steps/s of ``learn()`` with 1, 2 and 4 agents, SubprocVecEnv vs DummyVecEnv.

One learner, one gradient step per vectorized step (n env steps), batch 256, on door-unlock-v3.

    python benchmarks/agents.py --agents 1 2 4 --steps 2000
"""

import argparse
import statistics
import time

import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents


def speed(n_agents: int, vec_env_cls, steps: int) -> float:
    env = make_agents("door-unlock-v3", n_agents, seed=0, vec_env_cls=vec_env_cls)
    model = QTransformer("MlpPolicy", env, learning_starts=500, batch_size=256, seed=0)
    model.learn(600)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    print(f"env steps/s of learn() (median of {args.repeats}), threads {args.threads}")
    print("agents  DummyVecEnv  SubprocVecEnv  subproc/dummy")
    for n in args.agents:
        dummy = statistics.median(speed(n, DummyVecEnv, args.steps) for _ in range(args.repeats))
        subproc = statistics.median(speed(n, SubprocVecEnv, args.steps) for _ in range(args.repeats))
        print(f"{n:6d}  {dummy:11.1f}  {subproc:13.1f}  {subproc / dummy:13.2f}", flush=True)


if __name__ == "__main__":
    main()
