"""The lone-token A/B of ``ab.py`` with the model under bf16 autocast (``precision="bf16"``).

python benchmarks/results/ab_2026-12-21_fortyfirst/ab_lone_token_bf16.py
"""

import sys
from pathlib import Path

import torch as th

sys.path.insert(0, str(Path(__file__).parent))
import ab  # this folder's script


def main() -> None:
    th.set_num_threads(1)
    m = ab.model("bf16")
    for batch in (256, 512):
        arms = {"old": (m, ab.old_attention, ab.NEW_Q_HEAD), "new": (m, ab.NEW_ATTENTION, ab.NEW_Q_HEAD)}
        ab.report(f"lone_token, bf16 autocast, batch {batch}:", ab.interleaved(arms, batch, rounds=10))


if __name__ == "__main__":
    main()
