"""QTransformer's paper-protocol curves beside the seed code's published evaluations, on one x-axis.

Reads run folders written by ``sb3-qtransformer train --protocol paper`` (their ``eval.csv`` counts
raw env steps of one agent, as the seed code's logs do) and the seed code's logs
(``seed_code_eval_logs.csv``: experiment, cell, agents, env_step_per_agent, success, episode_reward).
Prints a table of success at fixed x (mean and s.d. over our seeds; the nearest evaluation at or
before x) and draws one figure per agent count.

    python benchmarks/seed_code_compare.py runs/door-unlock-paper-n1-s* --agents 1 \
        --figure docs/figures/seed_code_door_unlock_n1.png
"""

import argparse
from pathlib import Path

import pandas as pd

DEFAULT_REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "seed_code_eval_logs.csv"
CHECKPOINTS = (50_000, 100_000, 150_000, 200_000)


def seed_code_run(reference: pd.DataFrame, experiment: str, agents: int = 1, cell: str | None = None) -> pd.DataFrame:
    """One run of the seed code's logs (its rows are logged more than once), in step order."""
    rows = reference[(reference["experiment"] == experiment) & (reference["agents"] == agents)]
    if cell is not None:
        rows = rows[rows["cell"] == cell]
    return rows.drop_duplicates("env_step_per_agent").sort_values("env_step_per_agent")


def at_or_before(frame: pd.DataFrame, step_column: str, x: int) -> float:
    """Success of the last evaluation at or before ``x`` (NaN if none)."""
    rows = frame[frame[step_column] <= x]
    return float(rows.iloc[-1]["success"]) if len(rows) and rows[step_column].max() >= x * 0.95 else float("nan")


def window_mean(frame: pd.DataFrame, step_column: str, x: int, width: int = 50_000) -> float:
    """Mean success of the evaluations in (x - width, x] (NaN if the run did not reach x)."""
    if frame[step_column].max() < x * 0.95:
        return float("nan")
    rows = frame[(frame[step_column] > x - width) & (frame[step_column] <= x)]
    return float(rows["success"].mean())


def read_runs(paths: list[Path]) -> list[pd.DataFrame]:
    """Evaluations of run folders (their ``eval.csv``) or CSV files, with a ``success`` column."""
    return [
        pd.read_csv(path / "eval.csv" if path.is_dir() else path).rename(columns={"success_rate": "success"})
        for path in paths
    ]


def cells(runs: list[pd.DataFrame], x: int) -> tuple[str, str]:
    """Success at ``x`` (mean +- s.d. over runs) and the mean over (x - 50k, x], as table cells."""
    values = pd.Series([at_or_before(run, "step", x) for run in runs]).dropna()
    windows = pd.Series([window_mean(run, "step", x) for run in runs]).dropna()
    at_x = f"{values.mean():.2f} +- {values.std(ddof=0):.2f} ({len(values)})" if len(values) else "not reached"
    window = f"{windows.mean():.2f} ({len(windows)})" if len(windows) else "not reached"
    return at_x, window


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="run folders of one configuration (one per seed)")
    parser.add_argument("--agents", type=int, default=1)
    parser.add_argument("--experiment", default="linear", help="seed-code experiment to compare with")
    parser.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE)
    parser.add_argument("--label", default="QTransformer (paper protocol)")
    parser.add_argument("--baseline", type=Path, nargs="*", default=[], help="run folders or CSVs of a baseline")
    parser.add_argument("--baseline-label", default="SAC (paper protocol)")
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()

    reference = pd.read_csv(args.reference)
    seed_code = seed_code_run(reference, args.experiment, args.agents)
    groups = {args.label: (args.runs, read_runs(args.runs))}
    if args.baseline:
        groups[args.baseline_label] = (args.baseline, read_runs(args.baseline))

    seeds = [len(runs) for _, runs in groups.values()]
    print(f"success at x = env steps of one agent, {args.agents} agent(s); seeds per group: {seeds}")
    header = ["x", "seed code at x"] + [f"{label} at x (mean +- s.d., seeds)" for label in groups]
    header += ["seed code, mean over (x-50k, x]"] + [f"{label}, same" for label in groups]
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    for x in CHECKPOINTS:
        at_x, window = zip(*(cells(runs, x) for _, runs in groups.values()), strict=True)
        reference_value = at_or_before(seed_code, "env_step_per_agent", x)
        reference_window = window_mean(seed_code, "env_step_per_agent", x)
        row = [f"{x:,}", f"{reference_value:.2f}", *at_x, f"{reference_window:.2f}", *window]
        print("| " + " | ".join(row) + " |")

    if args.figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        label = f"seed code ({args.experiment})"
        ax.plot(seed_code["env_step_per_agent"], seed_code["success"], color="k", label=label)
        for color, (group_label, (_, runs)) in zip(("C0", "C1"), groups.items(), strict=False):
            for frame in runs:  # each seed thin, then the mean and s.d. over the steps every seed reached
                ax.plot(frame["step"], frame["success"], color=color, alpha=0.25, linewidth=0.8)
            success = pd.concat([frame.set_index("step")["success"] for frame in runs], axis=1, join="inner")
            mean, sd = success.mean(axis=1), success.std(axis=1, ddof=0)
            ax.plot(mean.index, mean, color=color, linewidth=2, label=f"{group_label}, mean +- s.d.")
            ax.fill_between(mean.index, mean - sd, mean + sd, color=color, alpha=0.15, linewidth=0)
        title = f"door-unlock-v3, {args.agents} agent(s)"
        save_success_figure(fig, ax, title, args.figure, legend_size=8, legend_loc="lower right")


def save_success_figure(
    fig, ax, title: str, path: Path, legend_size: float | None = None, legend_loc: str = "best"
) -> None:
    """Label a success-vs-env-steps plot the protocol's way and save it to ``path``."""
    ax.set_xlabel("env steps of one agent")
    ax.set_ylabel("eval success (last step)")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size, loc=legend_loc)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
