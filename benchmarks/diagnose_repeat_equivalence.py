"""Where the defaults' in-algorithm repeat and ``--protocol repeat2``'s env repeat part, on one seed.

Trains ``QTransformer`` both ways for the same raw env steps (in the algorithm: ``action_repeat=2``,
``learning_starts`` doubled to count the same 1,000 decisions; in the env: ``repeat2``'s kwargs) and prints, per
replay-buffer field, the first decision at which the two buffers differ.

    python benchmarks/diagnose_repeat_equivalence.py --task door-unlock-v3 --steps 4000 --seed 0
"""

import argparse

import numpy as np
import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.protocols import get_protocol


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="door-unlock-v3")
    parser.add_argument("--steps", type=int, default=4000, help="raw env steps of each run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-starts", type=int, default=1000, help="random decisions of each run")
    args = parser.parse_args()
    th.set_num_threads(1)
    decisions = args.steps // 2
    kwargs = {"seed": args.seed, "buffer_size": decisions}
    inside = QTransformer(
        "MlpPolicy", make_agents(args.task, 1, seed=args.seed), learning_starts=2 * args.learning_starts, **kwargs
    )
    inside.learn(args.steps)
    repeat2 = get_protocol("repeat2")
    env = make_agents(args.task, 1, seed=args.seed, env_kwargs=repeat2.env_kwargs())
    in_env = QTransformer("MlpPolicy", env, learning_starts=args.learning_starts, **kwargs, **repeat2.algo_kwargs(1))
    in_env.learn(decisions)
    rows = min(inside.replay_buffer.size(), in_env.replay_buffer.size())
    print(f"{rows} decisions each; updates {inside._n_updates} (in the algorithm) and {in_env._n_updates} (in the env)")
    for name in ("observations", "next_observations", "actions", "rewards", "dones"):
        a = getattr(inside.replay_buffer, name)[:rows].reshape(rows, -1)
        b = getattr(in_env.replay_buffer, name)[:rows].reshape(rows, -1)
        differing = np.flatnonzero(~np.isclose(a, b, rtol=1e-6).all(axis=1))
        first = differing[0] if len(differing) else None
        print(f"{name:18s} first differing decision: {first} (max difference {np.abs(a - b).max():.3g})")


if __name__ == "__main__":
    main()
