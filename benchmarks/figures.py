"""Redraw every figure and table of the docs from the committed run data (``benchmarks/results``).

    python benchmarks/figures.py

Writes ``docs/figures/*.png`` and the tables between ``<!-- table: NAME -->`` and ``<!-- /table -->`` markers in
``README.md`` and ``docs/*.md``. Success is the deterministic evaluation's (10 episodes); across seeds every table
gives the IQM and its 95% stratified-bootstrap interval (rliable), with the number of runs in brackets.
``tests/test_docs.py`` checks that the committed tables equal what this script computes.
"""

import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import Patch

from sb3_qtransformer.experiments.report import auc_of_run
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
# the seed code's one-agent run of each task its published logs hold (the paper's env protocol and network)
SEED_CODE_TASKS = {"door-unlock-v3": "linear", "hammer-v3": "mw-hammer 300000-change-after 180000"}


def finished_runs(pattern: str) -> list[Path]:
    """Folders of every finished run (its ``summary.json`` written) matching ``pattern`` under
    ``benchmarks/results``: a run still under way counts once it ends."""
    return [path.parent for path in sorted(RESULTS.glob(f"{pattern}/summary.json"))]


def eval_runs(pattern: str) -> list[pd.DataFrame]:
    """``eval.csv`` of every finished run matching ``pattern``."""
    return [pd.read_csv(run / "eval.csv") for run in finished_runs(pattern)]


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
    seed_code = seed_code_run(SEED_CODE_TASKS["door-unlock-v3"])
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


def run_wall_time(run: pd.DataFrame) -> float:
    """A run's wall time over all its invocations: ``eval.csv``'s clock restarts at 0 where a run resumed."""
    clock = run["wall_time_s"].to_numpy()
    steps = np.diff(clock, prepend=0.0)
    return float(np.where(steps < 0, clock, steps).sum())


def hours_per_run(pattern: str) -> str:
    """Mean wall time of the finished runs matching ``pattern``, in hours (``-`` for none)."""
    runs = eval_runs(pattern)
    return f"{np.mean([run_wall_time(run) for run in runs]) / 3600:.1f}" if runs else "-"


def four_tasks_table() -> str:
    lines = [
        "| task | QTransformer | SAC | SAC (published) | TD-MPC2 (published) | QTransformer - TD-MPC2 | "
        "hours a run, QTransformer / SAC | the paper's seed code (1 run) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task in FOUR_TASKS:
        patterns = {algo: f"four_tasks/runs/algo-{algo}__task-{task}/seed*" for algo in ("qtransformer", "sac")}
        qt, sac = (
            [run for run in eval_runs(pattern) if success_at(run, 200_000) is not None] for pattern in patterns.values()
        )
        published = PUBLISHED[task]
        qt_value, _ = interval_at(qt, 200_000)
        gap = f"{qt_value[0] - published['TD-MPC2']:+.2f}" if qt_value else "-"
        hours = " / ".join(hours_per_run(pattern) for pattern in patterns.values())
        lines.append(
            f"| {task} | {cell(qt, 200_000)} | {cell(sac, 200_000)} | {published['SAC']:.2f} | "
            f"{published['TD-MPC2']:.2f} | {gap} | {hours} | {seed_code_cell(task, 200_000)} |"
        )
    return "\n".join(lines)


def seed_code_cell(task: str, step: int) -> str:
    """The seed code's one-agent success at ``step`` on ``task`` (``-`` where its logs hold no such run)."""
    if task not in SEED_CODE_TASKS:
        return "-"
    value = success_at(seed_code_run(SEED_CODE_TASKS[task]), step)
    return "-" if value is None else f"{value:.1f}"


def plot_seed_code(ax, experiment: str, last_step: int) -> None:
    """The seed code's one-agent curve up to ``last_step``, as a thin black line."""
    run = seed_code_run(experiment)
    run = run[run["step"] <= last_step]
    ax.plot(run["step"], run["success_rate"], color="k", lw=1, label="the paper's seed code (1)")


# hammer at the four-task grid's settings, against one change each (`sb3-qtransformer train ... --out DIR/seedK`)
HAMMER_ARMS = {
    "the defaults": "four_tasks/runs/algo-qtransformer__task-hammer-v3",
    "`--hyperparams eta=0.1`": "hammer_options/eta0.1",
    "`--lr-schedule linear`": "hammer_options/lr-linear",
    "`--hyperparams exploration_final_eps=0.1`": "hammer_options/eps0.1",
    '`--hyperparams "policy_kwargs={n_bins: 32}"`': "hammer_options/bins32",
    "`--hyperparams mc_return_bound=true`": "hammer_options/mc-bound",
    "`--hyperparams reward_scale=0.05`": "hammer_options/reward-scale0.05",
    "`--hyperparams target_update_interval=1`": "hammer_options/target-every1",
}


def hammer_options_table() -> str:
    """Each finished hammer run of each arm: success at 200k, its mean over the evaluations at 150k-200k, and its
    best evaluation."""
    lines = [
        "| arm | seed | success at 200k | mean success, 150k-200k | best evaluation (env steps) | runs in |",
        "|---|---|---|---|---|---|",
    ]
    for arm, folder in HAMMER_ARMS.items():
        for run_dir in finished_runs(f"{folder}/seed*"):
            run = pd.read_csv(run_dir / "eval.csv")
            late = run[run["step"] >= 150_000]["success_rate"].mean()
            best = run.loc[run["success_rate"].idxmax()]
            lines.append(
                f"| {arm} | {run_dir.name.removeprefix('seed')} | {success_at(run, 200_000):.1f} | {late:.2f} | "
                f"{best['success_rate']:.1f} ({int(best['step']):,}) | `{folder}` |"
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
    plot_seed_code(ax, SEED_CODE_TASKS["door-unlock-v3"], 200_000)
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
        for algo, label, color in (("qtransformer", "QTransformer", "C0"), ("sac", "SAC", "C1")):  # one color each
            plot_curves(ax, eval_runs(f"four_tasks/runs/algo-{algo}__task-{task}/seed*"), label, color)
        for (name, value), marker in zip(PUBLISHED[task].items(), ("s", "*"), strict=True):
            ax.plot([200_000], [value], marker, color="gray" if name == "SAC" else "k", label=f"{name} (published)")
        if task in SEED_CODE_TASKS:
            plot_seed_code(ax, SEED_CODE_TASKS[task], 200_000)
        ax.set(title=task, xlabel="env steps", xlim=(0, 210_000), ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("success rate")
    fig.suptitle("--protocol paper-small: mean over seeds, band from the lowest to the highest run", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def noise_table() -> str:
    """door-unlock under a biased reward noise (mu 20, sigma 1), ``--protocol paper-small``: AUC of success per arm."""
    arms = {
        "noise-free, reward centered": "clean-debias-s*",
        "noisy reading (plain)": "mu20-plain-s*",
        "median of 100 readings": "mu20-median-s*",
        "median, then centered (`--debias`)": "mu20-median-debias-s*",
        "mu 100, sigma 10: median, then centered": "mu100-sd10-median-debias-s*",
    }
    lines = ["| arm | AUC of success over 200k (runs) | success at 200k |", "|---|---|---|"]
    for name, pattern in arms.items():
        folders = sorted(RESULTS.glob(f"noise_door_unlock/{pattern}"))
        aucs = [auc_of_run(folder) for folder in folders]
        value = iqm_interval({name: aucs})[name] if aucs else None
        at_end = cell(eval_runs(f"noise_door_unlock/{pattern}"), 200_000)
        lines.append(f"| {name} | {format_interval(value, len(aucs))} | {at_end} |")
    return "\n".join(lines)


# option, what it changes, (file, arm) of its runs, (file, arm) of the defaults it was measured against
TRIED = [
    (
        '`backup="double"`',
        "double Q-learning over the twin heads",
        ("drawer_close_double", "qtransformer"),
        ("drawer_close", "qtransformer"),
    ),
    ('`backup="double"`', "", ("reach_double", "qtransformer"), ("reach_defaults", "qtransformer")),
    (
        "`ez_greedy=2`",
        "each random action held for n ~ zeta(2) steps",
        ("drawer_close_ez2", "qtransformer"),
        ("drawer_close", "qtransformer"),
    ),
    ("`ez_greedy=2`", "", ("reach_ez2", "qtransformer"), ("reach_defaults", "qtransformer")),
    (
        '`act_on="mean"`',
        "argmax over the twin heads' mean (the seed code's)",
        ("drawer_close_act_mean", "qtransformer"),
        ("drawer_close", "qtransformer"),
    ),
    ('`act_on="mean"`', "", ("reach_act_mean", "qtransformer"), ("reach_defaults", "qtransformer")),
    (
        "`per_dim_heads=True`",
        "one output layer per action dimension",
        ("reach_per_dim_heads", "qtransformer-perdim"),
        ("reach_per_dim_heads", "qtransformer"),
    ),
    (
        '`per_dim_heads="residual"`',
        "the shared head plus a per-dimension correction",
        ("reach_per_dim_residual", "qtransformer-residual"),
        ("reach_per_dim_residual", "qtransformer"),
    ),
    (
        '`same_step_target="target"`',
        "within-step maxima from the target network (Q-Transformer's)",
        ("reach_same_step_target", "qtransformer-sst-target"),
        ("reach_same_step_target", "qtransformer-defaults"),
    ),
    (
        "`mc_return_bound=True` (kept)",
        "Q-Transformer's Monte-Carlo lower bound",
        ("reach_mc_bound", "qtransformer-mc"),
        ("reach_mc_bound", "qtransformer-defaults"),
    ),
    (
        "`eta=0.1` (kept)",
        "the conservative term of eq. 7",
        ("drawer_close_eta01", "qtransformer"),
        ("drawer_close", "qtransformer"),
    ),
    ("`eta=0.1` (kept)", "", ("reach_eta01", "qtransformer"), ("reach_defaults", "qtransformer")),
    (
        "`n_q_heads=5` (kept)",
        "an ensemble of 5 heads, their minimum",
        ("door_unlock_200k_heads5", "qtransformer-heads5"),
        ("door_unlock_200k_heads5", "qtransformer-defaults"),
    ),
    (
        "`d_model=128` (kept)",
        "a wider network",
        ("door_unlock_width128", "qtransformer-w128"),
        ("door_unlock_width128", "qtransformer-rs01"),
    ),
    (
        "`batch_size=512`",
        "a larger batch",
        ("door_unlock_batch512", "qtransformer-b512"),
        ("door_unlock_batch512", "qtransformer-defaults"),
    ),
    (
        "`n_steps=1`",
        "one-step returns",
        ("door_unlock_nstep1", "qtransformer-nstep1"),
        ("door_unlock_nstep1", "qtransformer-defaults"),
    ),
    (
        "`n_steps=5`",
        "five-step returns",
        ("door_unlock_nstep5", "qtransformer-nstep5"),
        ("door_unlock_nstep5", "qtransformer-defaults"),
    ),
    (
        "`target_update_interval=1`",
        "the EMA every update",
        ("door_unlock_target_every_step", "qtransformer-tui1"),
        ("door_unlock_target_every_step", "qtransformer-defaults"),
    ),
    (
        "`learning_starts=2000`",
        "the seed code's random start",
        ("drawer_close_ls2000", "qtransformer-learning_starts2000"),
        ("drawer_close_ls2000", "qtransformer-defaults"),
    ),
    (
        "`--lr-schedule linear`",
        "linear LR decay at the defaults",
        ("door_unlock_linear_lr", "qtransformer-linear-lr"),
        ("door_unlock_linear_lr", "qtransformer-defaults"),
    ),
    (
        "Gaussian `action_noise` 0.1",
        "TD3-style noise on the action",
        ("door_unlock_action_noise01", "qtransformer-action_noise01"),
        ("door_unlock_action_noise01", "qtransformer-defaults"),
    ),
    (
        "`exploration_fraction=0.5`",
        "epsilon decayed over half the run",
        ("reach_explo05", "qtransformer-explo05"),
        ("reach_explo05", "qtransformer-defaults"),
    ),
]


def late_success(name: str, arm: str) -> pd.Series:
    """Per seed, the mean success over the last quarter of the budget of one arm of an option experiment."""
    data = pd.read_csv(RESULTS / "options" / f"{name}.csv")
    data = data[data["arm"] == arm]
    return data[data["step"] > 0.75 * data["step"].max()].groupby("seed")["success_rate"].mean()


def tried_table() -> str:
    """The options measured and not made the default: each arm's success over the last quarter of the budget, IQM
    and 95% interval across seeds, beside the defaults it was measured against."""
    lines = ["| option | what it changes | budget | option | defaults | runs (`benchmarks/results/options/`) |"]
    lines.append("|---|---|---|---|---|---|")
    for option, change, (name, arm), (ref_name, ref_arm) in TRIED:
        values, reference = late_success(name, arm), late_success(ref_name, ref_arm)
        scores = iqm_interval({"option": values.to_numpy(), "defaults": reference.to_numpy()})
        budget = int(pd.read_csv(RESULTS / "options" / f"{name}.csv")["step"].max())
        where = f"`{name}`" + ("" if ref_name == name else f", defaults `{ref_name}`")
        lines.append(
            f"| {option} | {change} | {budget:,} steps | {format_interval(scores['option'], len(values))} | "
            f"{format_interval(scores['defaults'], len(reference))} | {where} |"
        )
    return "\n".join(lines)


def options_table() -> str:
    """Every option experiment of ``benchmarks/results/options``: each arm's success over the last quarter of its
    budget (per run the mean over those evaluations), the IQM across seeds (rliable) and the lowest and highest run
    (a bootstrap interval for each of these 250 arms would take minutes; the tables above have them)."""
    from rliable import metrics

    lines = [
        "| experiment | arm | budget | success, last quarter: IQM (lowest, highest run; runs) |",
        "|---|---|---|---|",
    ]
    for path in sorted((RESULTS / "options").glob("*.csv")):
        data = pd.read_csv(path)
        budget = int(data["step"].max())
        late = data[data["step"] > 0.75 * budget].groupby(["arm", "seed"])["success_rate"].mean()
        for arm, values in late.groupby(level="arm"):
            iqm = metrics.aggregate_iqm(values.to_numpy()[:, None])
            spread = f"{iqm:.2f} ({values.min():.2f}, {values.max():.2f}; {len(values)})"
            lines.append(f"| `{path.stem}` | {arm} | {budget:,} | {spread} |")
    return "\n".join(lines)


# Fig. 5 at the cpu budget of zoo_configs/auc_tasks.yml (its noise-free cells are four_tasks' QTransformer runs)
AUC_ARMS = ("noise-free", "sigma10-plain", "sigma10-median", "mu20-plain", "mu20-median", "mu20-median+debias")


def auc_runs(task: str, arm: str) -> list[float]:
    """AUC of success of every finished run of one Fig. 5 cell (``auc_of_run``: over the evaluations' span)."""
    folders = sorted(RESULTS.glob(f"auc_tasks/runs/task-{task}__arm-{arm}/seed*"))
    return [auc_of_run(folder) for folder in folders if (folder / "summary.json").exists()]


def auc_iqm(task: str, arm: str) -> tuple[tuple[float, float, float] | None, int]:
    aucs = auc_runs(task, arm)
    return (iqm_interval({arm: aucs})[arm] if aucs else None), len(aucs)


def fig5_table() -> str:
    """AUC of success per task and arm (IQM and its interval over seeds), and the debiased median at mu 20 as a
    fraction of noise-free."""
    lines = [
        "| task | " + " | ".join(AUC_ARMS) + " | mu20-median+debias / noise-free |",
        "|---|" + "---|" * (len(AUC_ARMS) + 1),
    ]
    for task in FOUR_TASKS:
        values = {arm: auc_iqm(task, arm) for arm in AUC_ARMS}
        (clean, _), (debiased, _) = values["noise-free"], values["mu20-median+debias"]
        ratio = f"{debiased[0] / clean[0]:.2f}" if clean and debiased and clean[0] > 0 else "-"
        cells = " | ".join(format_interval(value, n) for value, n in values.values())
        lines.append(f"| {task} | {cells} | {ratio} |")
    return "\n".join(lines)


def fig5_claims_table() -> str:
    """The paper's claims on the data: the median's AUC minus the plain noisy reward's, per task and noise."""
    lines = [
        "| task | sigma 10: median - plain | mu 20: median - plain | mu 20: median+debias - plain |",
        "|---|---|---|---|",
    ]
    for task in FOUR_TASKS:
        cells = []
        for noise, arm in (("sigma10", "median"), ("mu20", "median"), ("mu20", "median+debias")):
            (robust, n), (plain, m) = auc_iqm(task, f"{noise}-{arm}"), auc_iqm(task, f"{noise}-plain")
            cells.append(f"{robust[0] - plain[0]:+.2f} ({n} vs {m})" if robust and plain else "-")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def fig5_figure(path: Path) -> None:
    fig, ax = plt.subplots(figsize=(11, 3.6))
    width = 0.8 / len(AUC_ARMS)
    for index, arm in enumerate(AUC_ARMS):
        x, heights, errors = [], [], []
        for position, task in enumerate(FOUR_TASKS):
            value, _ = auc_iqm(task, arm)
            if value is not None:
                x.append(position + (index - (len(AUC_ARMS) - 1) / 2) * width)
                heights.append(value[0])
                errors.append((value[0] - value[1], value[2] - value[0]))
        errors_array = np.array(errors).T if errors else None
        ax.bar(x, heights, width, yerr=errors_array, capsize=2, label=arm, color=f"C{index}")
    ax.set_xticks(range(len(FOUR_TASKS)), FOUR_TASKS)
    ax.set_xlim(-0.5, len(FOUR_TASKS) - 0.5)
    title = "Fig. 5 at 200k env steps, --protocol paper-small: IQM over seeds, 95% interval (no bar: not run)"
    ax.set(ylabel="AUC of success", ylim=(0, 1.05), title=title)
    ax.grid(alpha=0.3, axis="y")
    handles = [Patch(color=f"C{index}", label=arm) for index, arm in enumerate(AUC_ARMS)]  # also for arms not run
    ax.legend(handles=handles, fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def provenance_table(study: str) -> str:
    """Where a study's finished runs come from, from each ``config.json``'s ``versions``: per CPU and precision,
    the number of runs and the code commits they ran (``+``: with uncommitted changes in the tree)."""
    groups: dict[tuple[str, str], list[str | None]] = {}
    for run_dir in finished_runs(f"{study}/runs/*/seed*"):
        versions = json.loads((run_dir / "config.json").read_text()).get("versions", {})
        precision = {"true": "bf16", "false": "fp32"}.get(versions.get("cpu_bf16"), "not recorded")
        groups.setdefault((versions.get("cpu", "not recorded"), precision), []).append(versions.get("commit"))
    lines = ["| CPU | precision (`cpu_bf16`) | runs | code commits (`versions.commit`) |", "|---|---|---|---|"]
    for (cpu, precision), commits in sorted(groups.items()):
        named = sorted({commit[:7] + ("+" if commit.endswith("-dirty") else "") for commit in commits if commit})
        unnamed = sum(commit is None for commit in commits)
        listed = ", ".join(named) + (f"{', ' if named else ''}not recorded ({unnamed})" if unnamed else "")
        lines.append(f"| {cpu} | {precision} | {len(commits)} | {listed} |")
    return "\n".join(lines)


TABLES = {
    "headline": headline_table,
    "four_tasks": four_tasks_table,
    "hammer_options": hammer_options_table,
    "noise": noise_table,
    "tried": tried_table,
    "options": options_table,
    "fig5": fig5_table,
    "fig5_claims": fig5_claims_table,
    "four_tasks_provenance": lambda: provenance_table("four_tasks"),
    "fig5_provenance": lambda: provenance_table("auc_tasks"),
}
MARKER = re.compile(r"(<!-- table: (\w+) -->\n)(.*?)(<!-- /table -->)", re.S)


def fill_tables(text: str, tables: dict[str, str]) -> str:
    """``text`` with the lines between each ``<!-- table: NAME -->`` and the next ``<!-- /table -->`` replaced by
    ``tables[NAME]`` (names without a table are left as they are)."""

    def fill(match: re.Match) -> str:
        name = match.group(2)
        return match.group(1) + tables[name] + "\n" + match.group(4) if name in tables else match.group(0)

    return MARKER.sub(fill, text)


def main() -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    main_job_figure(FIGURES / "main_job_door_unlock.png")
    four_tasks_figure(FIGURES / "four_tasks.png")
    fig5_figure(FIGURES / "fig5_auc_tasks.png")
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
