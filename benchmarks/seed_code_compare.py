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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="run folders of one configuration (one per seed)")
    parser.add_argument("--agents", type=int, default=1)
    parser.add_argument("--experiment", default="linear", help="seed-code experiment to compare with")
    parser.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE)
    parser.add_argument("--label", default="QTransformer (paper protocol)")
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()

    reference = pd.read_csv(args.reference)
    seed_code = reference[(reference["experiment"] == args.experiment) & (reference["agents"] == args.agents)]
    seed_code = seed_code.drop_duplicates("env_step_per_agent").sort_values("env_step_per_agent")
    ours = [pd.read_csv(run / "eval.csv").rename(columns={"success_rate": "success"}) for run in args.runs]

    print(f"success at x = env steps of one agent, {args.agents} agent(s); ours: {len(ours)} seed(s)")
    print("| x | seed code at x | ours at x (mean +- s.d., seeds) | seed code, mean over (x-50k, x] | ours, same |")
    print("| --- | --- | --- | --- | --- |")
    for x in CHECKPOINTS:
        values = pd.Series([at_or_before(run, "step", x) for run in ours]).dropna()
        windows = pd.Series([window_mean(run, "step", x) for run in ours]).dropna()
        reference_value = at_or_before(seed_code, "env_step_per_agent", x)
        reference_window = window_mean(seed_code, "env_step_per_agent", x)
        mine = f"{values.mean():.2f} +- {values.std(ddof=0):.2f} ({len(values)})" if len(values) else "not reached"
        mine_window = f"{windows.mean():.2f} ({len(windows)})" if len(windows) else "not reached"
        print(f"| {x:,} | {reference_value:.2f} | {mine} | {reference_window:.2f} | {mine_window} |")

    if args.figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        label = f"seed code ({args.experiment})"
        ax.plot(seed_code["env_step_per_agent"], seed_code["success"], color="k", label=label)
        for index, (run, frame) in enumerate(zip(args.runs, ours, strict=True)):
            ax.plot(frame["step"], frame["success"], color="C0", alpha=0.7, label=args.label if index == 0 else None)
            ax.annotate(run.name, (frame["step"].iloc[-1], frame["success"].iloc[-1]), fontsize=7, color="C0")
        save_success_figure(fig, ax, f"door-unlock-v3, {args.agents} agent(s)", args.figure)


def save_success_figure(fig, ax, title: str, path: Path, legend_size: float | None = None) -> None:
    """Label a success-vs-env-steps plot the protocol's way and save it to ``path``."""
    ax.set_xlabel("env steps of one agent")
    ax.set_ylabel("eval success (last step)")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
