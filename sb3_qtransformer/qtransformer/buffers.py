"""Replay buffers that also keep each transition's Monte-Carlo return (Q-Transformer's lower bound).

Q-Transformer (Chebotar et al., 2023) clamps its targets from below by the discounted return that
the data actually obtained from (s_t, a_t): the optimal Q-value can be no lower. The return of a
transition is known once its episode ends; until then it is ``-inf`` (no bound). An episode cut by a
time limit gives the return up to the cut, a lower bound where rewards are non-negative (MetaWorld's).
"""

from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


class MCReturnSamples(ReplayBufferSamples):
    """SB3's ``ReplayBufferSamples`` with ``mc_returns`` (B, 1) as an attribute."""

    mc_returns: th.Tensor


class MCReturnMixin:
    """Adds ``mc_returns`` to a replay buffer: discounted returns filled in when each episode ends.

    :param gamma: discount of the returns (the algorithm's)
    """

    buffer_size: int
    n_envs: int
    pos: int
    rewards: np.ndarray

    def __init__(self, *args, gamma: float = 0.99, **kwargs):
        if isinstance(self, NStepReplayBuffer):
            kwargs["gamma"] = gamma
        super().__init__(*args, **kwargs)
        self.gamma = gamma
        self.mc_returns = np.full((self.buffer_size, self.n_envs), -np.inf, dtype=np.float32)
        self.episode_lengths = np.zeros(self.n_envs, dtype=np.int64)  # steps of each env's current episode

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        pos = self.pos
        super().add(obs, next_obs, action, reward, done, infos)  # type: ignore[misc]
        self.mc_returns[pos] = -np.inf
        self.episode_lengths += 1
        for env_index in np.flatnonzero(done):
            self._fill_returns(env_index, last=pos)
            self.episode_lengths[env_index] = 0
        # a buffer smaller than an episode keeps only what it holds
        np.minimum(self.episode_lengths, self.buffer_size, out=self.episode_lengths)

    def _fill_returns(self, env_index: int, last: int) -> None:
        """Discounted returns backwards over the episode of ``env_index`` that ended at position ``last``."""
        positions = (last - np.arange(self.episode_lengths[env_index])) % self.buffer_size  # last .. first
        running = 0.0
        for position in positions:
            running = float(self.rewards[position, env_index]) + self.gamma * running
            self.mc_returns[position, env_index] = running

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> MCReturnSamples:
        # SB3 draws the env index of each sample as its first random call: replay it to read the returns
        state = np.random.get_state()
        samples = super()._get_samples(batch_inds, env)  # type: ignore[misc]
        after = np.random.get_state()
        np.random.set_state(state)
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        np.random.set_state(after)
        mc_returns = self.mc_returns[batch_inds, env_indices][:, None]
        result = MCReturnSamples(*samples)
        result.mc_returns = th.as_tensor(mc_returns, device=samples.rewards.device)  # type: ignore[misc]
        return result


class MCReturnReplayBuffer(MCReturnMixin, ReplayBuffer):
    """SB3's ``ReplayBuffer`` with Monte-Carlo returns."""


class MCReturnNStepReplayBuffer(MCReturnMixin, NStepReplayBuffer):
    """SB3's ``NStepReplayBuffer`` with Monte-Carlo returns."""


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
    if isinstance(buffer, MCReturnMixin):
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
        if isinstance(buffer, MCReturnMixin):  # the cut episodes' returns, as at any episode end
            for env_index in np.flatnonzero(ongoing):
                buffer._fill_returns(env_index, last=last)
            buffer.episode_lengths[:] = 0
    return True
