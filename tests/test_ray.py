"""Agents as Ray actors: RayVecEnv as a drop-in for SubprocVecEnv, and the asynchronous actor-learner."""

import json
import sys
import time

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.cli import main
from sb3_qtransformer.schedules import LRScheduleCallback
from tests.conftest import SMALL, SMALL_POLICY, ConstantReward

ray = pytest.importorskip("ray", reason="Ray is an extra: pip install -e '.[ray]'")

from sb3_qtransformer.async_dqt import AsyncQTransformer, apex_epsilons  # noqa: E402
from sb3_qtransformer.ray_agents import RayVecEnv  # noqa: E402

TINY = {**SMALL, "policy_kwargs": {**SMALL_POLICY, "n_bins": 8}}


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    for module in (sys.modules[__name__], sys.modules[ConstantReward.__module__]):
        cloudpickle.register_pickle_by_value(module)  # the actors cannot import the test modules
    ray.init(num_cpus=2, log_to_driver=False, include_dashboard=False)
    yield
    ray.shutdown()


class Slow(gym.Wrapper):
    """Sleeps ``delay`` seconds per step: an agent made slow on purpose."""

    def __init__(self, env, delay):
        super().__init__(env)
        self.delay = delay

    def step(self, action):
        time.sleep(self.delay)
        return self.env.step(action)


def constant_envs(n, delays=None, length=20):
    delays = delays or [0.0] * n
    return [
        lambda d=d: Monitor(Slow(ConstantReward(length=length), d) if d else ConstantReward(length=length))
        for d in delays
    ]


class KillAgent(BaseCallback):
    """Kills agent ``index``'s actor once, at step ``at``."""

    def __init__(self, at, index=0):
        super().__init__()
        self.at, self.index, self.done = at, index, False

    def _on_step(self):
        if not self.done and self.num_timesteps >= self.at:
            ray.kill(self.training_env.actors[self.index], no_restart=True)
            self.done = True
        return True


class Interrupt(BaseCallback):
    """Raises KeyboardInterrupt (Ctrl-C) at step ``at``."""

    def __init__(self, at):
        super().__init__()
        self.at = at

    def _on_step(self):
        if self.num_timesteps >= self.at:
            raise KeyboardInterrupt
        return True


def test_ray_vec_env_matches_subproc_and_reaches_the_wrappers():
    kwargs = {"noise_mean": 5.0, "noise_std": 1.0, "robust": True, "debias": True}
    ray_env = make_agents("reach-v3", 2, seed=3, backend="ray", **kwargs)
    local = make_agents("reach-v3", 2, seed=3, vec_env_cls=DummyVecEnv, **kwargs)
    try:
        assert isinstance(ray_env, RayVecEnv) and ray_env.num_envs == 2
        np.testing.assert_allclose(ray_env.reset(), local.reset())  # same seeds, same first observations
        actions = np.stack([ray_env.action_space.sample() for _ in range(2)])
        obs, rewards, _, infos = ray_env.step(actions)
        obs_local, rewards_local, _, infos_local = local.step(actions)
        np.testing.assert_allclose(obs, obs_local)
        np.testing.assert_allclose(rewards, rewards_local, rtol=1e-5)
        assert infos[0]["clean_reward"] == pytest.approx(infos_local[0]["clean_reward"])
        assert [s["count"] for s in ray_env.env_method("state_dict")] == [1, 1]  # CenteredReward in the actors
        assert ray_env.get_attr("rate", indices=[1]) == [1e-4] and ray_env.has_attr("rate")
        assert ray_env.env_is_wrapped(Monitor) == [True, True]
    finally:
        ray_env.close()
        local.close()


def test_sync_training_with_a_schedule_survives_a_killed_agent():
    env = RayVecEnv(constant_envs(2))
    env.seed(0)
    model = QTransformer("MlpPolicy", env, action_repeat=1, **TINY)  # one transition per step, to count them
    model.learn(400, callback=[LRScheduleCallback("linear", n_agents=2), KillAgent(at=200, index=1)])
    assert model.num_timesteps == 400 and env.restarts == [0, 1]
    assert model.replay_buffer.size() == 200  # 2 agents x 200 steps: nothing skipped
    obs = env.reset()
    assert obs.shape == (2, 1)
    env.close()


def test_async_counts_ratio_lag_and_resume(tmp_path):
    env = RayVecEnv(constant_envs(2))
    env.seed(0)
    model = AsyncQTransformer("MlpPolicy", env, weights_interval=10, **TINY)
    assert model.replay_ratio == pytest.approx(0.5)  # the synchronous ratio: one update per round of 2
    model.learn(600)
    stats = model.stats
    steps = model.num_timesteps
    assert 600 <= steps <= 640 and stats["transitions"] == model.replay_buffer.size() == steps  # nothing lost
    assert stats["episodes"] == steps // 20 and sum(stats["agent_episodes"]) == stats["episodes"]
    assert model._n_updates == int(0.5 * (steps - TINY["learning_starts"]))  # the ratio, kept to the end
    assert stats["policy_lag_sum"] > 0 and model.policy_lag() >= 0 and 0 <= model.idle_fraction() <= 1
    model.save(tmp_path / "model.zip")
    again = AsyncQTransformer.load(tmp_path / "model.zip", env=env)
    assert again.stats["transitions"] == steps and again.replay_ratio == pytest.approx(0.5)
    again.learn(200, reset_num_timesteps=False)
    assert again.num_timesteps >= steps + 200 and again.stats["transitions"] == again.num_timesteps
    buffered, received = again.replay_buffer.size(), again.stats["transitions"]
    with pytest.raises(KeyboardInterrupt):  # Ctrl-C: the learner stops, keeps what it received
        again.learn(1000, callback=Interrupt(at=again.num_timesteps + 100), reset_num_timesteps=False)
    assert again._requests == {} and again.stats["transitions"] == again.num_timesteps
    assert again.replay_buffer.size() - buffered == again.stats["transitions"] - received >= 100
    again.learn(100, reset_num_timesteps=False)  # and the same agents serve the next learn()
    assert again.stats["transitions"] == again.num_timesteps
    env.close()


def test_async_survives_a_killed_agent_and_counts_the_loss():
    env = RayVecEnv(constant_envs(2))
    env.seed(0)
    model = AsyncQTransformer("MlpPolicy", env, **TINY)
    model.learn(800, callback=KillAgent(at=300, index=0))
    stats = model.stats
    assert model.num_timesteps >= 800 and stats["transitions"] == model.replay_buffer.size()
    assert stats["restarts"] == env.restarts[0] == 1 and stats["episodes_lost"] == 1
    assert stats["transitions_lost"] == 20  # one episode of the fixed-length task
    env.close()


def test_a_slow_agent_does_not_stall_the_async_learner():
    # agent 0 sleeps 4 s an episode: far slower than agent 1 even when the CPUs are crowded (at 1 s, 37 against
    # 13 episodes with four processes on 2 cores)
    env = RayVecEnv(constant_envs(2, delays=[0.2, 0.0]))
    env.seed(0)
    model = AsyncQTransformer("MlpPolicy", env, **TINY)
    model.learn(1000)
    slow, fast = model.stats["agent_episodes"]
    assert fast >= 3 * max(slow, 1)  # the learner went on with the fast agent (in rounds: one episode each)
    assert model._n_updates == int(model.replay_ratio * (model.num_timesteps - TINY["learning_starts"]))
    env.close()


def test_apex_epsilons_and_bad_arguments():
    assert apex_epsilons(1) == [0.4]
    spread = apex_epsilons(4)
    assert (
        spread[0] == pytest.approx(0.4)
        and spread[-1] == pytest.approx(0.4**8)
        and sorted(spread, reverse=True) == spread
    )
    with pytest.raises(TypeError, match="needs its agents in a RayVecEnv"):
        AsyncQTransformer("MlpPolicy", DummyVecEnv([ConstantReward]))
    env = RayVecEnv(constant_envs(1))
    with pytest.raises(ValueError, match="actor_epsilons 'x'; choose one of"):
        AsyncQTransformer("MlpPolicy", env, actor_epsilons="x")
    with pytest.raises(ValueError, match="replay_ratio must be > 0"):
        AsyncQTransformer("MlpPolicy", env, replay_ratio=0)
    with pytest.raises(ValueError, match="action_repeat must be 1, got 2"):
        AsyncQTransformer("MlpPolicy", env, action_repeat=2)
    env.close()
    with pytest.raises(ValueError, match="Unknown backend 'mpi'"):
        make_agents("reach-v3", 2, backend="mpi")


def test_cli_async_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--task", "reach-v3", "--agents", "2", "--backend", "ray", "--async", "--timesteps", "600"]
    args += ["--eval-freq", "300", "--eval-episodes", "1", "--out", str(out), "--no-progress", "--hyperparams"]
    args += ["learning_starts=100", "batch_size=16", "policy_kwargs={'n_bins': 8, 'd_model': 16, 'n_heads': 2}"]
    assert main(args) == 0
    assert {"eval.csv", "config.json", "summary.json", "model.zip"} <= {p.name for p in out.iterdir()}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timesteps"] >= 600 and summary["episodes"] >= 1 and summary["episodes_lost"] == 0
    assert "policy_lag_updates" in summary and 0 <= summary["learner_idle_fraction"] <= 1
    assert main([*args[:8], "--timesteps", "1200", *args[10:]]) == 0  # resumed from the checkpoint
    assert json.loads((out / "summary.json").read_text())["timesteps"] >= 1200
    assert main(["train", "--async", "--out", str(tmp_path / "x")]) == 2
    assert "asynchronous agents need backend='ray'" in capsys.readouterr().err
