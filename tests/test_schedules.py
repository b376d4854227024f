import math
import pickle

import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_qtransformer import QTransformer
from sb3_qtransformer.schedules import SCHEDULES, LRScheduleCallback, lr_schedule
from tests.conftest import SMALL

FRACTIONS = [0.0, 0.1, 0.25, 0.5, 0.9, 1.0]


def expected(name, f, n):
    """The table of section 4.2, written out independently of the implementation."""
    if name == "linear":
        return 1 - f
    if name == "log_curve":
        return 1 - f if n == 1 else 1 / (1 + math.log(n) * f)
    if name == "linear_log_n":
        return max(1 - f, 0) if n == 1 else max(1 - math.log(n) * f, 3e-5)
    return max(1 - n * f, 0)


@pytest.mark.parametrize("name", SCHEDULES)
@pytest.mark.parametrize("n", [1, 4, 7, 11])
@pytest.mark.parametrize("f", FRACTIONS)
def test_schedule_values(name, n, f):
    schedule = lr_schedule(name, 1e-3, n)
    assert schedule(1.0 - f) == pytest.approx(1e-3 * expected(name, f, n))


def test_known_points():
    assert lr_schedule("log_curve", 1.0, 4)(0.5) == pytest.approx(1 / (1 + math.log(4) / 2))
    assert lr_schedule("linear_log_n", 1.0, 11)(0.0) == pytest.approx(3e-5)  # the floor
    assert lr_schedule("linear_log_n", 1.0, 1)(0.0) == 0.0
    assert lr_schedule("linear_n", 1.0, 4)(0.75) == 0.0  # hits zero at t = T / n
    assert lr_schedule("linear_n", 1.0, 4)(0.9) == pytest.approx(0.6)
    assert lr_schedule("linear", 2.0, 7)(0.25) == pytest.approx(0.5)  # independent of n


def test_bad_names_and_arguments():
    with pytest.raises(ValueError, match="linear_log_n"):
        lr_schedule("cosine", 1e-3)
    with pytest.raises(ValueError, match="log_curve"):
        LRScheduleCallback("exp")
    with pytest.raises(ValueError, match="n_agents"):
        lr_schedule("linear", 1e-3, 0)
    with pytest.raises(ValueError, match="span"):
        lr_schedule("linear", 1e-3, 1, span=0.0)
    with pytest.raises(ValueError, match="schedule_timesteps"):
        LRScheduleCallback("linear", schedule_timesteps=0)


@pytest.mark.parametrize("name", SCHEDULES)
def test_a_span_runs_the_start_of_a_longer_schedule(name):
    """span 1/3: the end of training sits at f = 1/3 of the schedule."""
    for f in FRACTIONS:
        assert lr_schedule(name, 1.0, 4, span=1 / 3)(1.0 - f) == pytest.approx(expected(name, f / 3, 4))


def test_schedule_is_picklable_and_usable_as_learning_rate():
    schedule = pickle.loads(pickle.dumps(lr_schedule("log_curve", 1e-3, 4)))
    model = QTransformer("MlpPolicy", "Pendulum-v1", learning_rate=schedule, **SMALL)
    model.learn(100)
    progress = model._current_progress_remaining
    assert model.logger.name_to_value["train/learning_rate"] == pytest.approx(schedule(progress), rel=1e-6)


class RecordLR(BaseCallback):
    """Records the learning rate of one optimizer after every env step."""

    def __init__(self, optimizer_of):
        super().__init__()
        self.optimizer_of, self.rates = optimizer_of, []

    def _on_step(self) -> bool:
        self.rates.append(self.optimizer_of(self.model).param_groups[0]["lr"])
        return True


def test_callback_changes_optimizer_lr_over_a_run():
    env = make_vec_env("Pendulum-v1", n_envs=4)
    model = QTransformer("MlpPolicy", env, learning_rate=1e-3, **SMALL)
    recorder = RecordLR(lambda m: m.policy.optimizer)
    model.learn(800, callback=[LRScheduleCallback("linear_n"), recorder])  # n defaults to n_envs = 4
    # at the k-th vec step SB3's progress still reflects t = 4 (k - 1) steps
    t = 4 * np.arange(len(recorder.rates))
    assert np.allclose(recorder.rates, 1e-3 * np.maximum(1 - 4 * t / 800, 0))
    assert recorder.rates[-1] == 0.0 and recorder.rates[10] > 0  # it really decays to 0 (at t = T / n)
    assert model.logger.name_to_value["train/learning_rate"] == 0.0


def test_callback_with_schedule_timesteps_runs_the_start_of_a_longer_schedule():
    env = make_vec_env("Pendulum-v1", n_envs=4)
    model = QTransformer("MlpPolicy", env, learning_rate=1e-3, **SMALL)
    recorder = RecordLR(lambda m: m.policy.optimizer)
    model.learn(800, callback=[LRScheduleCallback("linear_n", schedule_timesteps=3200), recorder])
    t = 4 * np.arange(len(recorder.rates))
    assert np.allclose(recorder.rates, 1e-3 * np.maximum(1 - 4 * t / 3200, 0))
    assert recorder.rates[-1] > 0  # linear_n reaches 0 at T / n = 800 only when T is the training's own
    with pytest.raises(ValueError, match="schedule_timesteps"):  # shorter than the training: refused
        model.learn(800, callback=LRScheduleCallback("linear", schedule_timesteps=400))


def test_callback_works_for_sac():
    model = SAC("MlpPolicy", "Pendulum-v1", learning_rate=1e-3, learning_starts=50, batch_size=32)
    recorder = RecordLR(lambda m: m.actor.optimizer)
    model.learn(120, callback=[LRScheduleCallback("log_curve", n_agents=4), recorder])
    t = np.arange(120)
    assert np.allclose(recorder.rates, 1e-3 / (1 + np.log(4) * t / 120))
