"""Reward noise (eq. 12-13), the median robust reward (eq. 14-15) and MetaWorld success bookkeeping."""

from typing import Any

import gymnasium as gym
import numpy as np

AGGREGATES = {"median": np.median, "mean": np.mean}
_NOISE_STREAM = 0x5EED  # decorrelates the noise from the env's own generator seeded with the same seed


class NoisyReward(gym.Wrapper):
    """Add Gaussian noise to the reward, optionally aggregated over many readings.

    ``n_samples=1`` is eq. 12-13: ``r + noise``, ``noise ~ N(mean, std^2)``.
    ``n_samples=100, aggregate="median"`` is the robust reward of eq. 14-15:
    ``median({r + noise_i})``. The noise generator is seeded from the seed given to ``reset``
    (same seed, same noise); the clean reward stays in ``info["clean_reward"]``.

    :param env: environment to wrap
    :param mean: mean of the noise (mu)
    :param std: standard deviation of the noise (sigma), >= 0
    :param n_samples: noisy readings per step (1: plain noise)
    :param aggregate: how readings are combined: "median" (robust) or "mean"
    """

    def __init__(
        self, env: gym.Env, mean: float = 0.0, std: float = 1.0, n_samples: int = 1, aggregate: str = "median"
    ):
        super().__init__(env)
        if not np.isfinite(mean):
            raise ValueError(f"NoisyReward: mean must be finite, got {mean}")
        if not np.isfinite(std) or std < 0:
            raise ValueError(f"NoisyReward: std must be a finite number >= 0, got {std}")
        if int(n_samples) != n_samples or n_samples < 1:
            raise ValueError(f"NoisyReward: n_samples must be an integer >= 1, got {n_samples}")
        if aggregate not in AGGREGATES:
            raise ValueError(f"NoisyReward: unknown aggregate {aggregate!r}; choose one of {tuple(AGGREGATES)}")
        self.mean = float(mean)
        self.std = float(std)
        self.n_samples = int(n_samples)
        self.aggregate = aggregate
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([seed, _NOISE_STREAM])
        return self.env.reset(seed=seed, options=options)

    def noisy(self, reward: float) -> float:
        """One (aggregated) noisy reading of ``reward``."""
        readings = reward + self._rng.normal(self.mean, self.std, size=self.n_samples)
        return float(AGGREGATES[self.aggregate](readings))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["clean_reward"] = float(reward)
        return obs, self.noisy(float(reward)), terminated, truncated, info


def robust_reward(env: gym.Env, mean: float = 0.0, std: float = 1.0, n_samples: int = 100) -> NoisyReward:
    """The robust reward of eq. 14-15: the median of ``n_samples`` noisy readings."""
    return NoisyReward(env, mean=mean, std=std, n_samples=n_samples, aggregate="median")


SUCCESS_RULES = ("any", "last")


class EpisodeSuccess(gym.Wrapper):
    """Report ``info["is_success"]`` at episode end: with ``success="any"`` an episode succeeds if any
    of its steps does; with ``"last"`` (the paper's protocol) if its last step does.

    MetaWorld's per-step ``info["success"]`` is kept; SB3 logs ``rollout/success_rate`` from
    ``is_success`` and ``evaluate_policy`` counts it.

    :param env: environment whose ``info["success"]`` is read
    :param success: ``"any"`` or ``"last"``
    """

    def __init__(self, env: gym.Env, success: str = "any"):
        super().__init__(env)
        if success not in SUCCESS_RULES:
            raise ValueError(f"EpisodeSuccess: unknown success rule {success!r}; choose one of {SUCCESS_RULES}")
        self.success = success
        self._succeeded = False

    def reset(self, **kwargs):
        self._succeeded = False
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        step_success = bool(info.get("success", 0.0))
        self._succeeded = step_success if self.success == "last" else self._succeeded or step_success
        if terminated or truncated:
            info["is_success"] = self._succeeded
        return obs, reward, terminated, truncated, info
