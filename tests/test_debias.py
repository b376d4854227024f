"""Reward centering (``CenteredReward``, ``--debias``): statistics, seeding, state round trip, errors."""

import json

import gymnasium as gym
import numpy as np
import pytest

from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.cli import main
from sb3_qtransformer.debias import CenteredReward
from sb3_qtransformer.wrappers import NoisyReward
from tests.conftest import ConstantReward


def drifting(base: float = 0.5) -> ConstantReward:
    """Reward ``base + 0.1 a`` for 50-step episodes."""
    return ConstantReward(reward=base, length=50, action_gain=0.1)


def rollout(env: gym.Env, actions: np.ndarray) -> np.ndarray:
    env.reset(seed=0)
    rewards = []
    for action in actions:
        _, reward, terminated, truncated, _ = env.step(np.array([action]))
        rewards.append(reward)
        if terminated or truncated:
            env.reset()
    return np.array(rewards)


def test_constant_bias_is_removed_after_warm_up():
    actions = np.random.default_rng(0).uniform(-1, 1, 4000)
    clean = rollout(CenteredReward(drifting(0.5), rate=1e-3), actions)
    median_of_100 = NoisyReward(drifting(0.5), mean=20.0, std=1.0, n_samples=100)
    biased = rollout(CenteredReward(median_of_100, rate=1e-3), actions)
    # after the warm-up the learner sees the same rewards with or without the bias of 20 (up to the median's noise)
    late = slice(2000, None)
    assert abs(biased[late].mean()) < 0.05 and abs(clean[late].mean()) < 0.05
    assert np.abs(biased[late] - clean[late]).mean() < 0.15  # median of 100 readings: s.d. ~ 0.125
    # what depends on the action is kept
    assert np.corrcoef(biased[late], actions[late])[0, 1] > 0.3


def test_without_bias_only_the_average_moves():
    actions = np.random.default_rng(1).uniform(-1, 1, 3000)
    raw = rollout(drifting(0.5), actions)
    centered = rollout(CenteredReward(drifting(0.5), rate=1e-3), actions)
    late = slice(1500, None)
    # a (slowly moving) constant is subtracted: differences between steps are unchanged
    shift = raw[late] - centered[late]
    assert shift.std() < 0.01 and shift.mean() == pytest.approx(0.5, abs=0.02)


def test_uncentered_reward_kept_and_seeded_noise_reproducible():
    def run() -> list[float]:
        env = CenteredReward(NoisyReward(drifting(), mean=10.0, std=1.0))
        env.reset(seed=3)
        return [env.step(np.zeros(1))[1] for _ in range(20)]

    assert run() == run()
    env = CenteredReward(drifting())
    env.reset(seed=0)
    *_, info = env.step(np.zeros(1))
    assert info["uncentered_reward"] == pytest.approx(0.5)


def test_state_round_trip():
    env = CenteredReward(drifting(2.0))
    rollout(env, np.zeros(100))
    state = env.state_dict()
    assert state["count"] == 100 and state["mean"] == pytest.approx(2.0)
    other = CenteredReward(drifting(2.0))
    other.load_state_dict(json.loads(json.dumps(state)))
    assert other.state_dict() == state
    assert other.center(2.0) == pytest.approx(0.0)


@pytest.mark.parametrize("rate", [0.0, -1.0, 2.0, float("nan")])
def test_bad_rate(rate):
    with pytest.raises(ValueError, match="rate"):
        CenteredReward(drifting(), rate=rate)


def test_make_agents_and_cli_debias(tmp_path):
    env = make_agents("reach-v3", 2, seed=0, noise_mean=20.0, noise_std=1.0, robust=True, debias=True)
    env.reset()
    for _ in range(30):
        _, rewards, _, infos = env.step(np.zeros((2, 4)))
    assert np.all(np.abs(rewards) < 5) and infos[0]["uncentered_reward"] > 15 and infos[0]["clean_reward"] < 10
    env.close()

    out = tmp_path / "run"
    args = ["train", "--task", "reach-v3", "--timesteps", "200", "--eval-freq", "200", "--eval-episodes", "1",
            "--noise-mean", "20", "--robust", "--debias", "--out", str(out), "--no-progress", "--hyperparams",
            "learning_starts=100", "batch_size=16", "policy_kwargs={n_bins: 16, d_model: 16, n_heads: 2}"]  # fmt: skip
    assert main(args) == 0
    states = json.loads((out / "centering.json").read_text())
    assert len(states) == 1 and states[0]["count"] == 200 and states[0]["mean"] > 15
    assert json.loads((out / "config.json").read_text())["config"]["debias"] is True
