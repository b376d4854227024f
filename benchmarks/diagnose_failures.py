"""Where a trained MetaWorld policy fails: one JSON line per deterministic episode with the object's start position,
success, and how close the hand came to the object; then success by the object's x position.

Reads the task and seed from the run folder's ``config.json`` (``sb3-qtransformer train`` writes it), so the
episodes come from the same MetaWorld task set the run was evaluated on:

    python benchmarks/diagnose_failures.py benchmarks/results/width128/door-unlock-s2 --episodes 30 \
        --out benchmarks/results/diagnostics/failures/width128_door_unlock_s2.jsonl
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_metaworld_env

OBJECT = slice(4, 7)  # MetaWorld v3 observations: hand (0:3), gripper (3), first object's position (4:7), ...


def episode(model: QTransformer, env, reset_seed: int) -> dict:
    obs, _ = env.reset(seed=reset_seed)
    start = obs[OBJECT].copy()
    hand_to_object, first_success, total, info, steps = [], None, 0.0, {}, 0
    for steps in range(1, 100_000):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        hand_to_object.append(float(np.linalg.norm(obs[0:3] - obs[OBJECT])))
        if info["success"] and first_success is None:
            first_success = steps
        if terminated or truncated:
            break
    return {
        "reset_seed": reset_seed,
        "object_x": round(float(start[0]), 4),
        "object_y": round(float(start[1]), 4),
        "object_z": round(float(start[2]), 4),
        "success": first_success is not None,
        "first_success_step": first_success,
        "min_hand_to_object": round(min(hand_to_object), 4),
        "final_obj_to_target": round(float(info.get("obj_to_target", np.nan)), 4),
        "reward": round(total, 1),
        "steps": steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="run folder with model.zip and config.json")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--out", type=Path, default=None, help="JSON lines (default: print only)")
    parser.add_argument("--bin-width", type=float, default=0.05, help="width of the object-x bins of the summary")
    args = parser.parse_args()
    th.set_num_threads(1)
    config = json.loads((args.run / "config.json").read_text())["config"]
    model = QTransformer.load(args.run / "model.zip", device="cpu")
    env = make_metaworld_env(config["task"], seed=config["seed"])
    rows = [episode(model, env, 1000 + i) for i in range(args.episodes)]
    env.close()
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("".join(json.dumps(row) + "\n" for row in rows))
    x = np.array([row["object_x"] for row in rows])
    success = np.array([row["success"] for row in rows])
    print(f"{args.run}: success {success.mean():.2f} over {len(rows)} episodes")
    for low in np.arange(np.floor(x.min() / args.bin_width) * args.bin_width, x.max(), args.bin_width):
        inside = (x >= low) & (x < low + args.bin_width)
        if inside.any():
            near = np.mean([row["min_hand_to_object"] for row, keep in zip(rows, inside, strict=True) if keep])
            print(
                f"object x in [{low:+.2f}, {low + args.bin_width:+.2f}): success {success[inside].mean():.2f} "
                f"({inside.sum()} episodes), closest hand-to-object {near:.3f} m"
            )


if __name__ == "__main__":
    main()
