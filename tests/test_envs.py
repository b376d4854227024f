import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.envs import PAPER_TASKS, TASKS, check_task, env_id
from sb3_qtransformer.wrappers import NoisyReward


def test_every_task_registered():
    assert len(TASKS) == 50 and set(PAPER_TASKS) <= set(TASKS)
    for task in TASKS:
        assert f"MetaWorld/{task}" in gym.registry


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_paper_tasks_make_and_step(task):
    env = gym.make(env_id(task))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (39,) and env.action_space.shape == (4,)
    _, reward, _terminated, _truncated, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and "success" in info
    env.close()


def test_is_success_at_episode_end():
    env = gym.make("MetaWorld/reach-v3")
    env.reset(seed=0)
    for step in range(500):  # noqa: B007 (checked after the loop)
        *_, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
        assert "is_success" not in info
    assert truncated and step == 499 and info["is_success"] in (True, False)


def test_unknown_task_suggests_close_names():
    with pytest.raises(ValueError, match="door-unlock-v3"):
        check_task("door-unlok-v3")
    assert check_task("MetaWorld/hammer-v3") == "hammer-v3"


def test_make_agents_one_agent():
    env = make_agents("door-unlock-v3", 1, seed=0)
    assert isinstance(env, DummyVecEnv) and env.num_envs == 1
    assert env.reset().shape == (1, 39)
    env.close()


def test_make_agents_four_agents_with_robust_noise():
    env = make_agents("door-unlock-v3", 4, seed=3, noise_mean=1.0, noise_std=2.0, robust=True)
    try:
        assert isinstance(env, SubprocVecEnv) and env.num_envs == 4
        obs = env.reset()
        assert obs.shape == (4, 39)
        assert len({tuple(np.round(o, 6)) for o in obs}) == 4  # differently seeded agents
        assert env.env_is_wrapped(NoisyReward) == [True] * 4
        assert env.get_attr("n_samples") == [100] * 4
        _, rewards, _, infos = env.step(np.zeros((4, 4)))
        assert all("clean_reward" in i for i in infos)
        assert not np.allclose(rewards, [i["clean_reward"] for i in infos])
    finally:
        env.close()


def test_make_agents_bad_count():
    with pytest.raises(ValueError, match="n_agents"):
        make_agents("door-unlock-v3", 0)
