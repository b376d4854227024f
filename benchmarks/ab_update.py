"""Update time of QTransformer variants, in alternating blocks in one process: ratios that hold on a busy machine.

Each variant is a model on door-unlock-v3 with its own ``policy_kwargs``; each round times a block of
updates of every variant in turn, and the script prints each one's median ms and the median of its
per-round ratio to the first variant (above 1: faster than the first).

  python benchmarks/ab_update.py --batch 256 --variants '{"loop": {"optimizer_kwargs": {"fused": false}}, "fused": {}}'

``--sdpa-too`` also times every variant with its attention on SDPA (``attention.use_compiled = False``; the
compiled product runs only for bf16 on CPU), as ``name/sdpa``.
"""

import argparse
import json
import statistics
import time

import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.qtransformer import attention


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", required=True, help="JSON: {name: policy_kwargs}; the first is the baseline")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--block", type=int, default=20, help="updates per timed block")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sdpa-too", action="store_true", help="also time each variant with SDPA attention")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    env = make_agents("door-unlock-v3", 1, seed=0)
    models = {}
    for name, policy_kwargs in json.loads(args.variants).items():
        models[name] = QTransformer("MlpPolicy", env, seed=0, learning_starts=0, policy_kwargs=policy_kwargs)
        models[name].learn(300)  # a buffer to sample from
    runs = [(name, model, True) for name, model in models.items()]
    if args.sdpa_too:
        runs += [(f"{name}/sdpa", model, False) for name, model in models.items()]
    times: dict[str, list[float]] = {name: [] for name, _, _ in runs}
    for _ in range(args.rounds):
        for name, model, compiled in runs:
            attention.use_compiled = compiled
            model.train(2, args.batch)  # warm-up
            start = time.perf_counter()
            model.train(args.block, args.batch)
            times[name].append((time.perf_counter() - start) / args.block * 1e3)
    base = next(iter(times))
    print(f"batch {args.batch}, {args.rounds} rounds of {args.block} updates, torch threads {args.threads}")
    for name, values in times.items():
        ratio = statistics.median(b / v for b, v in zip(times[base], values, strict=True))
        print(f"{name:>12s} {statistics.median(values):8.2f} ms   x{ratio:.3f} vs {base}")
    env.close()


if __name__ == "__main__":
    main()
