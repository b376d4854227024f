"""A/B in one process: the update with denormals flushed to zero (``torch.set_flush_denormal``) or not.

python abflush.py NETWORK BATCH UPDATES_PER_ROUND ROUNDS   # NETWORK: default or paper (bf16 body)
"""

import statistics
import sys
import time

import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.protocols import get_protocol

th.set_num_threads(1)
network, batch, updates, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
kwargs = {**get_protocol("paper").algo_kwargs(1)} if network == "paper" else {}
kwargs["learning_starts"] = 0
kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), "precision": "bf16"}
model = QTransformer("MlpPolicy", make_agents("door-unlock-v3", 1, seed=0), seed=0, **kwargs)
model.learn(300)
model.train(2, batch)
times: dict[bool, list[float]] = {True: [], False: []}
for _ in range(rounds):
    for flush in (False, True):
        th.set_flush_denormal(flush)
        start = time.perf_counter()
        model.train(updates, batch)
        times[flush].append((time.perf_counter() - start) / updates * 1e3)
for flush, values in times.items():
    print("flush", flush, " ".join(f"{x:.1f}" for x in values), f"median {statistics.median(values):.1f}")
print("ratios", " ".join(f"{a / b:.2f}" for a, b in zip(times[False], times[True], strict=True)))
