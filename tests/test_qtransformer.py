"""Unit tests of the algorithm: eq. 9 targets, losses, errors, logging, and a task only QT solves."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise

from sb3_qtransformer import QTransformer
from tests.conftest import SMALL, ContextualProduct


class TableQ(th.nn.Module):
    """Stand-in target network returning fixed Q tables, to check the loss code by hand."""

    def __init__(self, same_state: th.Tensor, next_state: th.Tensor):
        super().__init__()
        self.same_state, self.next_state = same_state, next_state

    def forward(self, obs, action_bins):
        return self.same_state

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
    model.q_net_target = TableQ(same_state, next_state)
    rewards = th.tensor([[1.0], [2.0]])
    dones = th.tensor([[0.0], [1.0]])
    targets = model.compute_targets(None, th.zeros(2, 2, dtype=th.long), None, rewards, dones, 0.9)
    # dim 1 target: max over bins of min over heads at dim 2 -> min([1,5,2],[3,4,9]) = [1,4,2] -> 4
    #               second sample: min([-1,-2,-3],[-1.5,0,-4]) = [-1.5,-2,-4] -> -1.5
    # dim 2 target: r + gamma * (1 - done) * max(min([2,8,1],[3,6,7])) = 1 + 0.9 * 6 = 6.4; done -> 2
    assert th.allclose(targets, th.tensor([[4.0, 6.4], [-1.5, 2.0]]))


def test_advantage_learning_widens_the_gap_by_hand():
    model = make_model(gamma=0.9, advantage_learning=0.5)
    same_state = th.tensor([[[[1.0, 4.0], [2.0, 3.0]], [[0.0, 6.0], [1.0, 5.0]]]])  # (B=1, N=2, H=2, K=2)
    model.q_net_target = TableQ(same_state, th.tensor([[[2.0, 0.0], [2.0, 1.0]]]))
    bins = th.tensor([[0, 0]])  # the dataset took bin 0 in both dimensions
    targets = model.compute_targets(None, bins, None, th.ones(1, 1), th.zeros(1, 1), 0.9)
    # plain targets (eq. 9): dim 1: max(min([0, 6], [1, 5])) = 5; dim 2: 1 + 0.9 * max(min([2, 0], [2, 1])) = 2.8
    # gaps, min over heads: dim 1: max([1, 3]) - 1 = 2; dim 2: max([0, 5]) - 0 = 5
    assert targets[0].tolist() == pytest.approx([5.0 - 0.5 * 2.0, 2.8 - 0.5 * 5.0])
    model.advantage_learning = 0.0
    assert model.compute_targets(None, bins, None, th.ones(1, 1), th.zeros(1, 1), 0.9)[0].tolist() == pytest.approx(
        [5.0, 2.8]
    )


def test_n_step_discounts_and_truncation_bootstrap():
    model = make_model()
    model.q_net_target = TableQ(th.zeros(1, 2, 1, 2), th.tensor([[[10.0, 0.0]]]))
    # discount from SB3's n-step buffer (gamma**n); dones=0 for a truncated step keeps the bootstrap
    discounts = th.tensor([[0.5]])
    targets = model.compute_targets(None, th.zeros(1, 2, dtype=th.long), None, th.ones(1, 1), th.zeros(1, 1), discounts)
    assert targets[0, 1].item() == pytest.approx(1.0 + 0.5 * 10.0)


def test_conservative_terms():
    q = th.tensor([[[[1.0, 2.0, 3.0]]]])  # (B=1, N=1, H=1, K=3)
    bins = th.tensor([[2]])
    q_taken = q[..., 2]
    cql = make_model(regularizer="cql").conservative_loss(q, bins, q_taken)
    assert cql.item() == pytest.approx(np.log(np.exp([1, 2, 3]).sum()) - 3.0, rel=1e-5)
    min_value = make_model(
        regularizer="min_value", min_q_value=1.0, policy_kwargs={**SMALL["policy_kwargs"], "n_bins": 3}
    )
    # non-dataset bins 1 and 2 pushed towards 1: ((1-1)^2 + (2-1)^2) / 2
    assert min_value.conservative_loss(q, bins, q_taken).item() == pytest.approx(0.5)
    assert make_model(regularizer="none").conservative_loss(q, bins, q_taken).item() == 0.0


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"td_loss": "l1"}, ValueError, "mse"),
        ({"regularizer": "cqll"}, ValueError, "min_value"),
        ({"policy_kwargs": {"n_bins": 1}}, ValueError, "n_bins"),
        ({"policy_kwargs": {"dueling": True, "advantage_scale": 0.0}}, ValueError, "advantage_scale"),
        ({"eta": -1.0}, ValueError, "eta"),
        ({"advantage_learning": 1.0}, ValueError, "advantage_learning"),
        ({"action_noise": -0.1}, ValueError, "action_noise"),
    ],
)
def test_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        QTransformer("MlpPolicy", "Pendulum-v1", **kwargs)


def test_action_noise_sigma():
    """A float action_noise is Gaussian noise of that sigma on each dimension, 0 is none."""
    env = ContextualProduct()
    noise = QTransformer("MlpPolicy", env, action_noise=0.2).action_noise
    assert isinstance(noise, NormalActionNoise)
    samples = np.stack([noise() for _ in range(2000)])
    assert samples.shape == (2000, *env.action_space.shape)
    assert samples.std(axis=0) == pytest.approx([0.2, 0.2], rel=0.1)
    assert QTransformer("MlpPolicy", env, action_noise=0.0).action_noise is None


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
@pytest.mark.parametrize("regularizer", ["cql", "min_value", "none"])
def test_logger_keys(td_loss, regularizer, tmp_path):
    model = make_model(td_loss=td_loss, regularizer=regularizer, eta=0.1)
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
    assert ("train/conservative_loss" in keys | header) == (regularizer != "none")  # logged when in the loss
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


def run_lengths(actions: np.ndarray) -> np.ndarray:
    """Lengths of the runs of identical consecutive actions."""
    changes = np.flatnonzero(np.any(actions[1:] != actions[:-1], axis=1)) + 1
    return np.diff(np.concatenate([[0], changes, [len(actions)]]))


@pytest.mark.parametrize("ez_greedy", [None, 2.0])
def test_ez_greedy_holds_each_random_action_for_a_zeta_duration(ez_greedy):
    env = gym.make("Pendulum-v1")
    kwargs = {**SMALL, "learning_starts": 0, "policy_kwargs": {**SMALL["policy_kwargs"], "n_bins": 256}}
    model = QTransformer("MlpPolicy", env, ez_greedy=ez_greedy, action_repeat=1, seed=0, **kwargs)
    model.learn(1)  # sets up the env and _last_obs
    model.exploration_rate = 1.0  # every step explores: each run of one action is one hold
    np.random.seed(0)
    actions = np.concatenate([model._sample_action(0, None, 1)[0] for _ in range(3000)])
    lengths = run_lengths(actions)
    if ez_greedy is None:  # epsilon-greedy: a new random action every step (256 bins: rare repeats by chance)
        assert lengths.mean() < 1.05
        return
    # zeta(2): P(n = 1) = 1 / zeta(2) = 6 / pi^2, P(n = 2) a quarter of that; the cap at 100 steps
    assert abs((lengths == 1).mean() - 6 / np.pi**2) < 0.05 and abs((lengths == 2).mean() - 1.5 / np.pi**2) < 0.04
    assert lengths.max() <= 100 and 2.5 < lengths.mean() < 5
    model._store_transition(model.replay_buffer, actions[-1:], model._last_obs, np.zeros(1), np.ones(1, bool), [{}])
    assert model._hold_left[0] == 0  # an episode's end ends the hold


def test_ez_greedy_learns_with_several_envs_and_survives_save_load(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env

    model = QTransformer("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=3), ez_greedy=2.0, **SMALL)
    model.learn(300)
    assert model._hold_left.shape == (3,) and model.replay_buffer.size() == 50  # 100 steps, 50 decisions each
    model.save(tmp_path / "model")
    loaded = QTransformer.load(tmp_path / "model", env=make_vec_env("Pendulum-v1", n_envs=2))
    assert loaded.ez_greedy == 2.0 and loaded._hold_left is None  # holds are rollout state, not saved
    loaded.learn(100)
    assert loaded._hold_left.shape == (2,)


def test_ez_greedy_needs_a_zeta_exponent_above_1():
    with pytest.raises(ValueError, match="ez_greedy"):
        make_model(ez_greedy=1.0)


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
        policy_kwargs={"n_bins": 4, "d_model": 32, "n_heads": 2, "state_net_arch": [32]},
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


# --- the double backup (double Q-learning over the twin heads) -------------------------------------
def test_double_targets_match_hand_computed_example():
    same_state = th.tensor([[[[0.0, 0.0], [0.0, 0.0]], [[1.0, 5.0], [2.0, 0.0]]]])  # (B=1, N=2, H=2, K=2)
    next_state = th.tensor([[[4.0, 1.0], [0.0, 3.0]]])  # (B=1, H=2, K=2)
    args = (None, th.zeros(1, 2, dtype=th.long), None, th.ones(1, 1), th.zeros(1, 1), 0.9)
    double, plain = make_model(gamma=0.9, backup="double"), make_model(gamma=0.9)
    double.q_net_target = plain.q_net_target = TableQ(same_state, next_state)
    # dim 1: head 0 picks bin 1 (5), head 1 values it at 0; head 1 picks bin 0 (2), head 0 values it at 1
    #        -> min(0, 1) = 0, where eq. 9's max over min([1, 5], [2, 0]) = [1, 0] gives 1
    # dim 2: head 0 picks bin 0, head 1 values it at 0; head 1 picks bin 1, head 0 values it at 1 -> 1 + 0.9 * 0
    assert double.compute_targets(*args)[0].tolist() == pytest.approx([0.0, 1.0])
    assert plain.compute_targets(*args)[0].tolist() == pytest.approx([1.0, 1.0 + 0.9 * 1.0])


def test_double_backup_needs_twin_heads():
    with pytest.raises(ValueError, match="n_q_heads"):
        QTransformer("MlpPolicy", "Pendulum-v1", backup="double", policy_kwargs={"n_q_heads": 1})


# --- the soft backup (soft Q-learning over bins) ---------------------------------------------------
def soft_model(**kwargs):
    return make_model(backup="soft", exploration_initial_eps=0.0, exploration_final_eps=0.0, **kwargs)


def test_soft_targets_match_hand_computed_example():
    model = soft_model(gamma=0.9)
    same_state = th.tensor([[[[0.0, 0.0], [0.0, 0.0]], [[1.0, 3.0], [2.0, 5.0]]]])  # (B=1, N=2, H=2, K=2)
    next_state = th.tensor([[[0.0, 2.0], [1.0, 4.0]]])  # (B=1, H=2, K=2)
    model.q_net_target = TableQ(same_state, next_state)
    alpha = th.tensor(0.5)
    args = (None, th.zeros(1, 2, dtype=th.long), None, th.ones(1, 1), th.zeros(1, 1), 0.9)
    targets = model.compute_targets(*args, temperature=alpha)
    # dim 1: 0.5 * log(exp(1 / 0.5) + exp(3 / 0.5)) over min([1, 3], [2, 5]) = [1, 3]
    # dim 2: 1 + 0.9 * 0.5 * log(exp(0 / 0.5) + exp(2 / 0.5)) over min([0, 2], [1, 4]) = [0, 2]
    expected = [0.5 * np.log(np.exp(2.0) + np.exp(6.0)), 1.0 + 0.9 * 0.5 * np.log(1.0 + np.exp(4.0))]
    assert targets[0].tolist() == pytest.approx(expected, rel=1e-5)
    # as alpha vanishes the soft backup becomes eq. 9's max: [3, 1 + 0.9 * 2]
    assert model.compute_targets(*args, temperature=th.tensor(1e-4))[0].tolist() == pytest.approx([3.0, 2.8])


def test_soft_actions_are_sampled_from_the_softmax():
    """Non-deterministic actions follow softmax(Q / alpha): alpha -> 0 is greedy, a huge alpha uniform."""
    obs = np.ones((256, 1), np.float32)
    greedy = soft_model(ent_coef=1e-9).predict(obs, deterministic=True)[0]
    assert len(np.unique(greedy, axis=0)) == 1
    cold = soft_model(ent_coef=1e-9)
    assert np.array_equal(cold.predict(obs)[0], cold.predict(obs, deterministic=True)[0])
    hot = soft_model(ent_coef=1e9)
    sampled = hot.predict(obs)[0]  # 16 bins per dimension, uniform: all of them show up in 256 draws
    assert all(len(np.unique(sampled[:, dim])) == 16 for dim in range(2))
    assert len(np.unique(hot.predict(obs, deterministic=True)[0], axis=0)) == 1


@pytest.mark.parametrize(("target_entropy", "grows"), [(np.log(16) - 0.01, True), (0.05, False)])
def test_learned_ent_coef_moves_towards_target_entropy(target_entropy, grows, tmp_path):
    model = soft_model(target_entropy=target_entropy, ent_coef="auto_0.1")
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(300, log_interval=1)
    alpha = model._alpha().item()
    assert (alpha > 0.1) if grows else (alpha < 0.1)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"train/ent_coef", "train/entropy"} <= set(header)


def test_soft_backup_save_and_load(tmp_path):
    model = soft_model(ent_coef="auto_0.5")
    model.learn(120)
    model.save(tmp_path / "soft.zip")
    loaded = QTransformer.load(tmp_path / "soft.zip")
    assert loaded.backup == "soft"
    assert loaded._alpha().item() == pytest.approx(model._alpha().item())
    assert loaded.ent_coef_optimizer.param_groups[0]["params"][0] is loaded.log_ent_coef
    fixed = soft_model(ent_coef=0.3)
    fixed.save(tmp_path / "fixed.zip")
    assert QTransformer.load(tmp_path / "fixed.zip")._alpha().item() == pytest.approx(0.3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"backup": "hard"}, "soft"),
        ({"backup": "soft", "ent_coef": -1.0}, "ent_coef"),
        ({"backup": "soft", "ent_coef": "auto_x"}, "ent_coef"),
        ({"backup": "soft", "ent_coef": "aut"}, "ent_coef"),
        ({"backup": "soft", "target_entropy": "high"}, "target_entropy"),
    ],
)
def test_bad_soft_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        QTransformer("MlpPolicy", "Pendulum-v1", **kwargs)


@pytest.mark.parametrize("backup", ["soft", "double"])
def test_other_backups_solve_contextual_task_with_256_bins(backup):
    """With the soft or the double backup the greedy policy still gets the sign of a2 from c and a1 (256 bins).

    At the default ``reward_scale=0.1``, in 2,000 steps, the soft backup fails on seeds 0-2 (likely: its learned
    alpha starts at 1 against Q-values of order 0.1) and the double on seed 0, so this task keeps its rewards unscaled.
    """
    model = QTransformer(
        "MlpPolicy",
        ContextualProduct(),
        backup=backup,
        reward_scale=1.0,
        learning_starts=200,
        exploration_final_eps=0.0,
        seed=0,
    )
    model.learn(2000)
    for context in (-1.0, 1.0):
        action, _ = model.predict(np.array([context], np.float32), deterministic=True)
        assert context * action[0] * action[1] > 0.5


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


def test_a_model_saved_before_action_repeat_loads_with_repeat_1(tmp_path):
    import json
    import zipfile

    model = make_model()
    model.save(tmp_path / "new.zip")
    assert QTransformer.load(tmp_path / "new.zip").action_repeat == 2
    with zipfile.ZipFile(tmp_path / "new.zip") as new, zipfile.ZipFile(tmp_path / "old.zip", "w") as old:
        for item in new.infolist():
            content = new.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                del data["action_repeat"]
                content = json.dumps(data).encode()
            old.writestr(item, content)
    assert QTransformer.load(tmp_path / "old.zip").action_repeat == 1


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
