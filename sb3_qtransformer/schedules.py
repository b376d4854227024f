"""The four learning-rate schedules of section 4.2, as SB3 schedules and as a callback.

With f = t / T (t: steps of all agents together, T: ``total_timesteps`` of ``learn()``, or the longer
run the schedule is laid out for, see ``LRScheduleCallback(schedule_timesteps=)``) and n agents, the
learning rate is ``base_lr * multiplier``:

============== ==================================================================
name           multiplier
============== ==================================================================
linear         1 - f
log_curve      1 - f if n = 1, else 1 / (1 + ln(n) f)
linear_log_n   max(1 - f, 0) if n = 1, else max(1 - ln(n) f, 3e-5)
linear_n       max(1 - n f, 0)
============== ==================================================================
"""

import math

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import update_learning_rate

LR_FLOOR = 3e-5  # floor of linear_log_n for n > 1, as in the paper


def linear(f: float, n: int) -> float:
    return 1.0 - f


def log_curve(f: float, n: int) -> float:
    return 1.0 - f if n == 1 else 1.0 / (1.0 + math.log(n) * f)


def linear_log_n(f: float, n: int) -> float:
    return max(1.0 - f, 0.0) if n == 1 else max(1.0 - math.log(n) * f, LR_FLOOR)


def linear_n(f: float, n: int) -> float:
    return max(1.0 - n * f, 0.0)


MULTIPLIERS = {"linear": linear, "log_curve": log_curve, "linear_log_n": linear_log_n, "linear_n": linear_n}
SCHEDULES = tuple(MULTIPLIERS)


def check_schedule_name(name: str) -> str:
    if name not in MULTIPLIERS:
        raise ValueError(f"Unknown learning-rate schedule {name!r}; choose one of {SCHEDULES}")
    return name


class AgentLRSchedule:
    """Picklable SB3 schedule: ``progress_remaining`` (1 -> 0) to the learning rate of section 4.2.

    :param name: one of ``linear``, ``log_curve``, ``linear_log_n``, ``linear_n``
    :param base_lr: learning rate at t = 0
    :param n_agents: number of parallel agents n
    :param span: the part of the schedule that one training covers, in (0, 1]: 1 runs all of it,
        1/3 its first third (the first 100k steps of a schedule laid out for 300k)
    """

    def __init__(self, name: str, base_lr: float, n_agents: int = 1, span: float = 1.0):
        self.name = check_schedule_name(name)
        if base_lr <= 0:
            raise ValueError(f"base_lr must be > 0, got {base_lr}")
        if int(n_agents) != n_agents or n_agents < 1:
            raise ValueError(f"n_agents must be an integer >= 1, got {n_agents}")
        if not 0 < span <= 1:
            raise ValueError(f"span must be in (0, 1], got {span}")
        self.base_lr = float(base_lr)
        self.n_agents = int(n_agents)
        self.span = float(span)

    def multiplier(self, progress_remaining: float) -> float:
        return MULTIPLIERS[self.name]((1.0 - progress_remaining) * self.span, self.n_agents)

    def __call__(self, progress_remaining: float) -> float:
        return self.base_lr * self.multiplier(progress_remaining)

    def __repr__(self) -> str:
        span = "" if self.span == 1 else f", span={self.span:.4g}"
        return f"AgentLRSchedule({self.name!r}, base_lr={self.base_lr}, n_agents={self.n_agents}{span})"


def lr_schedule(name: str, base_lr: float, n_agents: int = 1, span: float = 1.0) -> AgentLRSchedule:
    """A picklable SB3 schedule for ``learning_rate=``: ``lr_schedule("log_curve", 3e-4, n_agents=4)``."""
    return AgentLRSchedule(name, base_lr, n_agents, span)


class LRScheduleCallback(BaseCallback):
    """Drive the learning rate of any SB3 algorithm with a schedule of section 4.2 during ``learn()``.

    At the start of training the model's ``lr_schedule`` is replaced by the named schedule, based on
    the model's initial learning rate; every ``train()`` then applies it (and logs
    ``train/learning_rate``). The optimizers are also updated after each env step, so the rate is
    right between updates too. Usable from a zoo config::

        callback:
          - sb3_qtransformer.schedules.LRScheduleCallback:
              name: log_curve

    :param name: one of ``linear``, ``log_curve``, ``linear_log_n``, ``linear_n``
    :param n_agents: number of agents n; defaults to the model's ``n_envs``
    :param schedule_timesteps: the T the schedule is laid out for, in timesteps of all agents; defaults
        to the training's own. A larger T runs only the schedule's start: ``learn(100_000)`` with
        ``schedule_timesteps=300_000`` sees the learning rates of the first third of a 300k run
    :param verbose: verbosity level
    """

    def __init__(self, name: str, n_agents: int | None = None, schedule_timesteps: int | None = None, verbose: int = 0):
        super().__init__(verbose)
        self.name = check_schedule_name(name)
        if schedule_timesteps is not None and (int(schedule_timesteps) != schedule_timesteps or schedule_timesteps < 1):
            raise ValueError(f"schedule_timesteps must be an integer >= 1, got {schedule_timesteps}")
        self.n_agents = n_agents
        self.schedule_timesteps = schedule_timesteps
        self.schedule: AgentLRSchedule | None = None

    def _on_training_start(self) -> None:
        base_lr = self.model.lr_schedule(1.0)  # every schedule here starts at multiplier 1
        total = self.model._total_timesteps  # of the whole run, also when it resumes
        if self.schedule_timesteps is not None and self.schedule_timesteps < total:
            raise ValueError(
                f"schedule_timesteps ({self.schedule_timesteps}) must be >= the training's timesteps ({total})"
            )
        span = 1.0 if self.schedule_timesteps is None else total / self.schedule_timesteps
        self.schedule = AgentLRSchedule(self.name, base_lr, self.n_agents or self.model.n_envs, span)
        self.model.lr_schedule = self.schedule
        if self.verbose:
            print(f"LRScheduleCallback: {self.schedule}")

    def _on_step(self) -> bool:
        assert self.schedule is not None
        lr = self.schedule(self.model._current_progress_remaining)
        for optimizer in _optimizers(self.model):
            update_learning_rate(optimizer, lr)
        return True


def _optimizers(model) -> list:
    """The optimizers of an SB3 policy (one for DQN-like policies, actor and critic ones for SAC/TD3)."""
    policy = model.policy
    found = [getattr(policy, "optimizer", None)]
    found += [getattr(getattr(policy, part, None), "optimizer", None) for part in ("actor", "critic")]
    return [opt for opt in found if opt is not None]
