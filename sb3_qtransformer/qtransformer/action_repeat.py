"""Training-time action repeat: each chosen action is played for ``repeat`` env steps and stored as one
transition, its rewards summed, as gymnasium's ``RepeatAction`` does, but inside the algorithm, so that
timesteps, callbacks and ``predict`` keep counting and acting on single env steps."""

from collections import deque
from typing import Any

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer

Obs = np.ndarray | dict[str, np.ndarray]


def _env_row(obs: Obs, i: int) -> Obs:
    """Env ``i``'s observation, copied out of a batch of observations."""
    return {key: np.array(value[i]) for key, value in obs.items()} if isinstance(obs, dict) else np.array(obs[i])


def _stack(rows: list[Obs]) -> Obs:
    if isinstance(rows[0], dict):
        return {key: np.stack([row[key] for row in rows]) for key in rows[0]}  # type: ignore[index]
    return np.stack(rows)  # type: ignore[arg-type]


class RepeatedActions:
    """Per env: the action being repeated, the steps it has been played and the rewards it has collected.

    It stands in for the replay buffer in SB3's ``_store_transition`` (same ``add``): a decision's transition
    (its first observation, the observation after its last step, its action, the summed reward, the last
    step's done and infos) is complete after ``repeat`` steps or at the episode's end. Completed transitions
    wait per env until every env has one, so that each buffer row keeps one consecutive transition per env
    (as n-step returns need), then go to ``replay_buffer``.

    :param replay_buffer: where completed transitions go
    :param repeat: env steps per decision
    :param n_envs: number of envs
    """

    def __init__(self, replay_buffer: ReplayBuffer, repeat: int, n_envs: int):
        self.replay_buffer = replay_buffer
        self.repeat = repeat
        self.steps = np.zeros(n_envs, dtype=np.int64)  # steps played of each env's current action
        self.rewards = np.zeros(n_envs, dtype=np.float64)  # their rewards so far
        self.action: np.ndarray | None = None  # the actions being played, in the env's scale (n_envs, ...)
        self.buffer_action: np.ndarray | None = None  # the same, scaled to [-1, 1] as the buffer keeps them
        self.first_obs: list[Obs | None] = [None] * n_envs
        self.completed: list[deque] = [deque() for _ in range(n_envs)]

    @property
    def choosing(self) -> np.ndarray:
        """Envs that choose a new action at this step, (n_envs,) bool."""
        return self.steps == 0

    def add(
        self,
        obs: Obs,
        next_obs: Obs,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """One env step of every env, as ``ReplayBuffer.add`` takes it."""
        for i in np.flatnonzero(self.steps == 0):
            self.first_obs[i] = _env_row(obs, i)
        self.steps += 1
        self.rewards += reward
        ends = np.asarray(done, dtype=bool) | (self.steps >= self.repeat)
        for i in np.flatnonzero(ends):
            transition = (self.first_obs[i], _env_row(next_obs, i), np.array(action[i]), self.rewards[i])
            self.completed[i].append((*transition, done[i], infos[i]))
        self.steps[ends] = 0
        self.rewards[ends] = 0.0
        while all(self.completed):
            rows = [queue.popleft() for queue in self.completed]
            obs_, next_obs_, actions, rewards, dones, infos_ = zip(*rows, strict=True)
            self.replay_buffer.add(
                _stack(list(obs_)),
                _stack(list(next_obs_)),
                np.stack(actions),
                np.array(rewards, dtype=np.float32),
                np.array(dones),
                list(infos_),
            )
