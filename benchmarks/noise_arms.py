"""Reward arms under biased noise: AUC of success beside the noise-free runs and the seed code's median.

Each ``--arm LABEL=GLOB`` names the run folders of one arm (one per seed; ``eval.csv`` with the paper
protocol's x-axis). The first arm is the reference (noise-free): every arm's AUC is also given as a
ratio to its mean. AUC is Fig. 5's: the area under success vs env step over the evaluations, divided
by the span (``sb3_qtransformer.experiments.auc``). The seed code's own median runs (experiment
``noise -1(depot)``, 1 agent, 600k steps) are shown over the same span and over their whole 600k.

    python benchmarks/noise_arms.py \\
        --arm "noise-free=benchmarks/results/paper_small/door-unlock-s*" \\
        --arm "mu 20, median + debias=benchmarks/results/noise_door_unlock/mu20-median-debias-s*" \\
        --figure docs/figures/noise_arms_door_unlock.png
"""

import argparse
import glob
from pathlib import Path

import numpy as np
import pandas as pd
from seed_code_compare import DEFAULT_REFERENCE, save_success_figure, seed_code_run  # a script beside this one

from sb3_qtransformer.experiments import auc

SEED_CODE_CELLS = {"seed code, median, mu 0 sigma 0.1": "0,0.1", "seed code, median, mu 20 sigma 1": "20,1"}


def read_arm(pattern: str) -> list[pd.DataFrame]:
    runs = [pd.read_csv(Path(f) / "eval.csv") for f in sorted(glob.glob(pattern)) if (Path(f) / "eval.csv").exists()]
    if not runs:
        raise SystemExit(f"no run folders match {pattern!r}")
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arm", action="append", required=True, metavar="LABEL=GLOB", help="first: noise-free")
    parser.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE)
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()

    arms = {label: read_arm(pattern) for label, pattern in (arm.split("=", 1) for arm in args.arm)}
    span = min(int(run["step"].max()) for runs in arms.values() for run in runs)
    reference_auc = None
    print(f"AUC of success over (0, {span:,}] env steps of one agent (mean +- s.d. over seeds)")
    print("| arm | seeds | AUC | AUC / noise-free | success at the end |")
    print("| --- | --- | --- | --- | --- |")
    for label, runs in arms.items():
        clipped = [run[run["step"] <= span] for run in runs]
        aucs = np.array([auc(run["step"], run["success_rate"]) for run in clipped])
        finals = np.array([run["success_rate"].iloc[-1] for run in clipped])
        reference_auc = aucs.mean() if reference_auc is None else reference_auc
        print(
            f"| {label} | {len(runs)} | {aucs.mean():.3f} +- {aucs.std():.3f} | {aucs.mean() / reference_auc:.2f} "
            f"| {finals.mean():.2f} +- {finals.std():.2f} |"
        )
    reference = pd.read_csv(args.reference)
    curves = {}
    for label, cell in SEED_CODE_CELLS.items():
        run = seed_code_run(reference, "noise -1(depot)", cell=cell)
        curves[label] = run
        within = run[run["env_step_per_agent"] <= span]
        short = auc(within["env_step_per_agent"], within["success"])
        whole = auc(run["env_step_per_agent"], run["success"])
        print(f"| {label} (1 run) | 1 | {short:.3f} (600k: {whole:.3f}) | - | {within['success'].iloc[-1]:.2f} |")
    ratio = curves["seed code, median, mu 20 sigma 1"]
    base = curves["seed code, median, mu 0 sigma 0.1"]
    print(
        "seed code's own ratio, median mu 20 / mu 0 sigma 0.1, over 600k: "
        f"{auc(ratio['env_step_per_agent'], ratio['success']) / auc(base['env_step_per_agent'], base['success']):.2f}"
    )

    if args.figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        for index, (label, runs) in enumerate(arms.items()):
            table = pd.concat(runs).groupby("step")["success_rate"].agg(["mean", "std"]).reset_index().fillna(0)
            table = table[table["step"] <= span]
            ax.plot(table["step"], table["mean"], color=f"C{index}", label=f"{label} ({len(runs)} seeds)")
            ax.fill_between(table["step"], table["mean"] - table["std"], table["mean"] + table["std"], alpha=0.15)
        for style, (label, run) in zip(("k:", "k--"), curves.items(), strict=True):
            within = run[run["env_step_per_agent"] <= span]
            ax.plot(within["env_step_per_agent"], within["success"], style, label=label)
        title = "door-unlock-v3, 1 agent: reward arms under noise (mean +- s.d.)"
        save_success_figure(fig, ax, title, args.figure, legend_size=7)


if __name__ == "__main__":
    main()
