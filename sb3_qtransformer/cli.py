"""``sb3-qtransformer``: the command line.

sb3-qtransformer train --task door-unlock-v3 --agents 4 --lr-schedule linear --noise-std 1 --robust
"""

import argparse
import sys
from pathlib import Path

import yaml

from sb3_qtransformer.extras import missing_extra_message
from sb3_qtransformer.protocols import PROTOCOLS
from sb3_qtransformer.schedules import SCHEDULES


def parse_hyperparams(pairs: list[str]) -> dict:
    """``["batch_size=128", "policy_kwargs={d_model: 32}"]`` -> dict, values read as YAML."""
    params = {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"--hyperparams expects key=value, got {pair!r}")
        key, value = pair.split("=", 1)
        params[key.strip()] = yaml.safe_load(value)
    return params


def add_train_parser(sub) -> None:
    p = sub.add_parser("train", help="train QTransformer on a MetaWorld task (DQT with --agents > 1)")
    p.add_argument("--task", default="door-unlock-v3", help="MetaWorld v3 task (default: door-unlock-v3)")
    p.add_argument("--agents", type=int, default=1, help="parallel agents (DQT), one process or Ray actor each")
    p.add_argument(
        "--backend",
        choices=("subproc", "ray"),  # sb3_qtransformer.agents.BACKENDS (not imported here: the CLI starts fast)
        default="subproc",
        help="subproc: agents in SubprocVecEnv workers on this machine; ray: agents as Ray actors",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="with --backend ray: a running cluster ('auto', or host:port); default: start a local Ray",
    )
    p.add_argument(
        "--async",
        dest="asynchronous",
        action="store_true",
        help="with --backend ray: agents play on their own while the learner trains (Ape-X style)",
    )
    p.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default="default",
        help="default: MetaWorld's 500-step episodes and QTransformer's defaults; paper: the paper's own setup "
        "(200-step episodes, action repeat 2, last-step success, batch 512 x agents, budgets per agent, its "
        "network); paper-small: the same with the small default network and batch 256 x agents; repeat2: "
        "MetaWorld's 500-step episodes, each action held 2 raw steps, 2 updates per decision, budgets per agent",
    )
    p.add_argument("--lr-schedule", choices=SCHEDULES, default=None, help="LR schedule of section 4.2")
    p.add_argument(
        "--schedule-timesteps",
        type=int,
        default=None,
        help="the T the LR schedule is laid out for, counted like --timesteps (default: --timesteps); "
        "larger runs only its start, e.g. 100000 of a 300000 schedule",
    )
    p.add_argument("--noise-mean", type=float, default=0.0, help="mean of the reward noise (mu)")
    p.add_argument("--noise-std", type=float, default=0.0, help="standard deviation of the reward noise (sigma)")
    p.add_argument("--robust", action="store_true", help="median of 100 noisy readings (eq. 14-15)")
    p.add_argument(
        "--debias", action="store_true", help="subtract the running average reward (reward centering), after the noise"
    )
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="budget: env steps of all agents together (default protocol, default 20000) "
        "or raw env steps of one agent (the other protocols, default 200000)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="run folder (default: runs/<task>-n<agents>-s<seed>)")
    p.add_argument(
        "--eval-freq",
        type=int,
        default=None,
        help="evaluate every this many steps, counted as --timesteps (default 5000; other protocols 10000)",
    )
    p.add_argument("--eval-episodes", type=int, default=10, help="deterministic episodes per evaluation")
    p.add_argument("--device", default="auto")
    p.add_argument(
        "--threads", type=int, default=None, help="torch CPU threads (default: torch's; 1 per run when running several)"
    )
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="QTransformer kwargs")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if the folder holds a run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def cmd_train(args: argparse.Namespace) -> int:
    import torch as th

    from sb3_qtransformer.training import RunConfig, summary_line, train_run

    if args.threads is not None:
        th.set_num_threads(args.threads)

    try:
        config = RunConfig(
            task=args.task,
            protocol=args.protocol,
            agents=args.agents,
            backend=args.backend,
            asynchronous=args.asynchronous,
            lr_schedule=args.lr_schedule,
            schedule_timesteps=args.schedule_timesteps,
            noise_mean=args.noise_mean,
            noise_std=args.noise_std,
            robust=args.robust,
            debias=args.debias,
            timesteps=args.timesteps,
            seed=args.seed,
            eval_freq=args.eval_freq,
            eval_episodes=args.eval_episodes,
            device=args.device,
            hyperparams=parse_hyperparams(args.hyperparams),
        )
    except (ValueError, ImportError) as error:
        print(f"sb3-qtransformer train: {error}", file=sys.stderr)
        return 2
    protocol = "" if config.protocol == "default" else f"-{config.protocol}"
    out = args.out or Path("runs") / f"{config.task}{protocol}-n{config.agents}-s{config.seed}"
    try:
        summary = train_run(
            config,
            out,
            progress_bar=not args.no_progress,
            resume=not args.no_resume,
            verbose=1,
            ray_address=args.ray_address,
        )
    except (ValueError, ImportError, ConnectionError) as error:  # ConnectionError: no Ray cluster there
        print(f"sb3-qtransformer train: {error}", file=sys.stderr)
        return 2
    print(summary_line(summary, out))
    return 0


def add_evaluate_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="success rate and mean reward of a saved model (train, zoo or .zip)")
    p.add_argument("path", type=Path, help="model .zip, a `train` run folder or an rl-zoo3 run folder")
    p.add_argument("--env", default=None, help="env id or MetaWorld task (read from the zoo folder if omitted)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stochastic", action="store_true", help="epsilon-greedy instead of greedy actions")
    p.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default=None,
        help="the env's protocol (episode length, action repeat, success rule); default: the `train` run's own, "
        "else default",
    )


def cmd_evaluate(args: argparse.Namespace) -> int:
    import json

    from sb3_qtransformer.evaluation import evaluate_model

    path, env, protocol = args.path, args.env, args.protocol
    config_file = path / "config.json" if path.is_dir() else path.parent / "config.json"
    if config_file.exists():  # a `sb3-qtransformer train` run folder, or its model.zip
        config = json.loads(config_file.read_text())["config"]
        env = env or config["task"]
        protocol = protocol or config.get("protocol", "default")
        path = path / "model.zip" if path.is_dir() else path
    protocol = protocol or "default"
    env_kwargs = PROTOCOLS[protocol].env_kwargs() if protocol != "default" else None
    try:
        greedy = not args.stochastic
        result = evaluate_model(path, env, args.episodes, args.seed, deterministic=greedy, env_kwargs=env_kwargs)
    except (FileNotFoundError, ValueError) as error:
        print(f"sb3-qtransformer evaluate: {error}", file=sys.stderr)
        return 2
    label = f" ({protocol} protocol)" if env_kwargs else ""
    print(
        f"{result['env']}{label}: success rate {result['success_rate']:.2f} over {result['episodes']} episodes, "
        f"mean reward {result['mean_reward']:.1f} +- {result['std_reward']:.1f} ({result['model']})"
    )
    return 0


def add_study_parser(sub) -> None:
    study = sub.add_parser("study", help="the paper's studies: run a config's grid, then report")
    actions = study.add_subparsers(dest="action", required=True)
    run = actions.add_parser("run", help="run every cell and seed of a study config (resumable)")
    run.add_argument("config", type=Path, help="study config, e.g. zoo_configs/noise_fixed_mean.yml")
    run.add_argument(
        "--budget",
        default="smoke",
        help="one of the config's budgets, e.g. smoke (CI-sized), cpu, paper (default: smoke)",
    )
    run.add_argument("--out", type=Path, default=None, help="results folder (default: studies/<name>-<budget>)")
    run.add_argument("--workers", type=int, default=1, help="local worker processes")
    run.add_argument("--storage", default=None, help="Optuna storage shared by workers on many machines")
    run.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="AXIS=V1,V2",
        help="run only these values of a grid axis (repeatable), e.g. --only algo=qtransformer --only task=hammer-v3",
    )
    report = actions.add_parser("report", help="figures (PNG) and AUC table (CSV, Markdown) of a results folder")
    report.add_argument("out", type=Path)


def cmd_study(args: argparse.Namespace) -> int:
    from sb3_qtransformer.experiments import load_study, report, run_study

    try:
        if args.action == "report":
            written = report(args.out)
            print("\n".join(f"wrote {path}" for path in written.values()))
            print(written["auc_md"].read_text())
            return 0
        out = args.out or Path("studies") / f"{load_study(args.config).name}-{args.budget}"
        only = {}
        for item in args.only:
            axis, sep, values = item.partition("=")
            if not sep:
                raise ValueError(f"--only {item!r}: write AXIS=VALUE[,VALUE...], e.g. task=hammer-v3")
            only[axis] = values.split(",")
        result = run_study(args.config, args.budget, out, workers=args.workers, storage=args.storage, only=only)
    except (FileNotFoundError, ValueError) as error:
        print(f"sb3-qtransformer study {args.action}: {error}", file=sys.stderr)
        return 2
    print(
        f"{len(result['done'])} runs done ({len(result['ran'])} now), {len(result['failed'])} failed, "
        f"{len(result['pending'])} pending, in {out}"
    )
    return 1 if result["failed"] else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-qtransformer", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    add_train_parser(sub)
    add_evaluate_parser(sub)
    add_study_parser(sub)
    return parser


COMMANDS = {"train": cmd_train, "evaluate": cmd_evaluate, "study": cmd_study}


def _with_extras(program: str, run) -> int:
    """``run()``, or exit 2 with the extra to install where an optional dependency is missing."""
    try:
        return run()
    except ModuleNotFoundError as error:
        message = missing_extra_message(error)
        if message is None:
            raise
        print(f"{program}: {message}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return _with_extras(f"sb3-qtransformer {args.command}", lambda: COMMANDS[args.command](args))


def zoo_main() -> int:
    """``sb3-qtransformer-zoo``: rl-zoo3's ``train`` with QTransformer registered (the ``zoo`` extra)."""

    def run() -> int:
        from sb3_qtransformer.zoo import main as zoo

        zoo()
        return 0

    return _with_extras("sb3-qtransformer-zoo", run)


if __name__ == "__main__":
    sys.exit(main())
