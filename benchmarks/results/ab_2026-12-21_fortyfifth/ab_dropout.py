"""A/B of the paper network's update: the old dropout (F.dropout, inductor's in-graph RNG) vs the lane mask.

    python benchmarks/results/ab_2026-12-21_fortyfifth/ab_dropout.py BATCH [ROUNDS]

One model; each round times 8 updates with each dropout in turn (median of the per-round ratios).
"""

import statistics
import sys
import time

import torch as th
import torch.nn.functional as F

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.protocols import PAPER
from sb3_qtransformer.qtransformer import policies


def old_written_out(q, k, v, dropout_p=0.0):
    """attention.written_out_attention before the lane mask: F.dropout inside the compiled graph."""
    seq, dtype = q.shape[-2], q.dtype
    q, k, v = q.float(), k.float(), v.float()
    scores = (q.unsqueeze(-2) * k.unsqueeze(-3)).sum(-1) * q.shape[-1] ** -0.5
    future = th.ones(seq, seq, dtype=th.bool, device=q.device).triu(1)
    weights = scores.masked_fill(future, float("-inf")).softmax(dim=-1)
    if dropout_p > 0:
        weights = F.dropout(weights, dropout_p)
    return (weights.unsqueeze(-1) * v.unsqueeze(-3)).sum(-2).to(dtype)


old_compiled = th.compile(old_written_out, dynamic=False)
NEW = {"causal_attention": policies.causal_attention, "mask_dropout": policies.mask_dropout}
OLD = {"causal_attention": old_compiled, "mask_dropout": F.dropout}  # the bf16 network: always the compiled product


def use(functions: dict) -> None:
    for name, function in functions.items():
        setattr(policies, name, function)


def main() -> None:
    th.set_num_threads(1)
    batch = int(sys.argv[1])
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    env = make_agents("door-unlock-v3", 1, seed=0)
    hyperparams = {k: v for k, v in PAPER.hyperparams.items() if k not in ("train_freq", "gradient_steps")}
    model = QTransformer("MlpPolicy", env, seed=0, learning_starts=0, **hyperparams)
    model.learn(600)
    times: dict[str, list[float]] = {"old": [], "new": []}
    modes = {"old": OLD, "new": NEW}
    for mode in modes.values():
        use(mode)
        model.train(3, batch)
    for _ in range(rounds):
        for name, mode in modes.items():
            use(mode)
            model.train(2, batch)
            start = time.perf_counter()
            model.train(8, batch)
            times[name].append((time.perf_counter() - start) / 8 * 1e3)
    ratio = statistics.median(o / n for o, n in zip(times["old"], times["new"], strict=True))
    print(
        f"paper network, batch {batch}: old {statistics.median(times['old']):.1f} ms, new "
        f"{statistics.median(times['new']):.1f} ms, median per-round ratio old/new x{ratio:.3f} ({rounds} rounds of 8)"
    )


if __name__ == "__main__":
    main()
