"""SB3's own algorithm checks (test_run, test_save_load, test_predict, test_deterministic,
test_train_eval_mode, test_tensorboard), parametrized over QTransformer."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_qtransformer import QTransformer
from sb3_qtransformer.qtransformer.buffers import ReturnReplayBuffer
from tests.conftest import SMALL

ALGOS = [QTransformer]


@pytest.mark.parametrize("model_class", ALGOS)
@pytest.mark.parametrize("env_id", ["Pendulum-v1", "MountainCarContinuous-v0"])
def test_run(model_class, env_id):
    model = model_class("MlpPolicy", env_id, **SMALL, seed=0)
    before = [p.detach().clone() for p in model.q_net.parameters()]
    model.learn(200)
    assert model.num_timesteps >= 200 and model._n_updates > 0
    assert any(not th.equal(b, p) for b, p in zip(before, model.q_net.parameters(), strict=True))  # it learned


@pytest.mark.parametrize(("train_freq", "per_rollout"), [(4, 4), ((4, "step"), 4), ((1, "episode"), 200)])
def test_train_freq(train_freq, per_rollout):
    """gradient_steps=-1: after each rollout past learning_starts, one update per env step it collected."""
    model = QTransformer("MlpPolicy", "Pendulum-v1", train_freq=train_freq, gradient_steps=-1, action_repeat=1, **SMALL)
    model.learn(250)
    assert model._n_updates > 0 and model._n_updates % per_rollout == 0  # Pendulum's episodes: 200 steps
    assert model._n_updates <= model.num_timesteps - SMALL["learning_starts"] + per_rollout


@pytest.mark.parametrize("train_freq", [(1, "epoch"), "4", [4, "step"]])
def test_bad_train_freq(train_freq):
    with pytest.raises(ValueError):
        QTransformer("MlpPolicy", "Pendulum-v1", train_freq=train_freq)


@pytest.mark.parametrize("gradient_steps", [1, -1])
def test_multi_env_n_updates(gradient_steps):
    n_envs = 4
    env = make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0)
    model = QTransformer("MlpPolicy", env, **{**SMALL, "learning_starts": 100}, gradient_steps=gradient_steps)
    model.learn(400)
    # train() runs after every vec step past learning_starts (steps 104, 108, ..., 400): 75 calls
    calls = (400 - 100) // n_envs
    expected = calls * (n_envs if gradient_steps == -1 else 1)
    assert model._n_updates == expected
    assert model.logger.name_to_value["train/n_updates"] == expected


def test_n_steps_uses_n_step_buffer():
    model = QTransformer("MlpPolicy", "Pendulum-v1", n_steps=3, action_repeat=1, gamma=0.9, **SMALL)
    assert isinstance(model.replay_buffer, ReturnReplayBuffer) and model.replay_buffer.n_steps == 3
    model.learn(120)
    discounts = model.replay_buffer.sample(64).discounts.flatten()  # gamma**3; gamma or gamma**2 where cut short
    assert all(any(abs(d - 0.9**k) < 1e-5 for k in (1, 2, 3)) for d in discounts.tolist())
    assert (discounts - 0.9**3).abs().lt(1e-5).float().mean() > 0.9  # only the newest 2 of 120 rows are cut


def params_of(model):
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def test_save_load(tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = QTransformer("MlpPolicy", env, **SMALL, seed=1)
    before = params_of(model)
    model.learn(200)
    after = params_of(model)
    assert any(not th.allclose(before[k], after[k]) for k in before), "learning changed no parameter"

    observations = env.observation_space.sample()[None].repeat(5, axis=0)
    actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "qt.zip")
    del model

    for device in ["cpu", "auto"]:
        loaded = QTransformer.load(tmp_path / "qt.zip", env=env, device=device)
        assert loaded.device.type == get_device(device).type
        for key, value in params_of(loaded).items():
            assert th.allclose(value.cpu(), after[key].cpu()), key
        assert np.allclose(loaded.predict(observations, deterministic=True)[0], actions)
        assert loaded.n_bins == SMALL["policy_kwargs"]["n_bins"]
    loaded.learn(100, reset_num_timesteps=False)  # learning goes on after load
    loaded.set_env(make_vec_env("Pendulum-v1", n_envs=2))
    assert loaded.get_env().num_envs == 2


def test_replay_buffer_save_load(tmp_path):
    model = QTransformer("MlpPolicy", "Pendulum-v1", **SMALL)
    model.learn(150)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    size = model.replay_buffer.size()
    fresh = QTransformer("MlpPolicy", "Pendulum-v1", **SMALL)
    fresh.load_replay_buffer(tmp_path / "buffer.pkl")
    assert fresh.replay_buffer.size() == size
    assert np.allclose(fresh.replay_buffer.actions, model.replay_buffer.actions)


def test_policy_save_load(tmp_path):
    from sb3_qtransformer import QTransformerPolicy

    model = QTransformer("MlpPolicy", "Pendulum-v1", **SMALL)
    model.learn(100)
    obs = model.observation_space.sample()
    model.policy.save(tmp_path / "policy.pkl")
    policy = QTransformerPolicy.load(tmp_path / "policy.pkl")
    assert np.allclose(policy.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("n_envs", [1, 3])
def test_predict_shapes(n_envs):
    env = make_vec_env("Pendulum-v1", n_envs=n_envs)
    model = QTransformer("MlpPolicy", env, **SMALL)
    obs = env.reset()
    action, _ = model.predict(obs)
    assert action.shape == (n_envs, 1)
    assert all(env.action_space.contains(a) for a in action)
    single, _ = model.predict(env.observation_space.sample(), deterministic=True)
    assert single.shape == (1,) and env.action_space.contains(single)


def test_predict_full_exploration():
    model = QTransformer("MlpPolicy", "Pendulum-v1", **SMALL)
    model.exploration_rate = 1.0
    obs = np.zeros((200, 3), np.float32)
    actions, _ = model.predict(obs)
    assert actions.shape == (200, 1)
    assert len(np.unique(actions)) > 8  # random bins, not the greedy one
    assert model.action_space.low <= actions.min() and actions.max() <= model.action_space.high


def test_actions_scaled_to_env_bounds():
    class Wide(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        action_space = gym.spaces.Box(np.array([0.0, -10.0], np.float32), np.array([4.0, 10.0], np.float32))

    model = QTransformer("MlpPolicy", Wide(), **SMALL)
    model.exploration_rate = 1.0
    actions = model.predict(np.zeros((500, 2), np.float32))[0]
    assert actions[:, 0].min() >= 0.0 and actions[:, 0].max() <= 4.0
    assert actions[:, 1].min() < -8.0 and actions[:, 1].max() > 8.0


def test_deterministic_training():
    results = []
    for _ in range(2):
        model = QTransformer("MlpPolicy", "Pendulum-v1", **SMALL, seed=42)
        model.learn(200)
        obs = np.ones((4, 3), np.float32)
        results.append((params_of(model), model.predict(obs, deterministic=True)[0]))
    (params_a, actions_a), (params_b, actions_b) = results
    assert all(th.equal(params_a[k], params_b[k]) for k in params_a)
    assert np.array_equal(actions_a, actions_b)


def test_train_eval_mode():
    model = QTransformer(
        "MlpPolicy", "Pendulum-v1", **{**SMALL, "policy_kwargs": {**SMALL["policy_kwargs"], "dropout": 0.5}}
    )
    model.policy.set_training_mode(True)
    assert model.q_net.training and not model.q_net_target.training
    obs = np.ones((8, 3), np.float32)
    actions = model.predict(obs, deterministic=True)[0]
    assert not model.q_net.training  # predict switches to eval mode: dropout off, repeatable
    assert np.array_equal(model.predict(obs, deterministic=True)[0], actions)


def test_tensorboard(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = QTransformer("MlpPolicy", "Pendulum-v1", **SMALL, tensorboard_log=str(tmp_path))
    model.learn(200, log_interval=1)
    (run,) = tmp_path.iterdir()
    assert run.name == "QTransformer_1"
    events = EventAccumulator(str(run))
    events.Reload()
    assert {"train/loss", "train/td_loss", "train/q_mean", "rollout/exploration_rate"} <= set(events.Tags()["scalars"])


def test_dummy_vec_env_of_metaworld():
    from sb3_qtransformer.agents import make_agents

    env = make_agents("door-unlock-v3", 2, vec_env_cls=DummyVecEnv)
    model = QTransformer("MlpPolicy", env, **SMALL)
    model.learn(120)
    assert model.replay_buffer.observations.shape[1:] == (2, 39)
