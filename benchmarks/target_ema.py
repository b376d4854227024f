"""The target network's EMA (eq. 10) at the defaults: SB3's ``polyak_update`` against the fused lerp that
``QTransformer._update_target`` runs, per call and as a share of one update, in the same process.

    python benchmarks/target_ema.py --env reach-v3 --batch 256
"""

import argparse
import time

import torch as th
from stable_baselines3.common.utils import polyak_update

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents


def per_call_us(fn, calls: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="reach-v3")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--updates", type=int, default=50)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = QTransformer("MlpPolicy", make_agents(args.env, 1, seed=0), learning_starts=args.batch, seed=0)
    model.learn(args.batch)  # a buffer to update from
    online, target = list(model.q_net.parameters()), list(model.q_net_target.parameters())
    tau = model.tau

    def sb3() -> None:
        polyak_update(online, target, tau)

    polyak = per_call_us(sb3, args.calls)
    lerp = per_call_us(model._update_target, args.calls)
    update = per_call_us(lambda: model.train(1, args.batch), args.updates)
    print(f"{len(online)} tensors, {sum(p.numel() for p in online):,} numbers; one update at batch {args.batch}")
    print(f"| EMA | us per call | share of one update ({update:.0f} us) |")
    print("| --- | --- | --- |")
    for name, us in (("SB3 polyak_update (anchor)", polyak), ("torch._foreach_lerp_", lerp)):
        print(f"| {name} | {us:.0f} | {us / update:.1%} |")
    print(f"lerp / polyak_update: {lerp / polyak:.2f}x the time")


if __name__ == "__main__":
    main()
