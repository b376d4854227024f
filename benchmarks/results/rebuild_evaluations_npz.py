"""Rebuild a run folder's evaluations.npz from its committed versions: before the forty-seventh session each resume
rewrote it with that invocation's evaluations only (eval.csv was whole). Written only when the union matches eval.csv's
steps, success rates and mean rewards.

    python benchmarks/results/rebuild_evaluations_npz.py benchmarks/results/paper_n4/door-unlock-n4-s1
"""

import io
import subprocess
import sys

import numpy as np
import pandas as pd

run = sys.argv[1]
path = f"{run}/evaluations.npz"
commits = subprocess.run(
    ["git", "log", "--format=%H", "--reverse", "--", path], capture_output=True, text=True
).stdout.split()
blobs = [subprocess.run(["git", "show", f"{c}:{path}"], capture_output=True).stdout for c in commits]
versions = [np.load(io.BytesIO(b)) for b in blobs if b]  # empty: the commit deleted the file
versions.append(np.load(path))
entries = {}
for saved in versions:  # later versions win at a repeated timestep (the re-done evaluation, as in eval.csv)
    for i, t in enumerate(saved["timesteps"]):
        entries[int(t)] = {k: saved[k][i] for k in ("results", "ep_lengths", "successes")}
steps = sorted(entries)
csv = pd.read_csv(f"{run}/eval.csv")
assert csv["timesteps"].tolist() == steps, (csv["timesteps"].tolist(), steps)
successes = np.array([entries[t]["successes"].mean() for t in steps])
assert np.allclose(successes, csv["success_rate"]), (successes, csv["success_rate"].tolist())
assert np.allclose([entries[t]["results"].mean() for t in steps], csv["mean_reward"])
np.savez(
    path,
    timesteps=np.array(steps),
    **{k: np.array([entries[t][k] for t in steps]) for k in ("results", "ep_lengths", "successes")},
)
print(run, len(commits), "committed versions;", len(steps), "evaluations, matching eval.csv")
