"""Window means of fp32 against bf16 paper-protocol runs on door-unlock, per seed, with Welch's t.

python benchmarks/results/paper_fp32/compare.py      # from the repository root
"""

import numpy as np
import pandas as pd
from scipy import stats

WINDOWS = [(0, 80_000), (80_000, 200_000), (150_000, 200_000), (0, 200_000)]  # (lo, hi]: evaluations with lo < x <= hi


def success(folder: str, seed: int) -> pd.Series:
    return pd.read_csv(f"benchmarks/results/{folder}/door-unlock-n1-s{seed}/eval.csv").set_index("step")["success_rate"]


def main() -> None:
    runs = {
        "fp32": {s: success("paper_fp32", s) for s in (0, 1, 2)},
        "bf16": {s: success("paper", s) for s in (0, 1, 2)},
    }
    for lo, hi in WINDOWS:
        means = {  # only the seeds whose run reaches the window's end
            name: {s: v[(v.index > lo) & (v.index <= hi)].mean() for s, v in seeds.items() if v.index.max() >= hi}
            for name, seeds in runs.items()
        }
        cells = [
            f"{name} {np.mean(list(m.values())):.2f} +- {np.std(list(m.values()), ddof=1):.2f} "
            f"(seeds {list(m)}: {', '.join(f'{x:.2f}' for x in m.values())})"
            for name, m in means.items()
        ]
        t = stats.ttest_ind(list(means["fp32"].values()), list(means["bf16"].values()), equal_var=False)
        print(f"({lo}, {hi}]: " + " | ".join(cells) + f" | Welch t {t.statistic:.2f}, p {t.pvalue:.2f}")


if __name__ == "__main__":
    main()
