"""Unit tests of the algorithm: eq. 9 targets, losses, errors, logging, and a task only QT solves."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_qtransformer import QTransformer
from sb3_qtransformer.qtransformer.bins import actions_to_bins
from tests.conftest import SMALL, ContextualProduct


class TableQ(th.nn.Module):
    """Stand-in target network returning a fixed Q table of the next state, to check the loss code by hand."""

    def __init__(self, next_state: th.Tensor):
        super().__init__()
        self.next_state = next_state

    def first_dim_q_values(self, obs):
        return self.next_state


def make_model(**kwargs):
    return QTransformer("MlpPolicy", ContextualProduct(), **{**SMALL, **kwargs})


def test_targets_match_hand_computed_example():
    model = make_model(gamma=0.9)
    # batch 2, N = 2 dims, H = 2 heads, K = 3 bins
    same_state = th.tensor(
        [
            [[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[1.0, 5.0, 2.0], [3.0, 4.0, 9.0]]],
            [[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[-1.0, -2.0, -3.0], [-1.5, 0.0, -4.0]]],
        ]
    )
    next_state = th.tensor([[[2.0, 8.0, 1.0], [3.0, 6.0, 7.0]], [[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]])
    model.q_net_target = TableQ(next_state)
    rewards = th.tensor([[1.0], [2.0]])
    dones = th.tensor([[0.0], [1.0]])
    targets = model.compute_targets(same_state, None, rewards, dones, 0.9)
    # dim 1 target: max over bins of min over heads at dim 2 -> min([1,5,2],[3,4,9]) = [1,4,2] -> 4
    #               second sample: min([-1,-2,-3],[-1.5,0,-4]) = [-1.5,-2,-4] -> -1.5
    # dim 2 target: r + gamma * (1 - done) * max(min([2,8,1],[3,6,7])) = 1 + 0.9 * 6 = 6.4; done -> 2
    assert th.allclose(targets, th.tensor([[4.0, 6.4], [-1.5, 2.0]]))


def test_n_step_discounts_and_truncation_bootstrap():
    model = make_model()
    model.q_net_target = TableQ(th.tensor([[[10.0, 0.0]]]))
    # discount from SB3's n-step buffer (gamma**n); dones=0 for a truncated step keeps the bootstrap
    discounts = th.tensor([[0.5]])
    targets = model.compute_targets(th.zeros(1, 2, 1, 2), None, th.ones(1, 1), th.zeros(1, 1), discounts)
    assert targets[0, 1].item() == pytest.approx(1.0 + 0.5 * 10.0)


def test_conservative_term_is_eq_7_and_weighted_by_eta():
    """The loss is the TD loss plus eta times eq. 7, logsumexp over bins minus the dataset bin's Q."""
    model = make_model(eta=0.5)
    model.learn(120)
    replay_data = model.replay_buffer.sample(8)
    loss, td_loss, conservative, q_taken = model._losses(replay_data)
    q_values = model.q_net(replay_data.observations, actions_to_bins(replay_data.actions, model.n_bins))
    expected = (th.logsumexp(q_values, dim=-1) - q_taken).mean()
    assert conservative.item() == pytest.approx(expected.item(), rel=1e-5)
    assert loss.item() == pytest.approx(td_loss.item() + 0.5 * expected.item(), rel=1e-5)
    assert make_model()._losses(replay_data)[2] is None  # eta = 0: not computed


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"td_loss": "l1"}, ValueError, "mse"),
        ({"policy_kwargs": {"n_bins": 1}}, ValueError, "n_bins"),
        ({"eta": -1.0}, ValueError, "eta"),
        ({"reward_scale": 0.0}, ValueError, "reward_scale"),
    ],
)
def test_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        QTransformer("MlpPolicy", "Pendulum-v1", **kwargs)


def test_discrete_action_space_is_refused():
    with pytest.raises(TypeError, match="continuous Box action space"):
        QTransformer("MlpPolicy", "CartPole-v1")


def test_unbounded_box_is_refused():
    class Unbounded(ContextualProduct):
        action_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    with pytest.raises(ValueError, match="bounded"):
        QTransformer("MlpPolicy", Unbounded())


def test_nan_reward_is_named():
    class NaNReward(ContextualProduct):
        def step(self, action):
            obs, _, terminated, truncated, info = super().step(action)
            return obs, float("nan"), terminated, truncated, info

    model = QTransformer("MlpPolicy", NaNReward(), **SMALL)
    with pytest.raises(ValueError, match="NaN or infinite reward"):
        model.learn(100)


@pytest.mark.parametrize("td_loss", ["mse", "huber"])
@pytest.mark.parametrize("eta", [0.0, 0.1])
def test_logger_keys(td_loss, eta, tmp_path):
    model = make_model(td_loss=td_loss, eta=eta)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(120, log_interval=1)
    keys = set(model.logger.name_to_value)
    lines = (tmp_path / "progress.csv").read_text().splitlines()
    header = set(lines[0].split(","))
    for key in [
        "train/loss",
        "train/td_loss",
        "train/q_mean",
        "train/learning_rate",
        "rollout/exploration_rate",
    ]:
        assert key in keys | header
    assert ("train/conservative_loss" in keys | header) == (eta > 0)  # logged when in the loss
    assert "rollout/success_rate" not in header  # infos carry no is_success here


def test_success_rate_logged_when_infos_carry_it(tmp_path):
    class WithSuccess(ContextualProduct):
        def step(self, action):
            obs, reward, terminated, truncated, _info = super().step(action)
            return obs, reward, terminated, truncated, {"is_success": reward > 0}

    model = QTransformer("MlpPolicy", WithSuccess(), **SMALL)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(120, log_interval=1)
    assert "rollout/success_rate" in (tmp_path / "progress.csv").read_text().splitlines()[0]


def test_exploration_rate_decays_linearly():
    model = make_model(exploration_initial_eps=1.0, exploration_final_eps=0.1, exploration_fraction=0.5)
    model.learn(100)
    assert model.exploration_rate == pytest.approx(0.1)
    model._current_progress_remaining = 0.75  # 25% of training: halfway through the decay
    model._on_step()
    assert model.exploration_rate == pytest.approx(0.55)


def test_deterministic_predict_never_explores():
    model = make_model()
    model.exploration_rate = 1.0
    obs = np.array([[1.0], [-1.0]] * 8, np.float32)
    greedy = model.predict(obs, deterministic=True)[0]
    for _ in range(5):
        assert np.array_equal(model.predict(obs, deterministic=True)[0], greedy)
    explored = np.concatenate([model.predict(obs, deterministic=False)[0] for _ in range(5)])
    assert len(np.unique(explored, axis=0)) > 2
    # random actions are bin centres too
    centres = (2 * np.arange(16) + 1) / 16 - 1
    assert np.isin(np.round(explored, 5), np.round(centres, 5)).all()


def test_solves_contextual_task_that_needs_autoregression():
    """Reward c * a1 * a2: an independent per-dimension maximiser scores 0 in expectation."""
    env = ContextualProduct()
    model = QTransformer(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        learning_starts=200,
        batch_size=64,
        exploration_fraction=0.3,
        policy_kwargs={"n_bins": 4, "d_model": 32, "n_heads": 2, "net_arch": [32]},
        seed=0,
    )
    model.learn(2500)
    for context in (-1.0, 1.0):
        action, _ = model.predict(np.array([context], np.float32), deterministic=True)
        assert context * action[0] * action[1] == pytest.approx(0.5625)  # best corner: bins at +-0.75
    # the chosen second dimension flips with the first: Q of dim 2 given a1 = +-0.75
    with th.no_grad():
        obs = th.tensor([[1.0], [1.0]])
        q = model.q_net(obs, th.tensor([[3, 0], [0, 0]]))[:, 1].amin(dim=1)  # (2, K)
    assert q[0].argmax().item() == 3 and q[1].argmax().item() == 0


def test_solves_contextual_task_with_default_256_bins():
    """The same task at QTransformer's defaults (256 bins): the sign of a2 must follow c and a1."""
    model = QTransformer("MlpPolicy", ContextualProduct(), learning_starts=200, seed=0)
    assert model.n_bins == 256
    model.learn(3000)  # seeds 0-3 pass at reward_scale=0.1 (seed 0 fails at 2000 steps)
    for context in (-1.0, 1.0):
        action, _ = model.predict(np.array([context], np.float32), deterministic=True)
        assert context * action[0] * action[1] > 0.5  # a blind guess of the signs averages 0
    with th.no_grad():  # dim 2's best bin switches side with the first dimension's bin
        obs = th.tensor([[1.0], [1.0]])
        q = model.q_net(obs, th.tensor([[255, 0], [0, 0]]))[:, 1].amin(dim=1)  # (2, K)
    assert q[0].argmax().item() >= 128 > q[1].argmax().item()


# --- action_repeat: each chosen action played for k env steps, stored as one decision ----------------
class StepCounter(gym.Env):
    """obs = the step count t, reward = t + 1 at step t, episode over after ``length`` steps (terminated or
    truncated); it records the actions it was given."""

    observation_space = gym.spaces.Box(0, 100, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (2,), np.float32)

    def __init__(self, length: int = 5, truncate: bool = False):
        self.length, self.truncate, self.t, self.played = length, truncate, 0, []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.played.append(np.array(action))
        self.t += 1
        over = self.t >= self.length
        return np.array([self.t], np.float32), float(self.t), over and not self.truncate, over and self.truncate, {}


def test_action_repeat_stores_decisions_with_summed_rewards():
    env = StepCounter(length=5)
    model = QTransformer("MlpPolicy", env, action_repeat=2, n_steps=1, **{**SMALL, "learning_starts": 1000})
    model.learn(10)  # two episodes of 5 steps: decisions at t = 0, 2, 4 (cut short by the end)
    assert model.num_timesteps == 10  # timesteps count env steps
    buffer = model.replay_buffer
    n = buffer.size()
    assert n == 6
    assert buffer.observations[:n, 0, 0].tolist() == [0, 2, 4, 0, 2, 4]
    assert buffer.next_observations[:n, 0, 0].tolist() == [2, 4, 5, 2, 4, 5]
    assert buffer.rewards[:n, 0].tolist() == [1 + 2, 3 + 4, 5, 3, 7, 5]
    assert buffer.dones[:n, 0].tolist() == [0, 0, 1, 0, 0, 1]
    played = np.array(env.unwrapped.played)  # the env saw each action twice, except at an episode's end
    for first, second in ((0, 1), (2, 3), (5, 6), (7, 8)):
        assert np.array_equal(played[first], played[second])
    assert not np.array_equal(played[1], played[2]) and not np.array_equal(played[4], played[5])
    stored = model.policy.unscale_action(buffer.actions[:n, 0])
    assert np.allclose(stored, played[[0, 2, 4, 5, 7, 9]])


def test_action_repeat_keeps_each_envs_decisions_consecutive():
    from stable_baselines3.common.vec_env import DummyVecEnv

    # episodes of 3 and 4 steps: the first env completes decisions at other steps than the second
    env = DummyVecEnv([lambda: StepCounter(length=3, truncate=True), lambda: StepCounter(length=4, truncate=True)])
    model = QTransformer("MlpPolicy", env, action_repeat=2, n_steps=1, **{**SMALL, "learning_starts": 1000})
    model.learn(24)  # 12 steps each: env 0 makes 3 episodes of 2 decisions (6), env 1 3 episodes of 2 (6)
    buffer, n = model.replay_buffer, model.replay_buffer.size()
    assert n == 6
    assert buffer.observations[:n, 0, 0].tolist() == [0, 2] * 3
    assert buffer.next_observations[:n, 0, 0].tolist() == [2, 3] * 3
    assert buffer.observations[:n, 1, 0].tolist() == [0, 2] * 3
    assert buffer.next_observations[:n, 1, 0].tolist() == [2, 4] * 3
    assert buffer.timeouts[:n, 0].tolist() == [0, 1] * 3  # truncation is kept for the bootstrap


def test_action_repeat_1_stores_every_step():
    model = QTransformer("MlpPolicy", StepCounter(length=5), action_repeat=1, n_steps=1, **SMALL)
    model.learn(10)
    assert model.replay_buffer.size() == 10
    assert model.replay_buffer.rewards[:10, 0].tolist() == [1, 2, 3, 4, 5] * 2


@pytest.mark.parametrize("action_repeat", [0, 1.5])
def test_action_repeat_must_be_a_positive_integer(action_repeat):
    with pytest.raises(ValueError, match="action_repeat"):
        make_model(action_repeat=action_repeat)


def test_action_repeat_decides_once_per_decision(monkeypatch):
    """Between decisions no forward pass is made; predict itself decides every step."""
    model = QTransformer("MlpPolicy", StepCounter(length=100), action_repeat=4, **{**SMALL, "learning_starts": 0})
    calls = []
    predict = model.predict
    monkeypatch.setattr(model, "predict", lambda *args, **kwargs: calls.append(1) or predict(*args, **kwargs))
    model.learn(40)
    assert len(calls) == 10
    obs = np.zeros(1, np.float32)
    model.exploration_rate = 0.0
    assert model.predict(obs, deterministic=True)[0].shape == (2,)


def test_action_repeat_stores_the_original_obs_and_rewards_under_vec_normalize():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env = VecNormalize(DummyVecEnv([lambda: StepCounter(length=5)]))
    model = QTransformer("MlpPolicy", env, n_steps=1, **{**SMALL, "learning_starts": 1000})
    assert model.action_repeat == 2  # the default
    model.learn(5)
    buffer, n = model.replay_buffer, model.replay_buffer.size()
    assert buffer.observations[:n, 0, 0].tolist() == [0, 2, 4]
    assert buffer.next_observations[:n, 0, 0].tolist() == [2, 4, 5]
    assert buffer.rewards[:n, 0].tolist() == [3, 7, 5]


def test_gradient_clipping_bounds_the_step_of_the_online_network():
    policy_kwargs = {**SMALL["policy_kwargs"], "optimizer_class": th.optim.SGD}
    model = make_model(learning_rate=1.0, max_grad_norm=1e-3, policy_kwargs=policy_kwargs)
    model.learn(SMALL["learning_starts"])  # a buffer, no update yet
    before = [p.detach().clone() for p in model.q_net.parameters()]
    model.train(1, SMALL["batch_size"])
    step = th.cat([(p.detach() - b).flatten() for p, b in zip(model.q_net.parameters(), before, strict=True)])
    assert 0 < step.norm() <= 1e-3 * 1.0001  # SGD with lr 1: the step is the clipped gradient


@pytest.mark.parametrize("interval", [1, 3])
def test_target_network_follows_eq_10_every_interval_updates(interval):
    model = make_model(tau=0.25, target_update_interval=interval)
    model.learn(SMALL["learning_starts"])  # a buffer, no update yet
    for _ in range(2 * interval):
        target = [p.detach().clone() for p in model.q_net_target.parameters()]
        model.train(1, SMALL["batch_size"])
        online = list(model.q_net.parameters())
        updated = [0.75 * t + 0.25 * o for t, o in zip(target, online, strict=True)]
        expected = target if model._n_updates % interval else updated
        for got, want in zip(model.q_net_target.parameters(), expected, strict=True):
            th.testing.assert_close(got.detach(), want.detach())


def test_import_leaves_the_compiler_and_extras_unloaded():
    """Every CLI call, subprocess agent and Ray actor imports the package: the compiler (seconds) waits for a
    compile, and the extras (Optuna, Ray, plots, the zoo) wait for the commands that use them."""
    modules = ("torch._dynamo", "torch._inductor", "optuna", "ray", "matplotlib", "pandas", "rliable", "rl_zoo3")
    code = (
        "import sys, sb3_qtransformer, sb3_qtransformer.cli, sb3_qtransformer.training, sb3_qtransformer.agents; "
        f"print([m for m in {modules!r} if m in sys.modules])"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"
