"""rl-zoo3's ``train`` with QTransformer registered: every zoo flag works as for a built-in algorithm.

    python -m sb3_qtransformer.train --algo qtransformer --env MetaWorld/door-unlock-v3 \\
        --gym-packages sb3_qtransformer.envs -n 2000
"""

import rl_zoo3.train

import sb3_qtransformer.envs  # noqa: F401  (MetaWorld ids, also for SubprocVecEnv workers)
from sb3_qtransformer.zoo import register


def main() -> None:
    register()
    rl_zoo3.train.train()


if __name__ == "__main__":
    main()
