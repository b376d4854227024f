"""One training run of the paper's setup: n agents on a MetaWorld task, an LR schedule, reward noise,
periodic deterministic evaluation, checkpoints to resume from, and plain result files.

Files written to the run folder:

- ``config.json``: the resolved configuration, package versions, CPU and source commit
- ``eval.csv``: step (the protocol's x-axis), mean_reward, std_reward, success_rate, wall_time_s,
  timesteps (SB3's count); clean reward, no noise
- ``model.zip``: the latest checkpoint (saved after every evaluation and at the end)
- ``replay.npz``: the replay buffer's filled rows, saved with the checkpoint, so a resumed run learns
  from the data it had
- ``centering.json``: with ``debias``, each agent's running reward mean, saved with the checkpoint
- ``summary.json``: final success rate and reward, steps, and for this invocation (a resumed run counts from
  ``resumed_from_step``) its wall time and x-axis steps per second
"""

import csv
import dataclasses
import json
import platform
import subprocess
import time
import warnings
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_qtransformer.agents import check_backend, make_agents
from sb3_qtransformer.arguments import check_algorithm_kwargs
from sb3_qtransformer.envs import check_task
from sb3_qtransformer.evaluation import CSV_FIELDS, EvalCSVCallback
from sb3_qtransformer.protocols import get_protocol
from sb3_qtransformer.qtransformer import QTransformer
from sb3_qtransformer.qtransformer.buffers import load_replay, save_replay
from sb3_qtransformer.qtransformer.precision import bf16_supported
from sb3_qtransformer.schedules import LRScheduleCallback, check_schedule_name

REPLAY_FILE = "replay.npz"
ALGOS = ("qtransformer", "sac")
SAC_KWARGS = {"batch_size": 256, "train_freq": 1, "gradient_steps": 1}  # the baseline's; the rest SAC's defaults
STEP_UNITS = {False: "steps", True: "env steps per agent"}
PACKAGES = ("sb3-qtransformer", "stable-baselines3", "torch", "gymnasium", "metaworld", "mujoco", "numpy")


@dataclass
class RunConfig:
    """What one run trains. ``hyperparams`` are ``QTransformer`` keyword arguments, applied on top of
    the protocol's (``sb3_qtransformer.protocols``). ``timesteps``, ``eval_freq`` and ``schedule_timesteps``
    count the protocol's way: SB3 timesteps of all agents for ``default``, raw env steps of one agent for
    the others. ``schedule_timesteps`` (default: ``timesteps``) is the T that ``lr_schedule`` is laid out for;
    a larger one runs the start of a longer run's schedule. ``algo="sac"`` trains SB3's SAC on the same envs,
    evaluation and files instead (the baseline; batch 256, one update per decision, its other defaults; it sees
    the env's reward, unscaled), with ``hyperparams`` as SAC keyword arguments."""

    task: str = "door-unlock-v3"
    algo: str = "qtransformer"
    protocol: str = "default"
    agents: int = 1
    backend: str = "subproc"
    asynchronous: bool = False
    lr_schedule: str | None = None
    schedule_timesteps: int | None = None
    noise_mean: float = 0.0
    noise_std: float = 0.0
    robust: bool = False
    n_samples: int = 100
    debias: bool = False
    timesteps: int | None = None  # None: the protocol's default budget
    seed: int = 0
    eval_freq: int | None = None  # None: the protocol's
    eval_episodes: int = 10
    device: str = "auto"
    hyperparams: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.task = check_task(self.task)
        if self.algo not in ALGOS:
            raise ValueError(f"Unknown algo {self.algo!r}; choose one of {tuple(ALGOS)}")
        if self.algo != "qtransformer" and (self.asynchronous or self.lr_schedule is not None):
            raise ValueError(f"algo={self.algo!r} runs without asynchronous agents and LR schedules")
        protocol = get_protocol(self.protocol)
        self.timesteps = protocol.timesteps if self.timesteps is None else self.timesteps
        self.eval_freq = protocol.eval_freq if self.eval_freq is None else self.eval_freq
        check_backend(self.backend)
        if self.asynchronous and self.backend != "ray":
            raise ValueError("asynchronous agents need backend='ray' (--backend ray --async)")
        if self.lr_schedule is not None:
            check_schedule_name(self.lr_schedule)
        if self.schedule_timesteps is not None and (
            int(self.schedule_timesteps) != self.schedule_timesteps or self.schedule_timesteps < self.timesteps
        ):
            raise ValueError(
                f"schedule_timesteps must be an integer >= timesteps ({self.timesteps}), got {self.schedule_timesteps}"
            )
        check_algorithm_kwargs(SAC if self.algo == "sac" else QTransformer, self.hyperparams)
        for name in ("agents", "timesteps", "eval_freq", "eval_episodes", "n_samples"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value}")
        if self.noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {self.noise_std}")


def cpu_model() -> str:
    """The host CPU's model name (Linux ``/proc/cpuinfo``), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def source_commit() -> str | None:
    """The git commit of this package's source (``-dirty`` with uncommitted changes), if it runs from a checkout."""
    source = Path(__file__).resolve().parent
    if "site-packages" in source.parts:  # an installed copy: a repository around it is not its source
        return None
    try:
        head, changes = [
            subprocess.run(["git", *command], cwd=source, capture_output=True, text=True, timeout=10)
            for command in (["rev-parse", "--short=12", "HEAD"], ["status", "--porcelain", "--untracked-files=no"])
        ]
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0 or not head.stdout.strip():
        return None
    return head.stdout.strip() + ("-dirty" if changes.stdout.strip() else "")


def package_versions() -> dict[str, str]:
    """Python's and :data:`PACKAGES`' versions, the CPU, whether it runs bf16 fast (then ``precision="auto"`` trains
    the default network in bf16) and the source commit (when run from a git checkout): what a run's numbers may
    depend on across machines."""
    found = {"python": platform.python_version(), "cpu": cpu_model(), "cpu_bf16": str(bf16_supported("cpu")).lower()}
    commit = source_commit()
    if commit is not None:
        found["commit"] = commit
    for name in PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


class SaveLatest(BaseCallback):
    """Save the model to ``path`` and its replay buffer beside it (called after each evaluation), and the
    agents' reward-centering state to ``centering_path`` when given."""

    def __init__(self, path: Path, centering_path: Path | None = None):
        super().__init__()
        self.path = path
        self.centering_path = centering_path

    def _on_step(self) -> bool:
        # SB3 stores a step's transition after its callbacks: a resume from here misses that one transition
        save_checkpoint(self.model, self.path)
        if self.centering_path is not None:
            save_centering(self.training_env, self.centering_path)
        return True


def save_checkpoint(model: OffPolicyAlgorithm, path: Path) -> None:
    """The model to ``path`` and its replay buffer's filled rows to ``replay.npz`` beside it.

    Each file is written beside its target and then renamed over it, the model last: a run killed while
    writing either keeps its previous model and buffer whole, and from the same step.
    """
    partial = path.with_name(path.stem + ".partial.zip")
    model.save(partial)
    if model.replay_buffer is not None:
        save_replay(model.replay_buffer, path.with_name(REPLAY_FILE), model.num_timesteps)
    partial.replace(path)


def save_centering(env, path: Path) -> None:
    """Write each agent's ``CenteredReward`` state (running mean, count) to ``path``, atomically."""
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(env.env_method("state_dict")))
    partial.replace(path)


class EvalProgressBar(ProgressBarCallback):
    """SB3's progress bar, with the latest evaluation's success rate (and its step) as its description."""

    def __init__(self, evaluation: EvalCSVCallback):
        super().__init__()
        self.evaluation = evaluation
        self._shown = 0

    def _on_step(self) -> bool:
        if len(self.evaluation.rows) != self._shown:
            self._shown = len(self.evaluation.rows)
            row = self.evaluation.rows[-1]
            self.pbar.set_description(f"success {row['success_rate']:.2f} @ {row['step']:,}")
        return super()._on_step()


def _drop_rows_after(csv_path: Path, timesteps: int) -> None:
    """On resume, forget evaluations newer than the checkpoint (they will be redone)."""
    if not csv_path.exists():
        return
    with csv_path.open() as f:
        rows = [row for row in csv.DictReader(f) if int(float(row.get("timesteps") or row["step"])) <= timesteps]
    with csv_path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows)


def train_run(
    config: RunConfig,
    out_dir: str | Path,
    progress_bar: bool = False,
    resume: bool = True,
    verbose: int = 0,
    ray_address: str | None = None,
) -> dict[str, Any]:
    """Train QTransformer as ``config`` says, writing result files to ``out_dir``; return the summary.

    With ``backend="ray"`` the agents are Ray actors (a local Ray, or the cluster at ``ray_address``),
    and with ``asynchronous`` they play on their own while the learner trains (``AsyncQTransformer``).

    With ``resume`` (default), a folder holding a finished run is left as it is, one holding a
    checkpoint goes on from it (weights, optimizer, step count, replay buffer), and a
    finished run asked for more ``timesteps`` is extended. A folder holding a run with other settings
    is an error rather than being overwritten.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary_path, model_path, csv_path = out / "summary.json", out / "model.zip", out / "eval.csv"
    if resume and (out / "config.json").exists():
        saved = json.loads((out / "config.json").read_text())["config"]
        saved = {**json.loads(json.dumps(dataclasses.asdict(RunConfig()), default=str)), **saved}  # newer fields
        wanted = json.loads(json.dumps(dataclasses.asdict(config), default=str))
        changed = sorted(key for key in wanted if saved.get(key) != wanted[key])
        if changed and changed != ["timesteps"]:
            raise ValueError(
                f"{out} holds a run with other settings ({', '.join(changed)} differ); "
                "use another output folder, or start afresh with resume=False (--no-resume)"
            )
        if summary_path.exists():
            if not changed:
                return json.loads(summary_path.read_text())
            summary_path.unlink()  # a longer run: go on from the checkpoint
    (out / "config.json").write_text(
        json.dumps({"config": dataclasses.asdict(config), "versions": package_versions()}, indent=2, default=str)
    )

    protocol = get_protocol(config.protocol)
    env = make_agents(
        config.task,
        config.agents,
        seed=config.seed,
        noise_mean=config.noise_mean,
        noise_std=config.noise_std,
        robust=config.robust,
        n_samples=config.n_samples,
        debias=config.debias,
        env_kwargs=protocol.env_kwargs(),
        backend=config.backend,
        ray_address=ray_address,
    )
    algorithm: type[OffPolicyAlgorithm] = QTransformer
    if config.algo == "sac":
        algorithm = SAC
    elif config.asynchronous:
        from sb3_qtransformer.async_dqt import AsyncQTransformer

        algorithm = AsyncQTransformer
    centering_path = out / "centering.json" if config.debias else None
    # clean reward: what the task pays
    eval_env = make_agents(config.task, 1, seed=config.seed + 10_000, env_kwargs=protocol.env_kwargs())
    total_timesteps = protocol.sb3_timesteps(config.timesteps, config.agents)
    resumed = resume and model_path.exists()
    try:
        if resumed:
            model = algorithm.load(model_path, env=env, device=config.device)
            _drop_rows_after(csv_path, model.num_timesteps)
            replay_path = out / REPLAY_FILE
            if model.replay_buffer is not None and replay_path.exists():
                if not load_replay(model.replay_buffer, replay_path, model.num_timesteps):
                    warnings.warn(
                        f"{replay_path} is not from the checkpoint's step: resuming with an empty buffer", stacklevel=2
                    )
            if centering_path is not None and centering_path.exists():  # the agents' running reward means
                for index, state in enumerate(json.loads(centering_path.read_text())):
                    env.env_method("load_state_dict", state, indices=[index])
            if verbose:
                held = 0 if model.replay_buffer is None else model.replay_buffer.size() * model.replay_buffer.n_envs
                print(f"resuming {out} from step {model.num_timesteps} ({held} transitions in the replay buffer)")
        else:
            csv_path.unlink(missing_ok=True)
            if config.algo == "sac":
                hyperparams = {**SAC_KWARGS, **config.hyperparams}
            else:
                hyperparams = protocol.algo_kwargs(config.agents, config.hyperparams)
            model = algorithm("MlpPolicy", env, seed=config.seed, device=config.device, **hyperparams)
        evaluation = EvalCSVCallback(
            eval_env,
            csv_path,
            eval_freq=protocol.sb3_timesteps(config.eval_freq, config.agents),
            n_eval_episodes=config.eval_episodes,
            n_envs=config.agents,
            x_per_timestep=protocol.x_per_timestep(config.agents),
            callback_after_eval=SaveLatest(model_path, centering_path),
        )
        if resumed:
            evaluation.keep_saved_evaluations(model.num_timesteps)
        callbacks: list[BaseCallback] = [evaluation]
        if config.lr_schedule is not None:
            schedule_timesteps = protocol.sb3_timesteps(config.schedule_timesteps or config.timesteps, config.agents)
            callbacks.append(
                LRScheduleCallback(config.lr_schedule, n_agents=config.agents, schedule_timesteps=schedule_timesteps)
            )
        if progress_bar:
            callbacks.append(EvalProgressBar(evaluation))
        start_step, start = model.num_timesteps, time.perf_counter()
        remaining = total_timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(remaining, callback=callbacks, reset_num_timesteps=False)
        else:
            evaluation.init_callback(model)
        wall = time.perf_counter() - start
        if not evaluation.rows or evaluation.rows[-1]["timesteps"] != model.num_timesteps:
            evaluation.evaluate_now()  # the final evaluation, at the last step
        save_checkpoint(model, model_path)
        if centering_path is not None:
            save_centering(env, centering_path)
    finally:
        env.close()
        eval_env.close()

    final = evaluation.rows[-1]
    start_x = round(start_step * protocol.x_per_timestep(config.agents))  # where this invocation began, on the x-axis
    summary = {
        "task": config.task,
        "algo": config.algo,
        "agents": config.agents,
        "protocol": config.protocol,
        "steps": final["step"],
        "timesteps": model.num_timesteps,
        "final_success_rate": final["success_rate"],
        "final_mean_reward": final["mean_reward"],
        "resumed_from_step": start_x,
        "wall_time_s": round(wall, 1),  # of this invocation
        "steps_per_s": round((final["step"] - start_x) / max(wall, 1e-9), 1),  # x-axis units, this invocation
        "torch_threads": th.get_num_threads(),
        **agent_faults(model, env),
    }
    summary_path.write_text(json.dumps(summary, indent=2))
    return summary


def agent_faults(model, env) -> dict[str, Any]:
    """Restarted agents (Ray backend) and, for asynchronous agents, lost episodes, policy lag, idle time."""
    found: dict[str, Any] = {}
    if hasattr(env, "restarts"):
        found["agent_restarts"] = sum(env.restarts)
    if hasattr(model, "stats"):
        found.update({key: model.stats[key] for key in ("episodes", "episodes_lost", "transitions_lost")})
        found["policy_lag_updates"] = round(model.policy_lag(), 1)
        found["learner_idle_fraction"] = round(model.idle_fraction(), 3)
        found["updates_per_transition"] = round(model._n_updates / max(model.num_timesteps, 1), 4)
    return found


def summary_line(summary: dict[str, Any], out_dir: str | Path) -> str:
    protocol = get_protocol(summary.get("protocol", "default"))
    label = "" if protocol.name == "default" else f"{protocol.name} protocol | "
    resumed = f" (resumed at {summary['resumed_from_step']})" if summary.get("resumed_from_step") else ""
    return (
        f"{summary['task']} | {summary['agents']} agent(s) | {label}"
        f"{summary['steps']} {STEP_UNITS[protocol.per_agent_budget]}{resumed} in {summary['wall_time_s']:.0f}s "
        f"({summary['steps_per_s']:.0f} steps/s) | final success rate {summary['final_success_rate']:.2f}, "
        f"mean reward {summary['final_mean_reward']:.1f} | saved to {out_dir}"
    )
