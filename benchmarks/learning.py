"""Learning benchmark: deterministic eval success rate over training steps, QTransformer vs SAC.

Same env, batch size, update ratio (1 gradient step per env step) and eval protocol for both;
each algorithm otherwise keeps its defaults. Prints one line per evaluation and a summary table,
and writes every evaluation to ``--out`` (CSV: algo, seed, step, mean_reward, success_rate, ...), with the package
versions and the CPU in ``versions.json`` there (the same seed gives another run on another machine).

With ``--protocol paper`` (or ``paper-small``) both run on that protocol's env (200-step episodes,
action repeat 2, last-step success), ``--steps`` and ``--eval-freq`` count raw env steps as the
protocol's x-axis does, QTransformer takes the protocol's hyperparameters and SAC keeps its defaults
(batch 256, one update per decision; it sees the reward summed over the repeat, unscaled).

``--normalize-obs`` runs every algorithm on SB3's ``VecNormalize`` of the observations (running mean and s.d.,
rewards untouched); ``--obs-sd-floor F`` does so with ``VecNormalize(epsilon=F**2)``, so no dimension is divided by
less than F (near-constant dimensions stay near 0 instead of being blown up); ``--save-models`` keeps each final
model (``ALGO_seedS.zip``, to load and inspect).

    python benchmarks/learning.py --task door-unlock-v3 --steps 50000 --seeds 0 1 2
    python benchmarks/learning.py --protocol paper --algos sac --steps 200000 --eval-freq 10000 --seeds 0 1 2
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import pandas as pd
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecNormalize

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.evaluation import EvalCSVCallback
from sb3_qtransformer.protocols import PROTOCOLS, Protocol, get_protocol
from sb3_qtransformer.schedules import SCHEDULES, LRScheduleCallback
from sb3_qtransformer.training import package_versions

ALGOS = {"qtransformer": QTransformer, "sac": SAC}


def run(
    algo: str,
    task: str,
    steps: int,
    seed: int,
    eval_freq: int,
    eval_episodes: int,
    out_dir: Path,
    protocol: Protocol,
    qt_kwargs: dict,
    lr_schedule: str | None = None,
    normalize_obs: bool = False,
    save_model: bool = False,
    obs_sd_floor: float | None = None,
) -> None:
    env = make_agents(task, 1, seed=seed, env_kwargs=protocol.env_kwargs())
    eval_env = make_agents(task, 1, seed=10_000 + seed, env_kwargs=protocol.env_kwargs())
    if normalize_obs:  # running mean and s.d. of the observations; EvalCallback copies them to the eval env
        normalize = {"norm_obs": True, "norm_reward": False}
        if obs_sd_floor is not None:  # (obs - mean) / sqrt(var + epsilon)
            normalize["epsilon"] = obs_sd_floor**2
        env = VecNormalize(env, **normalize)
        eval_env = VecNormalize(eval_env, training=False, **normalize)
    csv_path = out_dir / f"{algo}_seed{seed}.csv"
    csv_path.unlink(missing_ok=True)
    callback = EvalCSVCallback(
        eval_env,
        csv_path,
        eval_freq=protocol.sb3_timesteps(eval_freq, 1),
        n_eval_episodes=eval_episodes,
        x_per_timestep=protocol.x_per_timestep(1),
        log_path=None,
    )
    kwargs = {"batch_size": 256, "train_freq": 1, "gradient_steps": 1}
    if algo == "qtransformer":
        kwargs = {**protocol.algo_kwargs(1), **qt_kwargs}  # its defaults are the values above
    model = ALGOS[algo]("MlpPolicy", env, seed=seed, **kwargs)
    start = time.perf_counter()
    callbacks = [callback] if lr_schedule is None else [callback, LRScheduleCallback(lr_schedule)]
    model.learn(protocol.sb3_timesteps(steps, 1), callback=callbacks)
    print(f"{algo} seed {seed}: {steps} steps in {time.perf_counter() - start:.0f}s", flush=True)
    if save_model:
        model.save(out_dir / f"{algo}_seed{seed}.zip")
        if normalize_obs:
            env.save(str(out_dir / f"{algo}_seed{seed}_vecnormalize.pkl"))


def summarize(out_dir: Path, task: str, figure: Path | None) -> pd.DataFrame:
    """Table of mean success rate per step and algorithm over the CSVs in ``out_dir``; optional plot."""
    frames = []
    for csv_path in sorted(out_dir.glob("*_seed*.csv")):
        algo, seed = csv_path.stem.rsplit("_seed", 1)
        frames.append(pd.read_csv(csv_path).assign(algo=algo, seed=int(seed)))
    results = pd.concat(frames)
    seeds = sorted(int(seed) for seed in results["seed"].unique())
    table = results.pivot_table(index="step", columns="algo", values=["success_rate", "mean_reward"], aggfunc="mean")
    print(f"\nmean deterministic evaluation on {task} over seeds {seeds}:")
    print(table.to_string(float_format=lambda x: f"{x:.2f}"))
    spread = results.groupby(["algo", "step"])["success_rate"].agg(["mean", "std", "count"]).reset_index()
    for algo, group in spread.groupby("algo"):
        last = group.iloc[-1]
        step, n = int(last["step"]), int(last["count"])
        print(f"{algo}: success at step {step}: {last['mean']:.2f} +- {last['std']:.2f} (s.d. over {n} seeds)")
    for algo, group in results.groupby("algo"):  # less noisy than one evaluation of 10 episodes
        start = 0.75 * group["step"].max()
        late = group[group["step"] > start].groupby("seed")["success_rate"].mean()
        print(
            f"{algo}: mean success over the evaluations after step {start:.0f}: {late.mean():.2f} +- {late.std():.2f} "
            f"(s.d. over {len(late)} seeds; per seed {', '.join(f'{v:.2f}' for v in late)})"
        )
    if figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        for ax, metric in zip(axes, ["success_rate", "mean_reward"], strict=True):
            for algo, group in results.groupby("algo"):
                stats = group.groupby("step")[metric].agg(["mean", "std", "count"]).reset_index()
                sem = (stats["std"] / stats["count"] ** 0.5).fillna(0)
                ax.plot(stats["step"], stats["mean"], label=f"{algo} ({group['seed'].nunique()} seeds)")
                ax.fill_between(stats["step"], stats["mean"] - sem, stats["mean"] + sem, alpha=0.2)
            ax.set_xlabel("env step")
            ax.set_ylabel(metric.replace("_", " "))
            ax.grid(alpha=0.3)
        axes[0].set_ylim(-0.03, 1.03)
        axes[0].legend()
        fig.suptitle(f"{task}: deterministic evaluation, mean and s.e. over seeds")
        fig.tight_layout()
        figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(figure, dpi=110)
        print(f"wrote {figure}")
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="door-unlock-v3")
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    parser.add_argument("--protocol", default="default", choices=list(PROTOCOLS))
    parser.add_argument(
        "--action-repeat",
        type=int,
        default=None,
        help="raw env steps per decision on the protocol's episodes (reward summed); --steps still counts raw steps",
    )
    parser.add_argument("--qt-kwargs", type=json.loads, default={}, help="QTransformer kwargs on top, as JSON")
    parser.add_argument(
        "--lr-schedule", choices=SCHEDULES, default=None, help="LR schedule of section 4.2 for every algorithm run"
    )
    parser.add_argument(
        "--normalize-obs", action="store_true", help="SB3's VecNormalize on the observations (not rewards), every algo"
    )
    parser.add_argument(
        "--obs-sd-floor", type=float, default=None, help="--normalize-obs with VecNormalize(epsilon=FLOOR**2)"
    )
    parser.add_argument("--save-models", action="store_true", help="save each final model as ALGO_seedS.zip in --out")
    parser.add_argument("--eval-freq", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/learning"))
    parser.add_argument("--figure", type=Path, default=None, help="PNG of the curves (default: curves.png in --out)")
    parser.add_argument("--summarize-only", action="store_true", help="only tabulate and plot the CSVs in --out")
    args = parser.parse_args()
    if args.obs_sd_floor is not None:
        if args.obs_sd_floor <= 0:
            parser.error(f"--obs-sd-floor must be > 0, got {args.obs_sd_floor}")
        args.normalize_obs = True
    if args.summarize_only:
        summarize(args.out, args.task, args.figure or args.out / "curves.png")
        return
    th.set_num_threads(args.threads)
    protocol = get_protocol(args.protocol)
    if args.action_repeat is not None:
        protocol = dataclasses.replace(protocol, action_repeat=args.action_repeat, per_agent_budget=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "versions.json").write_text(json.dumps(package_versions(), indent=2))  # runs differ across machines
    evaluation = (args.eval_freq, args.eval_episodes, args.out, protocol, args.qt_kwargs, args.lr_schedule)
    for seed in args.seeds:
        for algo in args.algos:
            run(algo, args.task, args.steps, seed, *evaluation, args.normalize_obs, args.save_models, args.obs_sd_floor)
    summarize(args.out, args.task, args.figure or args.out / "curves.png")


if __name__ == "__main__":
    main()
