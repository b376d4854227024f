"""One algorithm's evaluation CSVs minus another's, paired by seed: mean success late and over the whole run, 95% CI.

Reads ``FOLDER/{ALGO}_seed{S}.csv`` as ``benchmarks/learning.py`` writes them (columns ``step``, ``success_rate``).
Pairing by seed also pairs the evaluation goals: a seed's evaluation env is seeded alike for every algorithm and its
goals do not depend on the policy, so evaluation k of seed S plays the same tasks in both runs.

    python benchmarks/paired_stats.py benchmarks/results/learning_door_unlock_target_every_step \
        --seeds 0 1 2 3 4 5 6 --algo qtransformer-tui1 --baseline sac
"""

import argparse

import numpy as np
import pandas as pd
from scipy import stats


def mean_success(folder: str, algo: str, seed: int, after: int) -> float:
    """Mean success of the evaluations after env step ``after`` of one run."""
    evals = pd.read_csv(f"{folder}/{algo}_seed{seed}.csv")
    return float(evals[evals.step > after].success_rate.mean())


def compare(folder: str, seeds: list[int], algo: str, baseline: str, after: int, name: str) -> None:
    """Print both means per seed and their paired difference with a t interval."""
    ours = np.array([mean_success(folder, algo, s, after) for s in seeds])
    base = np.array([mean_success(folder, baseline, s, after) for s in seeds])
    diff = ours - base
    half = stats.t.ppf(0.975, len(seeds) - 1) * diff.std(ddof=1) / np.sqrt(len(seeds))
    for label, x in ((algo, ours), (baseline, base)):
        print(f"{name}, {label}: {x.mean():.3f} +- {x.std(ddof=1):.3f} per seed {np.round(x, 2)}")
    welch = stats.ttest_ind(ours, base, equal_var=False).pvalue
    print(f"   paired diff {diff.mean():+.3f}, 95% CI [{diff.mean() - half:+.3f}, {diff.mean() + half:+.3f}]", end=", ")
    print(f"paired t p={stats.ttest_rel(ours, base).pvalue:.3f}, Welch p={welch:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="folder of {algo}_seed{S}.csv files")
    parser.add_argument("--seeds", type=int, nargs="+", required=True)
    parser.add_argument("--algo", default="qtransformer-rs01", help="the run compared (default: the defaults' label)")
    parser.add_argument("--baseline", default="sac")
    parser.add_argument("--late-after", type=int, default=150_000, help="'late' = evaluations after this env step")
    args = parser.parse_args()
    if len(args.seeds) < 2:
        parser.error("--seeds needs at least 2 seeds for a spread")
    late = f"after {args.late_after // 1000}k" if args.late_after != 150_000 else "last 50k"
    for name, after in ((late, args.late_after), ("all evals", 0)):
        compare(args.folder, args.seeds, args.algo, args.baseline, after, name)


if __name__ == "__main__":
    main()
