"""DQT agents on Ray: env steps/s and learner updates/s against the number of agents, sync vs async.

Speed (door-unlock-v3, QTransformer's defaults, one update per round of n transitions): for each n,
SubprocVecEnv (the baseline), Ray synchronous (``RayVecEnv``) and Ray asynchronous
(``AsyncQTransformer``), each warmed up, then timed over ``--steps`` env steps; the async learner's
idle fraction (time waiting for episodes) and its agents' policy lag. Printed as ratios to
SubprocVecEnv at the same n.

Learning (``--learning``): sync vs async Ray agents at equal env steps on Pendulum-v1 (learns in
10k steps on 2 cores), mean return of deterministic evaluations, per seed.

    python benchmarks/ray_agents.py --agents 1 2 4 --steps 2000
    python benchmarks/ray_agents.py --learning --agents 2 --steps 10000 --seeds 0 1
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import ray
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.async_dqt import AsyncQTransformer
from sb3_qtransformer.evaluation import EvalCSVCallback
from sb3_qtransformer.ray_agents import RayVecEnv

MODES = ("subproc", "ray-sync", "ray-async")


WEIGHTS_INTERVAL = {"weights_interval": 100}  # AsyncQTransformer's K (--weights-interval)


def build(mode: str, env, **kwargs):
    if mode == "ray-async":
        return AsyncQTransformer("MlpPolicy", env, **WEIGHTS_INTERVAL, **kwargs)
    return QTransformer("MlpPolicy", env, **kwargs)


def speed(mode: str, n_agents: int, steps: int) -> dict[str, float]:
    backend = "subproc" if mode == "subproc" else "ray"
    env = make_agents("door-unlock-v3", n_agents, seed=0, backend=backend, vec_env_cls=SubprocVecEnv)
    model = build(mode, env, learning_starts=500, batch_size=256, seed=0)
    model.learn(1000)  # warm-up: workers, imports, the first updates
    updates, start = model._n_updates, time.perf_counter()
    idle = model.stats["idle_s"] if mode == "ray-async" else 0.0
    model.learn(steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    found = {"steps_s": steps / elapsed, "updates_s": (model._n_updates - updates) / elapsed}
    if mode == "ray-async":
        found["idle"] = (model.stats["idle_s"] - idle) / elapsed
        found["lag"] = model.policy_lag()
    env.close()
    return found


def learning(mode: str, n_agents: int, steps: int, seed: int, eval_every: int) -> list[float]:
    vec_env_cls = SubprocVecEnv if mode == "subproc" else RayVecEnv
    env = make_vec_env("Pendulum-v1", n_envs=n_agents, seed=seed, vec_env_cls=vec_env_cls)
    eval_env = make_vec_env("Pendulum-v1", n_envs=1, seed=seed + 10_000)
    model = build(mode, env, learning_starts=1000, seed=seed)
    with tempfile.TemporaryDirectory() as folder:
        evaluation = EvalCSVCallback(
            eval_env, Path(folder) / "eval.csv", eval_every, n_eval_episodes=5, n_envs=n_agents
        )
        model.learn(steps, callback=evaluation)
    env.close()
    return [row["mean_reward"] for row in evaluation.rows]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    parser.add_argument("--learning", action="store_true", help="learning curves instead of speed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--eval-every", type=int, default=2000)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--weights-interval", type=int, default=100, help="async: new weights every K updates")
    args = parser.parse_args()
    WEIGHTS_INTERVAL["weights_interval"] = args.weights_interval
    th.set_num_threads(args.threads)
    ray.init(log_to_driver=False, include_dashboard=False)
    print(
        f"ray {ray.__version__}, {ray.cluster_resources().get('CPU', 0):.0f} CPUs, torch threads {args.threads}, "
        f"async weights every {args.weights_interval} updates"
    )

    if args.learning:
        modes = [m for m in args.modes if m != "subproc"] or list(MODES[1:])
        for n in args.agents:
            print(f"Pendulum-v1, {n} agents: mean eval return every {args.eval_every} env steps (all agents)")
            finals = {}
            for mode in modes:
                for seed in args.seeds:
                    returns = learning(mode, n, args.steps, seed, args.eval_every)
                    finals.setdefault(mode, []).append(returns[-1])
                    print(f"  {mode:9s} seed {seed}: " + " ".join(f"{r:7.1f}" for r in returns))
            for mode, values in finals.items():
                print(f"  {mode:9s} final: {np.mean(values):.1f} +- {np.std(values):.1f} ({len(values)} seeds)")
        return

    print(f"door-unlock-v3, defaults, {args.steps} timed env steps after 1000 warm-up")
    print("| agents | mode | env steps/s | updates/s | x subproc (steps/s) | learner idle | policy lag |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for n in args.agents:
        baseline = None
        for mode in args.modes:
            found = speed(mode, n, args.steps)
            baseline = found["steps_s"] if mode == "subproc" else baseline
            ratio = f"{found['steps_s'] / baseline:.2f}" if baseline else "-"
            idle = f"{found['idle']:.2f}" if "idle" in found else "-"
            lag = f"{found['lag']:.0f}" if "lag" in found else "-"
            print(f"| {n} | {mode} | {found['steps_s']:.1f} | {found['updates_s']:.1f} | {ratio} | {idle} | {lag} |")


if __name__ == "__main__":
    main()
