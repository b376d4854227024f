"""rl-zoo3 integration: training, tuning (sqlite and journal storage), converter, config entries."""

import argparse
import subprocess
import sys

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from rl_zoo3.utils import get_callback_list, get_wrapper_class

from sb3_qtransformer import QTransformer
from sb3_qtransformer.arguments import check_algorithm_kwargs
from sb3_qtransformer.zoo import (
    HYPERPARAMS_FILE,
    QTExperimentManager,
    convert_qtransformer_params,
    register,
    sample_qtransformer_params,
    tuning_objective,
)

TINY = ["-params", "learning_starts:100", "batch_size:32", "policy_kwargs:dict(n_bins=16,d_model=16,n_heads=2)"]
ZOO_ONLY_KEYS = ("n_timesteps", "n_envs", "policy", "callback", "env_wrapper", "normalize", "env_kwargs")


def zoo(*args: str, cwd=None) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "sb3_qtransformer.zoo", "--algo", "qtransformer", *args]
    result = subprocess.run(command, capture_output=True, text=True, cwd=cwd, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def test_zoo_train_saves_a_model(tmp_path):
    zoo("--env", "MetaWorld/door-unlock-v3", "--gym-packages", "sb3_qtransformer.envs", "-n", "300", "-f", "logs",
        "--seed", "3", "--eval-freq", "300", "--eval-episodes", "1", *TINY, cwd=tmp_path)  # fmt: skip
    run = tmp_path / "logs" / "qtransformer" / "MetaWorld-door-unlock-v3_1"
    model = QTransformer.load(run / "MetaWorld-door-unlock-v3.zip")
    assert model.num_timesteps == 300 and model.n_bins == 16
    assert (run / "best_model.zip").exists() and (run / "evaluations.npz").exists()
    assert "LRScheduleCallback" in (run / "MetaWorld-door-unlock-v3" / "config.yml").read_text()

    from sb3_qtransformer.evaluation import evaluate_model

    result = evaluate_model(run, n_episodes=1)
    assert result["env"] == "MetaWorld/door-unlock-v3" and result["success_rate"] in (0.0, 1.0)


def test_zoo_optimize_writes_trials_to_sqlite(tmp_path):
    zoo("--env", "MetaWorld/door-unlock-v3", "-n", "300", "-f", "logs", "-optimize", "--n-trials", "2",
        "--storage", "sqlite:///study.db", "--study-name", "s", "--n-evaluations", "1", "--eval-episodes", "1",
        "--n-startup-trials", "2", *TINY, cwd=tmp_path)  # fmt: skip
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path / 'study.db'}")
    assert len(study.trials) == 2
    for trial in study.trials:
        assert trial.state == optuna.trial.TrialState.COMPLETE
        # the objective is the success rate with the reward as tie-break
        expected = trial.user_attrs["success_rate"] + 1e-7 * trial.user_attrs["mean_reward"]
        assert trial.value == pytest.approx(expected)
        assert 0.0 <= trial.value < 1.001


def test_journal_storage_shared_by_two_workers(tmp_path):
    args = [sys.executable, "-m", "sb3_qtransformer.zoo", "--algo", "qtransformer", "--env", "Pendulum-v1",
            "-n", "300", "-f", "logs", "-optimize", "--n-trials", "1", "--storage", str(tmp_path / "journal.log"),
            "--study-name", "shared", "--n-evaluations", "1", "--eval-episodes", "1", "--n-startup-trials", "5",
            *TINY]  # fmt: skip
    workers = [subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT) for _ in range(2)]
    for worker in workers:
        output, _ = worker.communicate(timeout=600)
        assert worker.returncode == 0, output.decode()[-3000:]
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(tmp_path / "journal.log")))
    trials = optuna.load_study(study_name="shared", storage=storage).trials
    assert len(trials) == 2 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)


class CrashOnce(gym.Wrapper):
    """Pendulum whose 150th step in this process raises, so exactly one trial crashes."""

    steps = 0

    def __init__(self):
        super().__init__(gym.make("Pendulum-v1"))

    def step(self, action):
        CrashOnce.steps += 1
        if CrashOnce.steps == 150:
            raise RuntimeError("simulator crashed")
        return self.env.step(action)


def test_failed_trial_is_recorded_and_study_goes_on(tmp_path, monkeypatch):
    gym.register("CrashOnce-v0", entry_point=CrashOnce, max_episode_steps=200)
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--algo", "qtransformer", "--env", "CrashOnce-v0", "-n", "300", "-f", "logs", "-optimize",
            "--n-trials", "2", "--storage", "sqlite:///crash.db", "--study-name", "c", "--n-evaluations", "1",
            "--eval-episodes", "1", "--n-startup-trials", "5", "-conf", str(HYPERPARAMS_FILE), *TINY]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    from sb3_qtransformer.zoo import main

    main()
    trials = optuna.load_study(study_name="c", storage="sqlite:///crash.db").trials
    states = [t.state for t in trials]
    assert states == [optuna.trial.TrialState.FAIL, optuna.trial.TrialState.COMPLETE]
    assert "simulator crashed" in trials[0].user_attrs["error"]


def test_yaml_env_kwargs_reach_the_eval_env(tmp_path):
    register()
    config = tmp_path / "qt.yml"
    config.write_text(
        yaml.safe_dump(
            {"MetaWorld/reach-v3": {"n_timesteps": 100, "policy": "MlpPolicy", "env_kwargs": {"max_episode_steps": 50}}}
        )
    )
    manager = QTExperimentManager(
        argparse.Namespace(), "qtransformer", "MetaWorld/reach-v3", str(tmp_path), config=str(config), eval_freq=100
    )
    manager.setup_experiment()
    eval_env = manager.create_envs(1, eval_env=True)
    eval_env.reset()
    lengths = [i for i in range(1, 60) if eval_env.step(np.zeros((1, 4)))[2][0]]
    assert lengths[0] == 50  # the YAML's max_episode_steps applies to evaluation too
    eval_env.close()


def test_tuning_objective():
    assert tuning_objective([True, False, False, False], 1000.0) == pytest.approx(0.25 + 1e-4)
    assert tuning_objective([], -150.0) == -150.0  # no success info: reward alone
    # one more success always beats any reward difference of a MetaWorld return (< 5,000)
    assert tuning_objective([True] + [False] * 99, 0.0) > tuning_objective([False] * 100, 5000.0)


def test_sampled_params_map_back_through_the_converter():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(5):
        trial = study.ask()
        sampled = sample_qtransformer_params(trial, n_actions=4, n_envs=1, additional_args={})
        assert convert_qtransformer_params(trial.params) == sampled
        model = QTransformer("MlpPolicy", "Pendulum-v1", buffer_size=1000, **sampled)
        assert model.n_bins == trial.params["n_bins"] and model.gamma == pytest.approx(
            1 - trial.params["one_minus_gamma"]
        )
        study.tell(trial, 0.0)


def load_entries(path):
    with open(path) as f:
        return yaml.load(f, Loader=yaml.UnsafeLoader)


@pytest.mark.parametrize("env_id", list(load_entries(HYPERPARAMS_FILE)))
def test_every_yml_entry_builds_the_model_it_states(env_id):
    """Each entry's hyperparameters reach the model; MetaWorld entries train with the linear LR schedule."""
    entry = dict(load_entries(HYPERPARAMS_FILE)[env_id])
    callbacks = get_callback_list(entry)
    assert get_wrapper_class(entry) is None  # no entry adds a wrapper: the noise is the studies' business
    kwargs = {k: v for k, v in entry.items() if k not in ZOO_ONLY_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"])
    check_algorithm_kwargs(QTransformer, kwargs)
    env = "Pendulum-v1" if env_id in ("Pendulum-v1",) else gym.make(
        env_id if env_id != "default" else "MetaWorld/door-unlock-v3")  # fmt: skip
    model = QTransformer(entry["policy"], env, buffer_size=1000, **kwargs)
    for key, value in kwargs.items():
        if key not in ("policy", "policy_kwargs"):
            assert getattr(model, key) == value, key
    for key, value in kwargs.get("policy_kwargs", {}).items():
        assert getattr(model.q_net, key) == value, key
    if env_id.startswith("MetaWorld/"):
        assert [(type(c).__name__, c.name) for c in callbacks] == [("LRScheduleCallback", "linear")]
    model.learn(10)
    assert model.num_timesteps == 10


def test_paper_tasks_have_entries():
    entries = load_entries(HYPERPARAMS_FILE)
    for task in ("door-unlock-v3", "hammer-v3", "reach-wall-v3", "plate-slide-v3"):
        assert f"MetaWorld/{task}" in entries
    assert {"Pendulum-v1", "default"} <= set(entries)


def test_zoo_paper_protocol_config(tmp_path):
    """`-conf qtransformer_paper.yml` (found in the package by name): per-agent budget and batch, the paper's env
    and network."""
    zoo("--env", "MetaWorld/reach-v3", "--gym-packages", "sb3_qtransformer.envs", "-conf", "qtransformer_paper.yml",
        "-n", "400", "-f", "logs", "--eval-freq", "-1", "-params", "n_envs:2", "learning_starts:50", "batch_size:8",
        "policy_kwargs:dict(n_bins=16,d_model=16,n_heads=2,n_layers=1)", cwd=tmp_path)  # fmt: skip
    run = tmp_path / "logs" / "qtransformer" / "MetaWorld-reach-v3_1"
    model = QTransformer.load(run / "MetaWorld-reach-v3.zip")
    # 400 raw env steps of each agent = 200 decisions each, 2 agents
    assert model.num_timesteps == 400 and model.n_envs == 2
    assert model.batch_size == 16 and model.learning_starts == 100 and model.gamma == 0.98
    assert model.learning_rate == pytest.approx(3e-4) and model.reward_scale == 0.5  # the base LR for any n
    assert model.q_net.n_bins == 16 and model.policy.optimizer.defaults["eps"] == 1e-5
