"""The replay buffer of n-step returns and Monte-Carlo returns (Q-Transformer's lower bound).

SB3's ``NStepReplayBuffer`` computes n-step returns at sampling time, but draws each sample's env index
inside ``_get_samples`` and supports no ``optimize_memory_usage``. :class:`ReturnReplayBuffer` does the
same n-step computation with env indices it draws itself, so everything a sample reads (observations,
rewards, dones and the Monte-Carlo return) comes from the same (position, env) rows, and it also stores
each next observation only once when asked to (``optimize_memory_usage``).

Q-Transformer (Chebotar et al., 2023) clamps its targets from below by the discounted return that
the data actually obtained from (s_t, a_t): the optimal Q-value can be no lower. The return of a
transition is known once its episode ends; until then it is ``-inf`` (no bound). An episode cut by a
time limit gives the return up to the cut, a lower bound where rewards are non-negative (MetaWorld's).
"""

from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


class MCReturnSamples(ReplayBufferSamples):
    """SB3's ``ReplayBufferSamples`` with ``mc_returns`` (B, 1) as an attribute."""

    mc_returns: th.Tensor


class ReturnReplayBuffer(NStepReplayBuffer):
    """SB3's ``NStepReplayBuffer``, also with ``optimize_memory_usage``, and with ``mc_returns`` each
    transition's Monte-Carlo return. ``n_steps=1`` samples as SB3's ``ReplayBuffer``.

    Samples carry the n-step return as ``rewards`` and its bootstrap discount ``gamma**k`` as ``discounts``
    (``k`` < n where the episode ends or is cut first; ``None`` for ``n_steps=1``), and, with ``mc_returns``,
    the Monte-Carlo returns as ``mc_returns``.

    :param n_steps: rewards summed per sample before bootstrapping
    :param gamma: discount of the n-step and Monte-Carlo returns (the algorithm's)
    :param mc_returns: keep each transition's discounted return, filled in when its episode ends
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_steps: int = 1,
        gamma: float = 0.99,
        mc_returns: bool = False,
    ):
        ReplayBuffer.__init__(  # NStepReplayBuffer's own __init__ only refuses optimize_memory_usage
            self,
            buffer_size,
            observation_space,
            action_space,
            device,
            n_envs,
            optimize_memory_usage,
            handle_timeout_termination,
        )
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        self.n_steps, self.gamma = int(n_steps), gamma
        self.mc_returns = np.full((self.buffer_size, self.n_envs), -np.inf, dtype=np.float32) if mc_returns else None
        self.episode_lengths = np.zeros(self.n_envs, dtype=np.int64)  # steps of each env's current episode

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        pos = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        if self.mc_returns is None:
            return
        self.mc_returns[pos] = -np.inf
        self.episode_lengths += 1
        for env_index in np.flatnonzero(done):
            self.fill_returns(env_index, last=pos)
            self.episode_lengths[env_index] = 0
        # a buffer smaller than an episode keeps only what it holds
        np.minimum(self.episode_lengths, self.buffer_size, out=self.episode_lengths)

    def fill_returns(self, env_index: int, last: int) -> None:
        """Discounted returns backwards over the episode of ``env_index`` that ended at position ``last``."""
        assert self.mc_returns is not None
        positions = (last - np.arange(self.episode_lengths[env_index])) % self.buffer_size  # last .. first
        running = 0.0
        for position in positions:
            running = float(self.rewards[position, env_index]) + self.gamma * running
            self.mc_returns[position, env_index] = running

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        env_indices = np.random.randint(0, self.n_envs, size=batch_inds.shape)  # every field below reads these rows
        # the transition at pos - 1 ends the stored data: no n-step window runs past it (restored below)
        last_valid = self.pos - 1
        timeouts_before = self.timeouts[last_valid].copy()
        self.timeouts[last_valid] = np.logical_or(timeouts_before, np.logical_not(self.dones[last_valid]))

        # r_t + gamma r_{t+1} + ... up to n rewards, stopping at the first end or cut of the episode
        indices = (batch_inds[:, None] + np.arange(self.n_steps)) % self.buffer_size  # (B, n)
        rewards = self._normalize_reward(self.rewards[indices, env_indices[:, None]], env)
        ends = np.logical_or(self.dones[indices, env_indices[:, None]], self.timeouts[indices, env_indices[:, None]])
        steps = np.where(ends.any(axis=1), ends.argmax(axis=1), self.n_steps - 1)  # index of the last reward
        mask = np.arange(self.n_steps) <= steps[:, None]
        powers = self.gamma ** np.arange(self.n_steps, dtype=np.float32)
        returns = (rewards * powers * mask).sum(axis=1, keepdims=True)
        discounts = self.gamma ** mask.sum(axis=1, keepdims=True).astype(np.float32)

        last = (batch_inds + steps) % self.buffer_size
        if self.optimize_memory_usage:
            next_obs = self.observations[(last + 1) % self.buffer_size, env_indices]
        else:
            next_obs = self.next_observations[last, env_indices]
        dones = (self.dones[last, env_indices] * (1.0 - self.timeouts[last, env_indices]))[:, None].astype(np.float32)
        self.timeouts[last_valid] = timeouts_before

        samples = ReplayBufferSamples(
            observations=self.to_torch(self._normalize_obs(self.observations[batch_inds, env_indices], env)),
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations=self.to_torch(self._normalize_obs(next_obs, env)),
            dones=self.to_torch(dones),
            rewards=self.to_torch(returns),
            discounts=self.to_torch(discounts) if self.n_steps > 1 else None,
        )
        if self.mc_returns is None:
            return samples
        result = MCReturnSamples(*samples)
        result.mc_returns = self.to_torch(self.mc_returns[batch_inds, env_indices][:, None])  # type: ignore[misc]
        return result


def save_replay(buffer: ReplayBuffer, path: str | Path, num_timesteps: int) -> None:
    """Write the filled rows of ``buffer`` (every per-position array) to ``path`` (.npz), atomically.

    SB3's ``save_replay_buffer`` pickles the whole preallocated buffer (about 340 MB for a 1M MetaWorld
    buffer at any fill); this writes only what it holds, compressed (MetaWorld's float64 observations
    shrink about 3.5x). ``num_timesteps`` is the model's step count, checked by ``load_replay``.
    """
    filled = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {
        name: value[:filled]
        for name, value in vars(buffer).items()
        if isinstance(value, np.ndarray) and value.shape[:1] == (buffer.buffer_size,)
    }
    if isinstance(buffer, ReturnReplayBuffer) and buffer.mc_returns is not None:
        arrays["episode_lengths"] = buffer.episode_lengths
    path = Path(path)
    partial = path.with_name(path.stem + ".partial.npz")
    np.savez_compressed(partial, pos=buffer.pos, full=buffer.full, num_timesteps=num_timesteps, **arrays)
    partial.replace(path)


def load_replay(buffer: ReplayBuffer, path: str | Path, num_timesteps: int) -> bool:
    """Fill ``buffer`` from ``save_replay``'s file; False (buffer untouched) when it is from another step.

    The envs start new episodes after a resume, so each env's last stored transition is marked as the
    end of a time-limited episode (a cut, bootstrapped): n-step returns then never run into the next one.
    """
    with np.load(path) as saved:
        if int(saved["num_timesteps"]) != num_timesteps:
            return False
        for name in saved.files:
            if name not in ("pos", "full", "num_timesteps"):
                getattr(buffer, name)[: len(saved[name])] = saved[name]
        buffer.pos, buffer.full = int(saved["pos"]), bool(saved["full"])
    if buffer.size() > 0:
        last = (buffer.pos - 1) % buffer.buffer_size
        ongoing = ~buffer.dones[last].astype(bool)
        buffer.timeouts[last, ongoing] = True
        buffer.dones[last, ongoing] = 1.0
        if isinstance(buffer, ReturnReplayBuffer) and buffer.mc_returns is not None:  # the cut episodes' returns
            for env_index in np.flatnonzero(ongoing):
                buffer.fill_returns(env_index, last=last)
            buffer.episode_lengths[:] = 0
    return True
