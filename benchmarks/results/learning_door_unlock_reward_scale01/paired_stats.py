"""A QTransformer run (default: qtransformer-rs01, the defaults) minus SAC (or BASELINE), paired by seed:
last-50k and all-evaluation mean success, 95% CI.

python paired_stats.py FOLDER 0,1,2,3,4,5,6 [ALGO [BASELINE]]
"""

import sys

import numpy as np
import pandas as pd
from scipy import stats

folder, seeds = sys.argv[1], [int(s) for s in sys.argv[2].split(",")]
algo = sys.argv[3] if len(sys.argv) > 3 else "qtransformer-rs01"
baseline = sys.argv[4] if len(sys.argv) > 4 else "sac"


def mean_success(algo: str, seed: int, after: int) -> float:
    evals = pd.read_csv(f"{folder}/{algo}_seed{seed}.csv")
    return evals[evals.step > after].success_rate.mean()


for name, after in (("last 50k", 150_000), ("all 20", 0)):
    qt = np.array([mean_success(algo, s, after) for s in seeds])
    sac = np.array([mean_success(baseline, s, after) for s in seeds])
    diff = qt - sac
    half = stats.t.ppf(0.975, len(seeds) - 1) * diff.std(ddof=1) / np.sqrt(len(seeds))
    for label, x in ((algo, qt), (baseline, sac)):
        print(f"{name}, {label}: {x.mean():.3f} +- {x.std(ddof=1):.3f} per seed {np.round(x, 2)}")
    welch = stats.ttest_ind(qt, sac, equal_var=False).pvalue
    print(f"   paired diff {diff.mean():+.3f}, 95% CI [{diff.mean() - half:+.3f}, {diff.mean() + half:+.3f}]", end=", ")
    print(f"paired t p={stats.ttest_rel(qt, sac).pvalue:.3f}, Welch p={welch:.3f}")
