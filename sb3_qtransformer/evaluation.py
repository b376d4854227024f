"""Periodic deterministic evaluation that writes (step, mean reward, success rate) to a CSV file."""

import csv
import time
import warnings
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.vec_env import VecEnv

CSV_FIELDS = ("step", "mean_reward", "std_reward", "success_rate", "wall_time_s")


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
            "step": self.num_timesteps,
            "mean_reward": float(self.last_mean_reward),
            "std_reward": std,
            "success_rate": success,
            "wall_time_s": round(time.perf_counter() - self._start, 2),
        }
        self.rows.append(row)
        with self.csv_path.open("a", newline="") as f:
            csv.writer(f).writerow([row[k] for k in CSV_FIELDS])
        return row
