"""The replay buffer of n-step and Monte-Carlo returns: SB3's samples, rows that agree, memory optimization."""

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer

from sb3_qtransformer import QTransformer
from sb3_qtransformer.qtransformer.buffers import ReturnReplayBuffer
from tests.conftest import SMALL

N_ENVS, SIZE, STEPS = 3, 64, 50  # SIZE rows per env
OBS = spaces.Box(-np.inf, np.inf, (2,), np.float32)
ACTIONS = spaces.Box(-1.0, 1.0, (1,), np.float32)


def fill(buffer: ReplayBuffer, steps: int = STEPS) -> None:
    """Transitions whose observation names its (step, env) row; episodes of 7 steps in env 0 (ended), of 11
    in env 1 (cut by the time limit), none in env 2; each next observation is the next step's observation."""
    rng = np.random.default_rng(0)
    for step in range(steps):
        obs = np.array([[step, env] for env in range(N_ENVS)], dtype=np.float32)
        next_obs = obs + np.array([1.0, 0.0], dtype=np.float32)
        done = np.array([step % 7 == 6, step % 11 == 10, False])
        infos = [{"TimeLimit.truncated": bool(env == 1 and done[1])} for env in range(N_ENVS)]
        buffer.add(obs, next_obs, rng.uniform(-1, 1, (N_ENVS, 1)), rng.uniform(0, 1, N_ENVS), done, infos)


def make(cls, **kwargs) -> ReplayBuffer:
    return cls(SIZE * N_ENVS, OBS, ACTIONS, device="cpu", n_envs=N_ENVS, **kwargs)


def same_seed_samples(expected_buffer: ReplayBuffer, buffer: ReplayBuffer):
    """A batch of each buffer drawn from the same seed; asserts that every common field is equal."""
    np.random.seed(1)
    expected = expected_buffer.sample(256)
    np.random.seed(1)
    got = buffer.sample(256)
    for field in ("observations", "actions", "next_observations", "dones", "rewards"):
        assert np.array_equal(getattr(got, field).numpy(), getattr(expected, field).numpy()), field
    return expected, got


@pytest.mark.parametrize(("n_steps", "full"), [(1, False), (3, False), (3, True)])
def test_samples_equal_sb3s(n_steps, full):
    """Same data and seed: the samples of SB3's buffer (NStepReplayBuffer for n > 1), field by field."""
    sb3 = make(NStepReplayBuffer, n_steps=n_steps, gamma=0.9) if n_steps > 1 else make(ReplayBuffer)
    ours = make(ReturnReplayBuffer, n_steps=n_steps, gamma=0.9, mc_returns=True)
    for buffer in (sb3, ours):
        fill(buffer, steps=SIZE + 20 if full else STEPS)
    expected, got = same_seed_samples(sb3, ours)
    if n_steps == 1:
        assert got.discounts is None and expected.discounts is None
    else:
        assert np.array_equal(got.discounts.numpy(), expected.discounts.numpy())
        assert len(np.unique(got.discounts.numpy().round(6))) == 3  # 0.9**3, and shorter at episode ends


@pytest.mark.parametrize("n_steps", [1, 3])
def test_every_field_of_a_sample_reads_the_same_row(n_steps):
    buffer = make(ReturnReplayBuffer, n_steps=n_steps, gamma=0.9, mc_returns=True)
    fill(buffer)
    sample = buffer.sample(512)
    rows = sample.observations.numpy().astype(int)  # (step, env) of each sample
    steps, envs = rows[:, 0], rows[:, 1]
    assert len(set(envs.tolist())) == N_ENVS
    assert np.array_equal(sample.actions.numpy(), buffer.actions[steps, envs])
    assert np.array_equal(sample.mc_returns.numpy()[:, 0], buffer.mc_returns[steps, envs])
    first_reward = buffer.rewards[steps, envs]
    ended = buffer.dones[steps, envs].astype(bool)  # a window of one reward: the return is that reward
    assert np.allclose(sample.rewards.numpy()[ended, 0], first_reward[ended])
    assert np.array_equal(sample.next_observations.numpy()[:, 1], envs)  # the next observation: same env


def test_mc_returns_by_hand():
    buffer = make(ReturnReplayBuffer, gamma=0.5, mc_returns=True)
    fill(buffer, steps=16)
    rewards, expected = buffer.rewards[:14, 0], np.zeros(14)
    for first, last in ((0, 6), (7, 13)):  # env 0's two ended episodes
        for step in range(first, last + 1):
            expected[step] = rewards[step : last + 1] @ 0.5 ** np.arange(last + 1 - step)
    assert np.allclose(buffer.mc_returns[:14, 0], expected)
    assert np.isneginf(buffer.mc_returns[14:16, 0]).all()  # its third episode is under way: no bound yet
    assert np.isneginf(buffer.mc_returns[:16, 2]).all()  # env 2: no episode ended


@pytest.mark.parametrize("n_steps", [1, 3])
def test_optimize_memory_usage_samples_the_same(n_steps):
    """Each next observation stored once: the same samples where next_obs is the next step's observation."""
    plain = make(ReturnReplayBuffer, n_steps=n_steps, gamma=0.9, handle_timeout_termination=False)
    lean = make(
        ReturnReplayBuffer, n_steps=n_steps, gamma=0.9, optimize_memory_usage=True, handle_timeout_termination=False
    )
    assert hasattr(plain, "next_observations") and not hasattr(lean, "next_observations")
    for buffer in (plain, lean):
        fill(buffer)
    same_seed_samples(plain, lean)


def test_qtransformer_with_n_steps_and_optimize_memory_usage():
    model = QTransformer(
        "MlpPolicy", "Pendulum-v1", n_steps=3, optimize_memory_usage=True,
        replay_buffer_kwargs={"handle_timeout_termination": False}, **SMALL,
    )  # fmt: skip
    assert model.replay_buffer.optimize_memory_usage and model.replay_buffer.n_steps == 3
    model.learn(200)
    assert model._n_updates > 0 and np.isfinite(model.logger.name_to_value["train/loss"])
