"""Where a trained MetaWorld policy fails: one JSON line per deterministic episode with the object's start position,
success, and how close the hand came to the object; then success by the object's x position.

RUN is a folder of ``sb3-qtransformer train`` (``model.zip``; task and seed from its ``config.json``), or a model
that ``benchmarks/learning.py --save-models`` wrote (``ALGO_seedS.zip``, QTransformer or SAC, with its
``_vecnormalize.pkl`` beside it when it ran with ``--normalize-obs``; the task from ``--task``). The episodes come
from the run's training task set (MetaWorld's 50 tasks drawn with the run's seed); ``--task-seed`` picks another,
e.g. the seed + 10000 the runs' evaluations use:

    python benchmarks/diagnose_failures.py benchmarks/results/width128/door-unlock-s2 --episodes 30 \
        --out benchmarks/results/diagnostics/failures/width128_door_unlock_s2.jsonl
    python benchmarks/diagnose_failures.py /tmp/q/du/sac_seed2.zip --task door-unlock-v3
    python benchmarks/diagnose_failures.py --pool benchmarks/results/diagnostics/failures/width128_door_unlock_s*.jsonl
"""

import argparse
import json
import pickle
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_metaworld_env

HAND, OBJECT = slice(0, 3), slice(4, 7)  # MetaWorld v3 observations: hand, gripper (3), first object's position, ...
REACHED = 0.06  # m: the hand came this close to the object (a proxy: one success's closest was 0.069)
TRACE_EVERY = 20  # steps between the lines of a --trace
EDGE_X = 0.45  # m: the hand's |x| past this is at the workspace's edge (MetaWorld's hand x limits are +-0.5)


def load(run: Path, task: str) -> tuple[BaseAlgorithm, Callable[[np.ndarray], np.ndarray], str, int]:
    """The model, its observation normalisation (identity without VecNormalize), task and seed of RUN."""
    if run.is_dir():
        config = json.loads((run / "config.json").read_text())["config"]
        return QTransformer.load(run / "model.zip", device="cpu"), lambda obs: obs, config["task"], config["seed"]
    algo, seed = run.stem.rsplit("_seed", 1)
    model = (SAC if algo.startswith("sac") else QTransformer).load(run, device="cpu")  # sac, sac-rerun, ...
    stats = run.with_name(f"{run.stem}_vecnormalize.pkl")
    if not stats.exists():
        return model, lambda obs: obs, task, int(seed)
    with stats.open("rb") as file:
        vec_normalize = pickle.load(file)  # VecNormalize without its venv: normalize_obs needs only its statistics
    return model, vec_normalize.normalize_obs, task, int(seed)


def first_dim_q(model: BaseAlgorithm, obs: np.ndarray) -> np.ndarray | None:
    """QTransformer only: the greedy decode's Q-values of the first action dimension over its bins, (K,)."""
    if not isinstance(model, QTransformer):
        return None
    with th.no_grad():
        q_values = model.q_net.first_dim_q_values(model.policy.obs_to_tensor(obs)[0])  # (1, H, K)
    return q_values.amin(dim=1)[0].numpy()


def episode(model: BaseAlgorithm, normalize: Callable[[np.ndarray], np.ndarray], env, reset_seed: int) -> dict:
    obs, _ = env.reset(seed=reset_seed)
    start = obs[OBJECT].copy()
    hand_to_object, hand_x, first_success, total, info, steps = [], [], None, 0.0, {}, 0
    alike, q_spreads, q_maxima = [], [], []  # per step: action dims within 0.1 of each other; first-dim Q
    trace = []  # every TRACE_EVERY steps: hand, action, first-dim Q maximum and its bin (printed by --trace)
    for steps in range(1, 100_000):
        model_obs = normalize(obs)
        action, _ = model.predict(model_obs, deterministic=True)
        alike.append(float(np.ptp(action) < 0.1))
        q_first = first_dim_q(model, model_obs)
        if q_first is not None:
            q_spreads.append(float(np.ptp(q_first)))
            q_maxima.append(float(q_first.max()))
        if steps % TRACE_EVERY == 1:
            q_text = "" if q_first is None else f"  first-dim Q max {q_first.max():6.1f} at bin {q_first.argmax():3d}"
            trace.append(f"  step {steps:3d}  hand {np.round(obs[HAND], 3)}  action {np.round(action, 2)}{q_text}")
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        hand_to_object.append(float(np.linalg.norm(obs[HAND] - obs[OBJECT])))
        hand_x.append(abs(float(obs[HAND][0])))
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
        "max_abs_hand_x": round(max(hand_x), 4),
        "final_obj_to_target": round(float(info.get("obj_to_target", np.nan)), 4),
        "reward": round(total, 1),
        "steps": steps,
        "action_dims_alike": round(float(np.mean(alike)), 3),
        **({"q_first_spread": round(float(np.mean(q_spreads)), 4)} if q_spreads else {}),
        **({"q_first_max": round(float(np.mean(q_maxima)), 3)} if q_maxima else {}),
        "_trace": trace,  # not written to the JSON lines
    }


def mean_or_nan(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return float(values.mean()) if values.size else float("nan")


def column(rows: list[dict], key: str) -> np.ndarray:
    """One field of every row (NaN where a row lacks it: files written before it existed, or SAC's Q)."""
    return np.array([row.get(key, np.nan) for row in rows], dtype=float)


def by_object_x(rows: list[dict], bin_width: float) -> None:
    """Print success, and how close the hand came in successes and failures, per bin of the object's start x;
    then, where the rows have them, the fraction of steps with all action dims alike and the first dimension's
    Q-values (spread over bins, and maximum: the action gap and the value the greedy decode sees)."""
    x = np.array([row["object_x"] for row in rows])
    success = np.array([row["success"] for row in rows])
    closest = np.array([row["min_hand_to_object"] for row in rows])
    extras = {key: column(rows, key) for key in ("action_dims_alike", "q_first_spread", "q_first_max")}
    print(f"success {success.mean():.2f} over {len(rows)} episodes")
    failed = ~success
    if failed.any():
        edge = column(rows, "max_abs_hand_x")[failed]  # NaN in files written before the field existed
        at_edge = f"; hand at the workspace's x edge (|x| > {EDGE_X}): {np.mean(edge > EDGE_X):.2f}"
        never = np.mean(closest[failed] >= REACHED)
        print(f"failures: {failed.sum()}; never within {REACHED} m of the object: {never:.2f}", end="")
        print(at_edge if not np.isnan(edge).any() else "")
    for low in np.arange(np.floor(x.min() / bin_width) * bin_width, x.max(), bin_width):
        inside = (x >= low) & (x < low + bin_width)
        if inside.any():
            hit, miss = (mean_or_nan(closest[inside & success]), mean_or_nan(closest[inside & failed]))
            never = (closest[inside & failed] >= REACHED).sum()
            print(
                f"object x in [{low:+.2f}, {low + bin_width:+.2f}): success {success[inside].mean():.2f} "
                f"({inside.sum()} episodes); closest hand-to-object: successes {hit:.3f} m, failures {miss:.3f} m; "
                f"failures never within {REACHED} m: {never} of {(inside & failed).sum()}"
            )
            for key, values in extras.items():
                if not np.isnan(values[inside]).all():
                    hit, miss = mean_or_nan(values[inside & success]), mean_or_nan(values[inside & ~success])
                    print(f"    {key}: successes {hit:.3f}, failures {miss:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, nargs="?", help="train's run folder, or learning.py's ALGO_seedS.zip")
    parser.add_argument("--task", default="door-unlock-v3", help="task of an ALGO_seedS.zip (a run folder has its own)")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--out", type=Path, default=None, help="JSON lines (default: print only)")
    parser.add_argument("--bin-width", type=float, default=0.05, help="width of the object-x bins of the summary")
    parser.add_argument("--task-seed", type=int, default=None, help="seed of the task set (default: the run's)")
    parser.add_argument("--trace", type=int, default=0, help="print the first N failures that never reach the object")
    parser.add_argument("--pool", type=Path, nargs="+", default=None, help="summarize these JSON-lines files together")
    args = parser.parse_args()
    if args.pool is not None:
        rows = [json.loads(line) for path in args.pool for line in path.read_text().splitlines()]
        print(f"{len(args.pool)} files pooled")
        by_object_x(rows, args.bin_width)
        return
    if args.run is None:
        parser.error("give a run folder, or --pool FILES")
    th.set_num_threads(1)
    model, normalize, task, seed = load(args.run, args.task)
    env = make_metaworld_env(task, seed=seed if args.task_seed is None else args.task_seed)
    rows = [episode(model, normalize, env, 1000 + i) for i in range(args.episodes)]
    env.close()
    traces = {row["reset_seed"]: row.pop("_trace") for row in rows}
    unreached = [row for row in rows if not row["success"] and row["min_hand_to_object"] >= REACHED]
    for row in unreached[: args.trace]:
        start = (row["object_x"], row["object_y"], row["object_z"])
        print(f"failure, reset seed {row['reset_seed']}, object at {start}:", *traces[row["reset_seed"]], sep="\n")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("".join(json.dumps(row) + "\n" for row in rows))
    print(f"{args.run}:", end=" ")
    by_object_x(rows, args.bin_width)


if __name__ == "__main__":
    main()
