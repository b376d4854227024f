"""Shared fixtures: small networks and budgets so the algorithm tests stay fast on 2 cores."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

SMALL_POLICY = {"n_bins": 16, "d_model": 16, "n_heads": 2, "net_arch": [32]}
SMALL = {"policy_kwargs": SMALL_POLICY, "learning_starts": 50, "batch_size": 32, "buffer_size": 2000}


@pytest.fixture(autouse=True)
def _one_thread():
    th.set_num_threads(1)


class ContextualProduct(gym.Env):
    """One-step task: obs is a context c in {-1, 1}; reward ``c * a1 * a2``.

    The best a2 depends on a1 (a2 = c * sign(a1)). Under uniform data the additive part of the
    reward is zero for every (c, a1) and (c, a2), so a maximiser of independent per-dimension
    values has nothing to choose by: only the autoregressive Q-function solves it.
    """

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.context = float(self.np_random.choice([-1.0, 1.0]))
        return np.array([self.context], np.float32), {}

    def step(self, action):
        reward = self.context * float(action[0]) * float(action[1])
        return np.array([self.context], np.float32), reward, True, False, {}


class ConstantReward(gym.Env):
    """Reward ``reward + action_gain * a``; ``info["success"]`` only at step ``success_at``; truncated at ``length``."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, reward=0.5, success_at=None, length=10, action_gain=0.0):
        self.reward, self.success_at, self.length, self.action_gain = reward, success_at, length, action_gain
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        info = {"success": float(self.t == self.success_at)}
        reward = self.reward + self.action_gain * float(np.asarray(action).reshape(-1)[0])
        return np.zeros(1, np.float32), reward, False, self.t >= self.length, info
