"""A/B in one process: ``compile_update=False`` against ``True`` at the host's default precision ("auto"; fp32 on a
CPU without fast bf16), alternating rounds, medians.

    python ab_compile_fp32.py BATCH UPDATES_PER_ROUND ROUNDS [PRECISION]
"""

import statistics
import sys
import time

import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents

th.set_num_threads(1)
batch, updates, rounds = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
precision = sys.argv[4] if len(sys.argv) > 4 else "auto"
env = make_agents("door-unlock-v3", 1, seed=0)
models = {
    compiled: QTransformer(
        "MlpPolicy", env, seed=0, learning_starts=0, compile_update=compiled, policy_kwargs={"precision": precision}
    )
    for compiled in (False, True)
}
for model in models.values():
    model.learn(600)
    model.train(3, batch)  # compiles for this batch size
times: dict[bool, list[float]] = {compiled: [] for compiled in models}
for _ in range(rounds):
    for compiled, model in models.items():
        start = time.perf_counter()
        model.train(updates, batch)
        times[compiled].append((time.perf_counter() - start) / updates * 1e3)
eager, compiled = statistics.median(times[False]), statistics.median(times[True])
above = sum(e / c > 1 for e, c in zip(times[False], times[True], strict=True))
print(
    f"batch {batch}, precision {precision} (bf16 body: {models[False].q_net.bf16()}): eager {eager:.1f} ms, "
    f"compiled {compiled:.1f} ms, eager / compiled {eager / compiled:.2f}x, rounds above 1: {above} of {rounds}"
)
