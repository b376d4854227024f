"""A study's curves beside the seed code's runs of the same cells, on one x-axis (env steps of one agent).

Reads a results folder of ``sb3-qtransformer study run`` (Fig. 2's ``lr_schedules_agents`` or Fig. 4's
``noise_fixed_mean`` / ``noise_fixed_sigma``) and the seed code's logs (``seed_code_eval_logs.csv``), finds
each cell's seed-code run, prints success at fixed x (mean +- s.d. over seeds, and the seed code's at the
same x) with the AUC over the study's span, and draws one panel per cell.

    python benchmarks/study_vs_seed_code.py benchmarks/results/studies/lr_schedules_agents-learning \\
        --figure docs/figures/study_lr_schedules_learning.png

Seed-code cells: Fig. 2's experiment is the schedule's name (``log_curve`` at 1 agent is ``linear``, as
section 4.2 defines it, and the seed code ran only that); Fig. 4's is ``noise(depot)`` for the plain
reward and ``noise -1(depot)`` for the median, cell ``"mu,sigma"``.
"""

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd
from seed_code_compare import DEFAULT_REFERENCE, at_or_before, seed_code_run  # a script beside this one

from sb3_qtransformer.experiments import auc
from sb3_qtransformer.experiments.report import load_results, study_record


def seed_code_key(row: pd.Series, base: dict) -> tuple[str, str | None, int]:
    """(experiment, cell or None, agents) of the seed code's run of one of our cells (``base``: the study's)."""
    row = pd.concat([pd.Series(base), row])  # a field the grid does not set comes from the study's base
    row = row[~row.index.duplicated(keep="last")]
    if "lr_schedule" in row and isinstance(row["lr_schedule"], str):
        agents = int(row["agents"])
        return ("linear" if agents == 1 else row["lr_schedule"]), None, agents
    experiment = (
        "noise -1(depot)" if row.get("robust") or row.get("reward") in ("median", "median+debias") else "noise(depot)"
    )
    return experiment, f"{row['noise_mean']:g},{row['noise_std']:g}", 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", type=Path, help="results folder of `sb3-qtransformer study run`")
    parser.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE)
    parser.add_argument("--every", type=int, default=None, help="x of the table's columns (default: 2 evaluations)")
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()

    reference = pd.read_csv(args.reference)
    results = load_results(args.study)
    record = study_record(args.study)
    axes = list(record["study"]["grid"])
    budget = record["study"]["budgets"][record["budget"]]
    span, eval_steps = int(budget["timesteps"]), set(results["step"])
    every = args.every or 2 * int(budget["eval_freq"])
    checkpoints = list(range(every, span + 1, every))
    header = ["cell", "seeds", *(f"{x:,}" for x in checkpoints), f"AUC (0, {span:,}]", "seed code: same x", "its AUC"]
    print("success at x = env steps of one agent: ours (mean +- s.d. over seeds) | the seed code's one run")
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    panels = []
    for values, cell in results.groupby(axes, sort=False):
        values = values if isinstance(values, tuple) else (values,)
        name = ", ".join(f"{axis} {value}" for axis, value in zip(axes, values, strict=True))
        runs = [run.rename(columns={"success_rate": "success"}) for _, run in cell.groupby("seed")]
        reached = [run for run in runs if run["step"].max() >= span * 0.95]  # finished runs only
        ours = []
        for x in checkpoints:
            at_x = pd.Series([at_or_before(run, "step", x) for run in runs]).dropna()
            ours.append(f"{at_x.mean():.2f} +- {at_x.std(ddof=0):.2f}" if len(at_x) else "-")
        aucs = [auc(run["step"], run["success"]) for run in reached]
        our_auc = f"{np.mean(aucs):.3f} +- {np.std(aucs):.3f}" if aucs else "not reached"
        key = seed_code_key(cell.iloc[0], record["study"].get("base", {}))
        seed_code = seed_code_run(reference, key[0], key[2], key[1])
        same_steps = seed_code[seed_code["env_step_per_agent"].isin(eval_steps)]  # the AUC over our evaluations' x
        theirs = ", ".join(f"{at_or_before(seed_code, 'env_step_per_agent', x):.1f}" for x in checkpoints)
        their_auc = auc(same_steps["env_step_per_agent"], same_steps["success"]) if len(same_steps) else math.nan
        print(f"| {name} | {len(runs)} | " + " | ".join(ours) + f" | {our_auc} | {theirs} | {their_auc:.3f} |")
        panels.append((name, runs, seed_code, key))

    if args.figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        columns = min(len(panels), 4)
        rows = math.ceil(len(panels) / columns)
        fig, axs = plt.subplots(rows, columns, figsize=(3.6 * columns, 3.0 * rows), squeeze=False)
        for ax, (name, runs, seed_code, key) in zip(axs.flat, panels, strict=False):
            seed_code_label = f"seed code: {key[0]}" + (f" {key[1]}" if key[1] else "") + f", n={key[2]}"
            ax.plot(seed_code["env_step_per_agent"], seed_code["success"], color="k", alpha=0.6, label=seed_code_label)
            for index, run in enumerate(runs):
                ax.plot(run["step"], run["success"], color="C0", label="QTransformer" if index == 0 else None)
            ax.set_xlim(0, span * 1.5)
            ax.set_ylim(-0.03, 1.03)
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("env steps of one agent", fontsize=8)
            ax.set_ylabel("eval success (last step)", fontsize=8)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        for ax in list(axs.flat)[len(panels) :]:
            ax.axis("off")
        fig.tight_layout()
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.figure, dpi=110)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
