"""A/B in one process: the eager fp32 update with SDPA against the same update with the compiled written-out
attention (``attention._compiled_attention``, which runs for bf16 only), alternating rounds, medians.

    python ab_attention_fp32.py BATCH UPDATES_PER_ROUND ROUNDS
"""

import contextlib
import statistics
import sys
import time
from unittest import mock

import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.qtransformer import attention, policies

th.set_num_threads(1)
batch, updates, rounds = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
env = make_agents("door-unlock-v3", 1, seed=0)
kwargs = {"seed": 0, "learning_starts": 0, "compile_update": False, "policy_kwargs": {"precision": "fp32"}}
models = {name: QTransformer("MlpPolicy", env, **kwargs) for name in ("sdpa", "compiled")}


def compiled_attention(q, k, v, dropout_p=0.0):
    return attention._compiled_attention(q, k, v)


def variant(name: str) -> contextlib.AbstractContextManager:
    if name == "sdpa":
        return contextlib.nullcontext()
    return mock.patch.object(policies, "causal_attention", compiled_attention)


for name, model in models.items():
    with variant(name):
        model.learn(600)
        model.train(3, batch)
times: dict[str, list[float]] = {name: [] for name in models}
for _ in range(rounds):
    for name, model in models.items():
        with variant(name):
            start = time.perf_counter()
            model.train(updates, batch)
            times[name].append((time.perf_counter() - start) / updates * 1e3)
sdpa, compiled = statistics.median(times["sdpa"]), statistics.median(times["compiled"])
above = sum(s / c > 1 for s, c in zip(times["sdpa"], times["compiled"], strict=True))
print(
    f"batch {batch}, fp32: SDPA {sdpa:.1f} ms, compiled written-out attention {compiled:.1f} ms, "
    f"SDPA / compiled {sdpa / compiled:.2f}x, rounds above 1: {above} of {rounds}"
)
