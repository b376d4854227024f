"""QTransformer as a first-class rl-baselines3-zoo algorithm.

:func:`register` puts ``qtransformer`` into rl-zoo3's ``ALGOS``, its Optuna sampler into
``HYPERPARAMS_SAMPLER`` and its converter into ``HYPERPARAMS_CONVERTER`` (rl-zoo3 has no plugin entry
point, and these dicts are shared objects), and swaps in an ``ExperimentManager`` that mends what
users trip on:

- hyperparameters default to the package's ``hyperparams/qtransformer.yml``, and ``-conf NAME`` also finds a
  file of that folder by name (``-conf qtransformer_paper.yml``);
- a ``protocol:`` key (a name in ``PROTOCOLS``, see ``sb3_qtransformer.protocols``) sets up the env,
  counts ``n_timesteps`` the protocol's way and adds its hyperparameters under the YAML's;
- ``env_kwargs`` from the YAML reach the eval env too (rl-zoo3 passes them only when given on the
  command line);
- when tuning, a trial that raises is recorded as failed (its error in the trial's user attributes)
  and the study goes on, instead of the whole study stopping;
- the tuning objective is the eval success rate where episodes report ``is_success`` (MetaWorld),
  with the mean reward only breaking ties; reward alone elsewhere;
- without plotly, the optimisation plots are skipped instead of crashing at the end.
"""

import importlib.util
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import rl_zoo3
import rl_zoo3.exp_manager
import rl_zoo3.train
from rl_zoo3.callbacks import TrialEvalCallback
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
from stable_baselines3.common.callbacks import EvalCallback

import sb3_qtransformer.envs  # noqa: F401  (registers the MetaWorld/<task> ids)
from sb3_qtransformer.arguments import check_algorithm_kwargs
from sb3_qtransformer.protocols import get_protocol
from sb3_qtransformer.qtransformer import QTransformer

ALGO = "qtransformer"
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"  # package data
HYPERPARAMS_FILE = HYPERPARAMS_DIR / f"{ALGO}.yml"
REWARD_TIE_BREAK = 1e-7  # success rate first; a MetaWorld return (< 5,000) moves the objective < 5e-4


def tuning_objective(successes: list[bool], mean_reward: float) -> float:
    """Success rate with the reward as tie-break where episodes report ``is_success``, else the reward."""
    if not successes:
        return float(mean_reward)
    return float(np.mean(successes)) + REWARD_TIE_BREAK * float(mean_reward)


def sample_qtransformer_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Optuna search space of QTransformer; returns constructor kwargs through the converter."""
    trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True)
    trial.suggest_categorical("batch_size", [64, 128, 256, 512])
    trial.suggest_float("one_minus_gamma", 1e-3, 0.05, log=True)
    trial.suggest_float("tau", 1e-3, 0.05, log=True)
    trial.suggest_float("eta", 1e-3, 1.0, log=True)
    trial.suggest_categorical("td_loss", ["mse", "huber"])
    trial.suggest_float("exploration_fraction", 0.02, 0.3)
    trial.suggest_float("exploration_final_eps", 0.01, 0.2, log=True)
    trial.suggest_categorical("n_steps", [1, 3])
    trial.suggest_categorical("n_bins", [32, 64, 128, 256])
    trial.suggest_categorical("d_model", [32, 64, 128])
    trial.suggest_categorical("n_layers", [1, 2])
    return convert_qtransformer_params(trial.params)


def convert_qtransformer_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """Raw trial parameters -> QTransformer kwargs (also used by rl-zoo3 to reload a trial)."""
    params = dict(sampled_params)
    hyperparams: dict[str, Any] = {"gamma": 1.0 - params.pop("one_minus_gamma")}
    policy_kwargs = {}
    for key in ("n_bins", "d_model", "n_layers"):
        if key in params:
            policy_kwargs[key] = params.pop(key)
    if "d_model" in policy_kwargs:
        policy_kwargs["n_heads"] = max(policy_kwargs["d_model"] // 32, 1)
    hyperparams.update(params)
    if policy_kwargs:
        hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


class SuccessTrialEvalCallback(TrialEvalCallback):
    """rl-zoo3's trial callback, reporting :func:`tuning_objective` to Optuna for pruning and the result."""

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            EvalCallback._on_step(self)
            self.eval_idx += 1
            self.trial.set_user_attr("mean_reward", float(self.last_mean_reward))
            if self._is_success_buffer:
                self.trial.set_user_attr("success_rate", float(np.mean(self._is_success_buffer)))
            # the zoo's objective returns last_mean_reward: make it the tuning objective
            self.last_mean_reward = tuning_objective(self._is_success_buffer, self.last_mean_reward)
            self.trial.report(self.last_mean_reward, self.eval_idx)
            if self.trial.should_prune():
                self.is_pruned = True
                return False
        return True


class QTExperimentManager(ExperimentManager):
    """rl-zoo3's ``ExperimentManager`` with the mends listed in the module docstring."""

    def __init__(self, *args: Any, **kwargs: Any):
        algo = kwargs.get("algo", args[1] if len(args) > 1 else None)
        config = kwargs.get("config")
        if algo == ALGO and not config:
            kwargs["config"] = str(HYPERPARAMS_FILE)
        elif config and not Path(config).exists() and (HYPERPARAMS_DIR / config).is_file():
            kwargs["config"] = str(HYPERPARAMS_DIR / config)
        super().__init__(*args, **kwargs)
        if importlib.util.find_spec("plotly") is None:
            self.no_optim_plots = True

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):
        protocol = get_protocol(hyperparams.pop("protocol", "default"))
        hyperparams.setdefault("n_timesteps", protocol.timesteps)  # the protocol's default budget
        algo_kwargs, *rest = super()._preprocess_hyperparams(hyperparams)
        if self.algo == ALGO:  # an unknown key fails here, before the zoo writes its run folder
            given = {key: value for key, value in algo_kwargs.items() if key != "policy"}
            check_algorithm_kwargs(QTransformer, given, "hyperparameter (YAML or -params)")
        # the protocol's env, budget (n_timesteps counted its way) and per-agent hyperparameters
        if protocol.name != "default":
            self.env_kwargs = {**protocol.env_kwargs(), **self.env_kwargs}
        self.n_timesteps = protocol.sb3_timesteps(self.n_timesteps, self.n_envs)
        algo_kwargs = protocol.algo_kwargs(self.n_envs, algo_kwargs)
        if self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs  # YAML env_kwargs reach the eval env too
        return (algo_kwargs, *rest)

    def objective(self, trial: optuna.Trial) -> float:
        try:
            return super().objective(trial)
        except optuna.TrialPruned:
            raise
        except Exception as error:  # a crashed trial must not end the study
            trial.set_user_attr("error", f"{type(error).__name__}: {error}")
            traceback.print_exc()
            print(f"Trial {trial.number} failed ({type(error).__name__}: {error}); the study goes on.")
            return float("nan")  # Optuna records a NaN objective as a failed trial and continues


def register() -> None:
    """Make ``--algo qtransformer`` available to rl-zoo3's train/enjoy (idempotent)."""
    rl_zoo3.ALGOS[ALGO] = QTransformer
    HYPERPARAMS_SAMPLER[ALGO] = sample_qtransformer_params
    HYPERPARAMS_CONVERTER[ALGO] = convert_qtransformer_params
    rl_zoo3.exp_manager.TrialEvalCallback = SuccessTrialEvalCallback
    rl_zoo3.train.ExperimentManager = QTExperimentManager


def main() -> None:
    """rl-zoo3's ``train`` with QTransformer registered (``sb3-qtransformer-zoo``): every zoo flag works as for a
    built-in algorithm, e.g. ``sb3-qtransformer-zoo --algo qtransformer --env MetaWorld/door-unlock-v3
    --gym-packages sb3_qtransformer.envs -n 2000``."""
    register()
    rl_zoo3.train.train()


if __name__ == "__main__":
    main()
