"""Train QTransformer at its defaults (``action_repeat=2``), then evaluate the same model acting every env step and
with the repeat in the env (``RepeatAction`` 2), 20 deterministic episodes each; appends one JSON line to ``--out``.

    python benchmarks/diagnose_eval_repeat.py --task handle-press-v3 --seed 0 --steps 20000 \
        --out benchmarks/results/diagnostics/action_repeat_eval/handle_press.jsonl
"""

import argparse
import json

import torch as th
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents


def success_rate(model: QTransformer, task: str, seed: int, action_repeat: int, episodes: int = 20) -> float:
    env = make_agents(task, 1, seed=10_000 + seed, env_kwargs={"action_repeat": action_repeat})
    successes: list[float] = []

    def record(locals_, _globals):
        if locals_["done"]:
            successes.append(float(locals_["info"].get("is_success", 0.0)))

    evaluate_policy(model, env, n_eval_episodes=episodes, deterministic=True, callback=record)
    return sum(successes) / len(successes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="handle-press-v3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = QTransformer("MlpPolicy", make_agents(args.task, 1, seed=args.seed), seed=args.seed).learn(args.steps)
    row = {"task": args.task, "seed": args.seed, "steps": args.steps}
    row |= {
        "per_step": success_rate(model, args.task, args.seed, 1),
        "repeat2": success_rate(model, args.task, args.seed, 2),
    }
    print(json.dumps(row), flush=True)
    with open(args.out, "a") as out:
        out.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
