"""Periodic deterministic evaluation that writes (step, mean reward, success rate) to a CSV file."""

import csv
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.vec_env import VecEnv

CSV_FIELDS = ("step", "mean_reward", "std_reward", "success_rate", "wall_time_s", "timesteps")


class EvalCSVCallback(EvalCallback):
    """SB3's ``EvalCallback`` (deterministic episodes every ``eval_freq`` env steps) that also appends
    ``step, mean_reward, std_reward, success_rate, wall_time_s`` to ``csv_path`` after each evaluation.

    ``eval_freq`` counts the environment steps of all agents together (SB3's counts calls, one per
    vectorized step); the success rate is the fraction of episodes whose ``info["is_success"]`` was true.

    :param eval_env: environment to evaluate on
    :param csv_path: CSV file to append to (created with a header)
    :param eval_freq: evaluate every this many env steps (all agents together)
    :param n_eval_episodes: episodes per evaluation
    :param n_envs: number of training envs, to convert ``eval_freq`` into callback calls
    :param x_per_timestep: the ``step`` column is ``num_timesteps * x_per_timestep`` (a protocol's x-axis,
        e.g. raw env steps of one agent); ``timesteps`` keeps SB3's count
    :param verbose: 1 prints each evaluation (SB3's format)
    :param kwargs: further ``EvalCallback`` arguments
    """

    def __init__(
        self,
        eval_env: VecEnv,
        csv_path: str | Path,
        eval_freq: int = 10_000,
        n_eval_episodes: int = 10,
        n_envs: int = 1,
        x_per_timestep: float = 1.0,
        verbose: int = 0,
        **kwargs,
    ):
        kwargs.setdefault("log_path", str(Path(csv_path).parent))  # SB3's evaluations.npz beside the CSV
        super().__init__(
            eval_env,
            eval_freq=max(eval_freq // n_envs, 1),
            n_eval_episodes=n_eval_episodes,
            deterministic=True,
            verbose=verbose,
            **kwargs,
        )
        self.csv_path = Path(csv_path)
        self.x_per_timestep = x_per_timestep
        self.rows: list[dict[str, float]] = []
        self._start = time.perf_counter()

    def _init_callback(self) -> None:
        with warnings.catch_warnings():  # a DummyVecEnv evaluating a SubprocVecEnv's policy is intended
            warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
            super()._init_callback()
        self.csv_path.parent.mkdir(parents=True, exist_ok=True)
        if not self.csv_path.exists():
            with self.csv_path.open("w", newline="") as f:
                csv.writer(f).writerow(CSV_FIELDS)

    def keep_saved_evaluations(self, timesteps: int) -> None:
        """On resume, start from the saved ``evaluations.npz``'s entries up to ``timesteps`` (SB3 rewrites that file
        from its lists at each evaluation, which would drop the earlier invocations' ones)."""
        if self.log_path is None or not Path(f"{self.log_path}.npz").exists():
            return
        with np.load(f"{self.log_path}.npz") as saved:
            keep = saved["timesteps"] <= timesteps
            self.evaluations_timesteps = saved["timesteps"][keep].tolist()
            self.evaluations_results = saved["results"][keep].tolist()
            self.evaluations_length = saved["ep_lengths"][keep].tolist()
            if "successes" in saved.files:
                self.evaluations_successes = saved["successes"][keep].tolist()

    def _on_step(self) -> bool:
        continue_training = super()._on_step()
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.write_row()
        return continue_training

    def evaluate_now(self) -> dict[str, float]:
        """Run one evaluation immediately (e.g. at the end of training) and record it."""
        eval_freq, n_calls = self.eval_freq, self.n_calls
        self.eval_freq, self.n_calls = 1, 0
        try:
            EvalCallback._on_step(self)
        finally:
            self.eval_freq, self.n_calls = eval_freq, n_calls
        return self.write_row()

    def write_row(self) -> dict[str, float]:
        """Append the last evaluation to the CSV file and return it."""
        success = float(np.mean(self._is_success_buffer)) if self._is_success_buffer else float("nan")
        std = float(np.std(self.evaluations_results[-1])) if self.evaluations_results else float("nan")
        row = {
            "step": round(self.num_timesteps * self.x_per_timestep),
            "mean_reward": float(self.last_mean_reward),
            "std_reward": std,
            "success_rate": success,
            "wall_time_s": round(time.perf_counter() - self._start, 2),
            "timesteps": self.num_timesteps,
        }
        self.rows.append(row)
        with self.csv_path.open("a", newline="") as f:
            csv.writer(f).writerow([row[k] for k in CSV_FIELDS])
        return row


def find_model(path: str | Path) -> tuple[Path, str | None]:
    """Resolve a model file and, for an rl-zoo3 run folder, the env id it was trained on.

    ``path`` may be a ``.zip`` file or a zoo run folder (``logs/qtransformer/<env>_<n>``), where
    ``best_model.zip`` is taken if present, else ``<env>.zip``.
    """
    import yaml

    path = Path(path)
    if path.is_file():
        folder, model_file = path.parent, path
    elif path.is_dir():
        folder, model_file = path, path / "best_model.zip"
    else:
        raise FileNotFoundError(f"No model at {path}")
    env_id = None
    for args_file in folder.glob("*/args.yml"):
        with args_file.open() as f:
            env_id = dict(yaml.load(f, Loader=yaml.UnsafeLoader)).get("env")
        if not model_file.exists():
            model_file = folder / f"{args_file.parent.name}.zip"
    if not model_file.exists():
        raise FileNotFoundError(f"No best_model.zip or <env>.zip in {folder}")
    return model_file, env_id


def evaluate_model(
    path: str | Path,
    env_id: str | None = None,
    n_episodes: int = 10,
    seed: int = 0,
    deterministic: bool = True,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, float]:
    """Success rate and mean reward of a saved QTransformer (from ``train``, the zoo, or ``model.save``).

    :param path: model ``.zip`` or rl-zoo3 run folder
    :param env_id: gymnasium id or MetaWorld task; read from the zoo's ``args.yml`` when omitted
    :param n_episodes: evaluation episodes
    :param seed: seed of the evaluation env
    :param deterministic: greedy actions (no exploration)
    :param env_kwargs: ``make_metaworld_env`` options, e.g. a protocol's ``env_kwargs()`` (MetaWorld tasks only)
    """
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_qtransformer.agents import make_agents
    from sb3_qtransformer.envs import TASKS
    from sb3_qtransformer.qtransformer import QTransformer

    model_file, zoo_env = find_model(path)
    env_id = env_id or zoo_env
    if env_id is None:
        raise ValueError(f"Give the env id or MetaWorld task to evaluate {model_file} on (--env)")
    if env_id.removeprefix("MetaWorld/") in TASKS:
        env = make_agents(env_id, 1, seed=seed, env_kwargs=env_kwargs)
    elif env_kwargs:
        raise ValueError(f"env_kwargs {env_kwargs} apply to MetaWorld tasks only, not {env_id!r}")
    else:
        env = make_vec_env(gym.make, env_kwargs={"id": env_id}, seed=seed)
    stats = model_file.parent / Path(str(env_id).replace("/", "-")) / "vecnormalize.pkl"
    if stats.exists():  # zoo runs with `normalize: true`
        env = VecNormalize.load(str(stats), env)
        env.training, env.norm_reward = False, False
    model = QTransformer.load(model_file, env=env)
    successes: list[bool] = []

    def record_success(locals_: dict, _globals: dict) -> None:
        if locals_["done"] and "is_success" in locals_["info"]:
            successes.append(bool(locals_["info"]["is_success"]))

    rewards, _ = evaluate_policy(
        model,
        env,
        n_eval_episodes=n_episodes,
        deterministic=deterministic,
        return_episode_rewards=True,
        callback=record_success,
        warn=False,
    )
    env.close()
    return {
        "model": str(model_file),
        "env": env_id,
        "episodes": n_episodes,
        "success_rate": float(np.mean(successes)) if successes else float("nan"),
        "mean_reward": float(np.mean(rewards)),
        "std_reward": float(np.std(rewards)),
    }
