"""compile_decode="auto" in a real run: reach-v3 at the defaults, no compile within 21.5k steps, then compiled.

Prints the greedy decodes counted, whether the decode is compiled, that it equals the eager one, and
the predict latency at the end.

    python benchmarks/compile_decode_auto.py
"""

import time

import numpy as np
import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents


def report(model: QTransformer, obs: th.Tensor) -> None:
    net = model.q_net
    print(f"greedy decodes per batch size {net._eager_decodes}, compiled: {net._compiled_decode is not None}")
    with th.inference_mode():
        print("equal to the eager decode:", th.equal(net.greedy_bins(obs), net._greedy_bins(obs)))


def main() -> None:
    th.set_num_threads(1)
    model = QTransformer("MlpPolicy", make_agents("reach-v3", 1, seed=0), seed=0)
    obs = th.as_tensor(np.stack([model.observation_space.sample()]))
    for steps in (21_500, 3_000):
        start = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        print(f"learn({steps}): {time.perf_counter() - start:.1f} s")
        report(model, obs)
    start = time.perf_counter()
    for _ in range(300):
        model.predict(obs[0].numpy(), deterministic=True)
    print(f"predict, batch 1: {(time.perf_counter() - start) / 300 * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
