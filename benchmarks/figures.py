"""Redraw every figure and table of the docs from the committed run data (``benchmarks/results``).

    python benchmarks/figures.py

Writes ``docs/figures/*.png`` and the tables between ``<!-- table: NAME -->`` and ``<!-- /table -->`` markers in
``README.md`` and ``docs/*.md``. Success is the deterministic evaluation's (10 episodes); across seeds every table
gives the IQM and its 95% stratified-bootstrap interval (rliable), with the number of runs in brackets.
``tests/test_docs_numbers.py`` checks that the committed tables equal what this script computes.
"""

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sb3_qtransformer.experiments.stats import format_interval, iqm_interval

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
SEED_CODE = ROOT / "benchmarks" / "data" / "seed_code_eval_logs.csv"
FIGURES = ROOT / "docs" / "figures"
FOUR_TASKS = ("hammer-v3", "reach-wall-v3", "door-unlock-v3", "plate-slide-v3")
# TD-MPC2's published MetaWorld result files (action repeat 2: 100k decisions = 200k env steps): success at 100k
PUBLISHED = {
    "door-unlock-v3": {"SAC": 0.50, "TD-MPC2": 0.63},
    "hammer-v3": {"SAC": 0.13, "TD-MPC2": 0.90},
    "reach-wall-v3": {"SAC": 0.10, "TD-MPC2": 0.87},
    "plate-slide-v3": {"SAC": 0.83, "TD-MPC2": 1.00},
}


def eval_runs(pattern: str) -> list[pd.DataFrame]:
    """``eval.csv`` of every run folder matching ``pattern`` under ``benchmarks/results``."""
    return [pd.read_csv(path) for path in sorted(RESULTS.glob(f"{pattern}/eval.csv"))]


def option_runs(name: str, arm: str) -> list[pd.DataFrame]:
    """One arm's runs of an option experiment (``benchmarks/results/options/NAME.csv``), one frame per seed."""
    data = pd.read_csv(RESULTS / "options" / f"{name}.csv")
    return [group for _, group in data[data["arm"] == arm].groupby("seed")]


def seed_code_run(experiment: str, agents: int = 1) -> pd.DataFrame:
    """The seed code's run of ``experiment`` with ``agents`` agents (its log repeats rows), as step / success_rate."""
    logs = pd.read_csv(SEED_CODE)
    rows = logs[(logs["experiment"] == experiment) & (logs["agents"] == agents)].drop_duplicates("env_step_per_agent")
    return rows.rename(columns={"env_step_per_agent": "step", "success": "success_rate"}).sort_values("step")


def success_at(run: pd.DataFrame, step: int) -> float | None:
    """Success of the last evaluation at or before ``step``; ``None`` if the run stopped before it."""
    if run["step"].max() < step:
        return None
    return float(run[run["step"] <= step]["success_rate"].iloc[-1])


def interval_at(runs: list[pd.DataFrame], step: int) -> tuple[tuple[float, float, float] | None, int]:
    values = [value for run in runs if (value := success_at(run, step)) is not None]
    return (iqm_interval({"runs": values})["runs"] if values else None), len(values)


def cell(runs: list[pd.DataFrame], step: int) -> str:
    value, n = interval_at(runs, step)
    return format_interval(value, n)


def headline_table() -> str:
    seed_code = seed_code_run("linear")
    rows = [
        ("door-unlock, `--protocol paper-small`, 1 agent", 200_000,
         eval_runs("four_tasks/runs/algo-qtransformer__task-door-unlock-v3/seed*"),
         option_runs("door_unlock_paper_sac", "sac"), seed_code),
        ("door-unlock, `--protocol paper`, 1 agent", 200_000, eval_runs("paper/door-unlock-n1-s*"),
         option_runs("door_unlock_paper_sac", "sac"), seed_code),
        ("door-unlock, `--protocol paper`, 4 agents", 150_000, eval_runs("paper_n4/door-unlock-n4-s*"), [],
         seed_code_run("linear", agents=4)),
    ]  # fmt: skip
    lines = [
        "| setting | env steps per agent | QTransformer | SAC | the paper's seed code (1 run) |",
        "|---|---|---|---|---|",
    ]
    for name, step, qt, sac, reference in rows:
        seed = success_at(reference, step)
        lines.append(f"| {name} | {step:,} | {cell(qt, step)} | {cell(sac, step)} | {'-' if seed is None else seed} |")
    return "\n".join(lines)


def four_tasks_table() -> str:
    lines = ["| task | QTransformer | SAC | SAC (published) | TD-MPC2 (published) |", "|---|---|---|---|---|"]
    for task in FOUR_TASKS:
        qt, sac = (eval_runs(f"four_tasks/runs/algo-{algo}__task-{task}/seed*") for algo in ("qtransformer", "sac"))
        qt = [run for run in qt if success_at(run, 200_000) is not None]
        sac = [run for run in sac if success_at(run, 200_000) is not None]
        published = PUBLISHED[task]
        lines.append(
            f"| {task} | {cell(qt, 200_000)} | {cell(sac, 200_000)} | {published['SAC']:.2f} | "
            f"{published['TD-MPC2']:.2f} |"
        )
    return "\n".join(lines)


def plot_curves(ax, runs: list[pd.DataFrame], label: str, color: str | None = None) -> None:
    """Mean success over runs, with the band between the lowest and the highest run."""
    if not runs:
        return
    steps = sorted(set.intersection(*(set(run["step"]) for run in runs)))
    table = np.array([run.set_index("step").loc[steps, "success_rate"].to_numpy() for run in runs])
    (line,) = ax.plot(steps, table.mean(axis=0), label=f"{label} ({len(runs)})", color=color)
    ax.fill_between(steps, table.min(axis=0), table.max(axis=0), alpha=0.2, color=line.get_color())


def main_job_figure(path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 3.6))
    plot_curves(ax, eval_runs("four_tasks/runs/algo-qtransformer__task-door-unlock-v3/seed*"), "QTransformer")
    plot_curves(ax, option_runs("door_unlock_paper_sac", "sac"), "SAC")
    seed_code = seed_code_run("linear")
    seed_code = seed_code[seed_code["step"] <= 200_000]
    ax.plot(seed_code["step"], seed_code["success_rate"], color="k", lw=1, label="the paper's seed code (1)")
    ax.set(
        xlabel="env steps", ylabel="success rate", ylim=(-0.03, 1.03), title="door-unlock-v3, --protocol paper-small"
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def four_tasks_figure(path: Path) -> None:
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4), sharey=True)
    for ax, task in zip(axes, FOUR_TASKS, strict=True):
        for algo, label in (("qtransformer", "QTransformer"), ("sac", "SAC")):
            plot_curves(ax, eval_runs(f"four_tasks/runs/algo-{algo}__task-{task}/seed*"), label)
        for (name, value), marker in zip(PUBLISHED[task].items(), ("s", "*"), strict=True):
            ax.plot([200_000], [value], marker, color="gray" if name == "SAC" else "k", label=f"{name} (published)")
        ax.set(title=task, xlabel="env steps", ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    axes[0].legend(fontsize=7)
    fig.suptitle("--protocol paper-small: mean over seeds, band from the lowest to the highest run", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


TABLES = {"headline": headline_table, "four_tasks": four_tasks_table}
MARKER = re.compile(r"(<!-- table: (\w+) -->\n)(.*?)(\n<!-- /table -->)", re.S)


def fill_tables(text: str, tables: dict[str, str]) -> str:
    """``text`` with each ``<!-- table: NAME -->`` block replaced by ``tables[NAME]``."""
    return MARKER.sub(
        lambda m: m.group(1) + tables[m.group(2)] + m.group(4) if m.group(2) in tables else m.group(0), text
    )


def main() -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    main_job_figure(FIGURES / "main_job_door_unlock.png")
    four_tasks_figure(FIGURES / "four_tasks.png")
    tables = {name: make() for name, make in TABLES.items()}
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = page.read_text()
        filled = fill_tables(text, tables)
        if filled != text:
            page.write_text(filled)
            print(f"updated {page.relative_to(ROOT)}")
    for name, table in tables.items():
        print(f"\n{name}:\n{table}")


if __name__ == "__main__":
    main()
