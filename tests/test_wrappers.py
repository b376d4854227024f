import numpy as np
import pytest

from sb3_qtransformer.wrappers import EpisodeSuccess, NoisyReward, robust_reward
from tests.conftest import ConstantReward


def rewards_of(env, n, seed=0):
    env.reset(seed=seed)
    out = []
    for _ in range(n):
        _, reward, terminated, truncated, _info = env.step(env.action_space.sample())
        out.append(reward)
        if terminated or truncated:
            env.reset()
    return np.array(out)


def test_exact_shift_when_std_is_zero():
    env = NoisyReward(ConstantReward(0.5), mean=3.0, std=0.0)
    assert np.allclose(rewards_of(env, 50), 3.5)


def test_clean_reward_in_info():
    env = NoisyReward(ConstantReward(0.5), mean=0.0, std=2.0)
    env.reset(seed=1)
    _, reward, *_, info = env.step(env.action_space.sample())
    assert info["clean_reward"] == 0.5 and reward != 0.5


def test_single_noise_statistics():
    rewards = rewards_of(NoisyReward(ConstantReward(0.5), mean=1.0, std=2.0), 20_000)
    assert rewards.mean() == pytest.approx(1.5, abs=0.06)
    assert rewards.std() == pytest.approx(2.0, rel=0.03)


def test_median_of_100_readings():
    sigma = 3.0
    rewards = rewards_of(robust_reward(ConstantReward(0.5), mean=0.0, std=sigma, n_samples=100), 4000)
    # the sample median of 100 normal readings has std close to sqrt(pi / 2) sigma / sqrt(100)
    assert rewards.std() == pytest.approx(1.2533 * sigma / 10, rel=0.06)
    assert rewards.mean() == pytest.approx(0.5, abs=0.03)


def test_median_keeps_the_mean_bias():
    rewards = rewards_of(robust_reward(ConstantReward(0.0), mean=10.0, std=1.0), 2000)
    assert rewards.mean() == pytest.approx(10.0, abs=0.02)  # the median fixes variance, not bias


def test_same_seed_same_noise():
    make = lambda: NoisyReward(ConstantReward(), mean=0.0, std=1.0)  # noqa: E731
    assert np.array_equal(rewards_of(make(), 30, seed=7), rewards_of(make(), 30, seed=7))
    assert not np.array_equal(rewards_of(make(), 30, seed=7), rewards_of(make(), 30, seed=8))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"std": -1.0}, "std"),
        ({"n_samples": 0}, "n_samples"),
        ({"aggregate": "mode"}, "median"),
        ({"mean": np.nan}, "mean"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NoisyReward(ConstantReward(), **kwargs)


def test_episode_success_any_step():
    env = EpisodeSuccess(ConstantReward(success_at=3, length=5))
    env.reset()
    infos = [env.step(env.action_space.sample())[-1] for _ in range(5)]
    assert [i["success"] for i in infos] == [0, 0, 1, 0, 0]  # MetaWorld's per-step flag is kept
    assert "is_success" not in infos[0] and infos[-1]["is_success"] is True
    env.reset()
    env.env.success_at = None
    infos = [env.step(env.action_space.sample())[-1] for _ in range(5)]
    assert infos[-1]["is_success"] is False  # reset clears it
