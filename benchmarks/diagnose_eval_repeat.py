"""Train QTransformer at its defaults (``action_repeat=2``), then evaluate the same model acting every env step and
with the repeat in the env (``RepeatAction`` 2), 20 deterministic episodes each; appends one JSON line to ``--out``.

    python benchmarks/diagnose_eval_repeat.py --task handle-press-v3 --seed 0 --steps 20000 \
        --out benchmarks/results/diagnostics/action_repeat_eval/handle_press.jsonl
"""

import argparse
import json
import tempfile
from pathlib import Path

import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.evaluation import evaluate_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="handle-press-v3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = QTransformer("MlpPolicy", make_agents(args.task, 1, seed=args.seed), seed=args.seed).learn(args.steps)
    row: dict = {"task": args.task, "seed": args.seed, "steps": args.steps}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.zip"
        model.save(path)
        for name, repeat in (("per_step", 1), ("repeat2", 2)):
            result = evaluate_model(path, args.task, 20, 10_000 + args.seed, env_kwargs={"action_repeat": repeat})
            row[name] = result["success_rate"]
    print(json.dumps(row), flush=True)
    with open(args.out, "a") as out:
        out.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
