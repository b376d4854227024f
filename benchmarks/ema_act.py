r"""Screen: would acting with an EMA of the weights steady QTransformer's greedy policy?

One run at the defaults; every ``--every`` env steps the greedy policy of the online network, of the target
network (the EMA of eq. 10: tau 0.005 every 10 updates) and of two more EMAs kept here (tau 0.01 and 0.001
after every update) is evaluated on the same 10 goals, and each line (success, eval reward per network) is
printed and appended to ``--out`` as JSON.

    python benchmarks/ema_act.py --task drawer-close-v3 --seed 4 \
        --out benchmarks/results/diagnostics/ema_act/drawer_close_s4.jsonl
"""

import argparse
import copy
import json
import time

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.utils import polyak_update

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents


class PairedEval(BaseCallback):
    """Keeps extra EMAs of the online network and evaluates every network on the same goals."""

    def __init__(self, eval_env, every: int, episodes: int, taus: list[float], out: str):
        super().__init__()
        self.eval_env, self.every, self.episodes, self.taus, self.out = eval_env, every, episodes, taus, out
        self.emas: dict[float, th.nn.Module] = {}
        self.evaluations = 0

    def _on_step(self) -> bool:
        online = self.model.q_net
        if not self.emas:
            self.emas = {tau: copy.deepcopy(online).requires_grad_(False) for tau in self.taus}
        if self.num_timesteps > self.model.learning_starts:  # one update per env step after learning starts
            for tau, net in self.emas.items():
                polyak_update(online.parameters(), net.parameters(), tau)
        if self.num_timesteps % self.every:
            return True
        nets = {"online": online, "target": self.model.q_net_target, **{f"ema{t}": n for t, n in self.emas.items()}}
        row: dict = {"step": self.num_timesteps}
        for name, net in nets.items():
            successes: list[float] = []

            def record(locals_: dict, _globals: dict, successes: list[float] = successes) -> None:
                if locals_["dones"][0]:
                    successes.append(float(locals_["infos"][0].get("is_success", 0.0)))

            self.model.policy.q_net = net  # the policy's greedy decode runs on q_net
            try:
                self.eval_env.seed(50_000 + self.evaluations)  # the same goals for every network
                reward, _ = evaluate_policy(self.model, self.eval_env, self.episodes, callback=record)
            finally:
                self.model.policy.q_net = online
            row[name] = [round(float(np.mean(successes)), 2), round(float(reward))]
        self.evaluations += 1
        print(json.dumps(row), flush=True)
        with open(self.out, "a") as f:
            f.write(json.dumps(row) + "\n")
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="drawer-close-v3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--every", type=int, default=2_500)
    parser.add_argument("--kwargs", default="{}", help="QTransformer kwargs as JSON")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    env = make_agents(args.task, 1, seed=args.seed)
    eval_env = make_agents(args.task, 1, seed=10_000 + args.seed)
    kwargs = {"batch_size": 256, "train_freq": 1, "gradient_steps": 1, **json.loads(args.kwargs)}
    model = QTransformer("MlpPolicy", env, seed=args.seed, **kwargs)
    start = time.perf_counter()
    model.learn(args.steps, callback=PairedEval(eval_env, args.every, 10, [0.01, 0.001], args.out))
    print(f"{args.task} seed {args.seed}: {args.steps} steps in {time.perf_counter() - start:.0f}s")


if __name__ == "__main__":
    main()
