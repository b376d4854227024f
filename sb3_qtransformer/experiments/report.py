"""Figures in the paper's layout and the AUC table, from a study's result files.

AUC of a run: the area under its success rate vs env step (trapezoid rule over the evaluations),
divided by the steps it spans, so it lies in [0, 1]. Figures show the mean over seeds with a band
of one standard error.
"""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

METRICS = {"mean_reward": "reward", "success_rate": "success rate"}


def auc(steps, success) -> float:
    """Area under success rate vs step, divided by the span of steps (one evaluation: its value)."""
    steps, success = np.asarray(steps, dtype=float), np.asarray(success, dtype=float)
    order = np.argsort(steps)
    steps, success = steps[order], success[order]
    if len(steps) == 0:
        return float("nan")
    if len(steps) == 1 or steps[-1] == steps[0]:
        return float(success.mean())
    return float(np.trapezoid(success, steps) / (steps[-1] - steps[0]))


def auc_of_run(run_dir: str | Path) -> float:
    frame = pd.read_csv(Path(run_dir) / "eval.csv")
    return auc(frame["step"], frame["success_rate"])


def study_record(out: str | Path) -> dict:
    path = Path(out) / "study.yml"
    if not path.exists():
        raise FileNotFoundError(f"{out} holds no study.yml: is it the --out folder of `sb3-qtransformer study run`?")
    return yaml.safe_load(path.read_text())


def load_results(out: str | Path) -> pd.DataFrame:
    """Every evaluation of every finished or partial run: grid values, seed, step, reward, success."""
    out = Path(out)
    grid = study_record(out)["study"]["grid"]
    frames = []
    for csv_path in sorted(out.glob("runs/*/seed*/eval.csv")):
        run_config = json.loads((csv_path.parent / "config.json").read_text())["config"]
        frame = pd.read_csv(csv_path)
        key_parts = csv_path.parent.parent.name.split("__")  # the cell's key: axis-value__axis-value
        for axis, values in grid.items():
            if isinstance(values, dict):  # named variants: the name is in the run's folder
                frame[axis] = next((label for label in values if f"{axis}-{label}" in key_parts), None)
            else:
                frame[axis] = run_config[axis]
        frame["seed"] = run_config["seed"]
        frame["run_id"] = str(csv_path.parent.relative_to(out / "runs"))
        frames.append(frame)
    if not frames:
        raise FileNotFoundError(f"no results under {out}/runs")
    return pd.concat(frames, ignore_index=True)


def sem(values: pd.Series) -> float:
    return float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0


def auc_table(results: pd.DataFrame, axes: list[str]) -> pd.DataFrame:
    per_run = results.groupby([*axes, "seed"]).apply(
        lambda run: auc(run["step"], run["success_rate"]), include_groups=False
    )
    per_run = per_run.rename("auc").reset_index()
    table = per_run.groupby(axes)["auc"].agg(auc_mean="mean", auc_sem=sem, seeds="count").reset_index()
    return table


def _curves_figure(results: pd.DataFrame, panels: str | None, lines: str | None, title: str):
    import matplotlib.pyplot as plt

    panel_values = sorted(results[panels].unique(), key=str) if panels else [None]
    fig, axes = plt.subplots(2, len(panel_values), figsize=(4.2 * len(panel_values), 6.4), squeeze=False)
    for column, panel in enumerate(panel_values):
        subset = results if panel is None else results[results[panels] == panel]
        for row, (metric, label) in enumerate(METRICS.items()):
            ax = axes[row][column]
            for line, group in subset.groupby(lines, sort=True) if lines else [(None, subset)]:
                stats = group.groupby("step")[metric].agg(["mean", sem]).reset_index()
                ax.plot(stats["step"], stats["mean"], label=f"{lines}={line}" if lines else None)
                ax.fill_between(stats["step"], stats["mean"] - stats["sem"], stats["mean"] + stats["sem"], alpha=0.2)
            ax.set_xlabel("env step")
            ax.set_ylabel(label)
            if metric == "success_rate":
                ax.set_ylim(-0.03, 1.03)
            if row == 0 and panel is not None:
                ax.set_title(f"{panels}={panel}")
            ax.grid(alpha=0.3)
        axes[0][column].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _auc_figure(table: pd.DataFrame, panels: str | None, groups: str, bars: str, title: str):
    import matplotlib.pyplot as plt

    panel_values = sorted(table[panels].unique(), key=str) if panels else [None]
    fig, axes = plt.subplots(1, len(panel_values), figsize=(5 * len(panel_values), 3.8), squeeze=False)
    for ax, panel in zip(axes[0], panel_values, strict=True):
        subset = table if panel is None else table[table[panels] == panel]
        group_values = sorted(subset[groups].unique(), key=str)
        bar_values = sorted(subset[bars].unique(), key=str)
        width = 0.8 / len(bar_values)
        for i, bar in enumerate(bar_values):
            rows = subset[subset[bars] == bar].set_index(groups).reindex(group_values)
            x = np.arange(len(group_values)) + i * width
            ax.bar(x, rows["auc_mean"], width, yerr=rows["auc_sem"], capsize=3, label=f"{bars}={bar}")
        ax.set_xticks(np.arange(len(group_values)) + width * (len(bar_values) - 1) / 2)
        ax.set_xticklabels(group_values, rotation=15, fontsize=8)
        ax.set_ylabel("AUC of success")
        ax.set_ylim(0, 1)
        ax.set_title(f"{panels}={panel}" if panel is not None else "")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def report(out: str | Path) -> dict[str, Path]:
    """Draw the study's figures (PNG) and write its AUC table (CSV, Markdown) into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    record = study_record(out)
    study, figure = record["study"], record["study"].get("figure", {})
    axes = list(study["grid"])
    results = load_results(out)
    table = auc_table(results, axes)
    title = f"{study.get('name', out.name)} ({record['budget']} budget)"
    written = {"auc_csv": out / "auc.csv", "auc_md": out / "auc.md", "curves": out / "curves.png"}
    table.to_csv(written["auc_csv"], index=False)
    markdown = table.assign(auc=[f"{m:.3f} ± {s:.3f}" for m, s in zip(table.auc_mean, table.auc_sem, strict=True)])
    written["auc_md"].write_text(markdown[[*axes, "auc", "seeds"]].to_markdown(index=False) + "\n")

    panels = figure.get("panels")
    lines = figure.get("lines", axes[-1])
    fig = _curves_figure(results, panels, lines, title)
    fig.savefig(written["curves"], dpi=110)
    if figure.get("kind") == "auc":
        groups, bars = figure.get("groups", axes[0]), figure.get("bars", axes[-1])
        auc_panels = figure.get("auc_panels")
        fig = _auc_figure(table, auc_panels, groups, bars, f"AUC of success, {title}")
        written["auc_png"] = out / "auc.png"
        fig.savefig(written["auc_png"], dpi=110)
    import matplotlib.pyplot as plt

    plt.close("all")
    return written
