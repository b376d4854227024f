"""Reward centering: remove an unknown constant bias from the rewards the learner sees.

The median of eq. 14-15 removes the noise's variance but keeps its mean mu (section 6.2). A constant
added to every reward shifts every Q-value by mu / (1 - gamma) and leaves the greedy policy as it was
where episodes end only by time limits (bootstrapped, as SB3 does); what it breaks is the fit, since
the targets move to another scale. Reward centering (Naik et al., 2024, "Reward Centering") subtracts
a running estimate of the average reward, which needs no knowledge of mu or sigma.

``CenteredReward`` keeps a running mean ``m`` of the rewards it has passed on: a plain average over
the first ``1 / rate`` steps (the warm-up), then an exponential average with weight ``rate``. Each
step returns ``r - m``; ``info["uncentered_reward"]`` keeps ``r``. Its state (``mean``, ``count``)
round-trips through ``state_dict`` / ``load_state_dict``.
"""

from typing import Any

import gymnasium as gym
import numpy as np


class CenteredReward(gym.Wrapper):
    """Subtract the running average reward (reward centering).

    :param env: environment to wrap (put it outside ``NoisyReward`` to center the noisy or median reward)
    :param rate: weight of a new reward once warmed up; the warm-up is the first ``1 / rate`` steps,
        averaged uniformly
    """

    def __init__(self, env: gym.Env, rate: float = 1e-4):
        super().__init__(env)
        if not (np.isfinite(rate) and 0 < rate <= 1):
            raise ValueError(f"CenteredReward: rate must be in (0, 1], got {rate}")
        self.rate = float(rate)
        self.mean = 0.0
        self.count = 0

    def center(self, reward: float) -> float:
        """Update the running mean with ``reward`` and return ``reward - mean``."""
        self.count += 1
        self.mean += (reward - self.mean) * max(1.0 / self.count, self.rate)
        return reward - self.mean

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["uncentered_reward"] = float(reward)
        return obs, self.center(float(reward)), terminated, truncated, info

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "count": self.count, "rate": self.rate}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean, self.count, self.rate = float(state["mean"]), int(state["count"]), float(state["rate"])
