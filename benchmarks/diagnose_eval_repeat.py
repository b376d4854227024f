"""Train QTransformer at its defaults (``action_repeat=2``), then evaluate the same model acting every env step and
with the repeat in the env (``RepeatAction`` 2), 20 deterministic episodes each; appends one JSON line per evaluated
model to ``--out``. With ``--checkpoint-freq`` the models saved every that many steps (SB3's ``CheckpointCallback``)
are evaluated too, so both modes are compared along the learning curve.

    python benchmarks/diagnose_eval_repeat.py --task handle-press-v3 --seed 0 --steps 20000 \
        --out benchmarks/results/diagnostics/action_repeat_eval/handle_press.jsonl
    python benchmarks/diagnose_eval_repeat.py --task door-unlock-v3 --seed 0 --steps 100000 --checkpoint-freq 10000 \
        --out benchmarks/results/diagnostics/action_repeat_eval/door_unlock_curve.jsonl
"""

import argparse
import json
import tempfile
from pathlib import Path

import torch as th
from stable_baselines3.common.callbacks import CheckpointCallback

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.evaluation import evaluate_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="handle-press-v3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--checkpoint-freq", type=int, default=0, help="also evaluate the models saved this often")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        callback = None
        if args.checkpoint_freq > 0:
            callback = CheckpointCallback(args.checkpoint_freq, folder, name_prefix="model")
        model = QTransformer("MlpPolicy", make_agents(args.task, 1, seed=args.seed), seed=args.seed)
        model.learn(args.steps, callback=callback)
        model.save(Path(folder) / f"model_{args.steps}_steps.zip")
        paths = sorted(Path(folder).glob("model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
        for path in paths:
            steps = int(path.stem.split("_")[1])
            row: dict = {"task": args.task, "seed": args.seed, "steps": steps}
            for name, repeat in (("per_step", 1), ("repeat2", 2)):
                result = evaluate_model(
                    path, args.task, args.episodes, 10_000 + args.seed, env_kwargs={"action_repeat": repeat}
                )
                row[name] = result["success_rate"]
            print(json.dumps(row), flush=True)
            with open(args.out, "a") as out:
                out.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
