"""Options added for learning and speed: smooth bin basis, within-step targets, reward scale,
Monte-Carlo return bound, bf16 precision; each checked by hand or against its plain counterpart."""

import numpy as np
import pytest
import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.qtransformer.bins import rbf_basis
from sb3_qtransformer.qtransformer.buffers import ReturnReplayBuffer, load_replay, save_replay
from sb3_qtransformer.qtransformer.precision import bf16_supported, uses_bf16
from tests.conftest import SMALL, SMALL_POLICY, ContextualProduct


def test_rbf_basis_rows_are_smooth_weights():
    basis = rbf_basis(256, 32)
    assert basis.shape == (256, 32) and th.allclose(basis.sum(dim=1), th.ones(256))
    # neighbouring bins weigh the basis functions almost alike; distant ones do not
    assert (basis[100] - basis[101]).abs().sum() < 0.1 < (basis[100] - basis[140]).abs().sum()


def test_basis_head_and_tokens_equal_their_explicit_form():
    model = QTransformer("MlpPolicy", ContextualProduct(), policy_kwargs={"n_bins": 64, "bin_basis": 8, "d_model": 16})
    net = model.q_net
    hidden = th.randn(300, 2, 16)  # many tokens: the folded head
    explicit = net.q_head_layer(net.ln_final(hidden)).unflatten(-1, (2, -1)) @ net.basis
    assert th.allclose(net.q_head(hidden), explicit, atol=1e-5)
    assert th.allclose(net.q_head(hidden[:3]), explicit[:3], atol=1e-5)  # few tokens: coefficients first
    bins = th.tensor([[5], [63]])
    table = net.action_embedding.weight  # (M, D) for the one previous dimension
    expected = net.basis.T[bins[:, 0]] @ table + net.position_embedding[1]
    assert th.allclose(net.action_tokens(bins)[:, 0], expected, atol=1e-6)


def test_bin_basis_defaults_and_errors():
    assert QTransformer("MlpPolicy", ContextualProduct()).q_net.bin_basis == 32
    assert QTransformer("MlpPolicy", ContextualProduct(), **SMALL).q_net.bin_basis is None  # 16 bins <= 32
    with pytest.raises(ValueError, match="bin_basis"):
        QTransformer("MlpPolicy", ContextualProduct(), policy_kwargs={"bin_basis": 1})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reward_scale": 0.0}, "reward_scale"),
        ({"policy_kwargs": {"precision": "fp16"}}, "bf16"),
    ],
)
def test_bad_options_name_the_choices(kwargs, match):
    with pytest.raises(ValueError, match=match):
        QTransformer("MlpPolicy", ContextualProduct(), **{**SMALL, **kwargs})


def test_same_step_targets_use_the_given_q_values():
    model = QTransformer("MlpPolicy", ContextualProduct(), **SMALL)
    same_step = th.zeros(1, 2, 2, 16)
    same_step[0, 1, :, 3] = 7.0  # dim 2's best bin is worth 7 under both heads
    targets = model.compute_targets(same_step, th.zeros(1, 1), th.ones(1, 1), th.ones(1, 1), 0.9)
    assert targets[0, 0].item() == pytest.approx(7.0) and targets[0, 1].item() == pytest.approx(1.0)


def test_reward_scale_scales_the_targets():
    def td_target(scale):
        """The last dimension's targets of one batch, as the loss computes them."""
        model = QTransformer("MlpPolicy", ContextualProduct(), reward_scale=scale, seed=0, **SMALL)
        model.learn(60)
        data = model.replay_buffer.sample(4)
        targets = []
        compute_targets = model.compute_targets
        model.compute_targets = lambda *args: targets.append(compute_targets(*args)) or targets[-1]
        model._losses(data)
        return targets[0][:, 1]

    np.random.seed(0)
    one = td_target(1.0)
    np.random.seed(0)
    half = td_target(0.5)
    # one-step episodes (done): the last dimension's target is the scaled reward alone
    assert th.allclose(half, 0.5 * one)


@pytest.mark.parametrize("n_steps", [1, 3])
def test_mc_returns_match_a_hand_computation(n_steps):
    model = QTransformer(
        "MlpPolicy", "Pendulum-v1", mc_return_bound=True, n_steps=n_steps, gamma=0.9, learning_starts=50,
        batch_size=8, policy_kwargs=SMALL_POLICY,
    )  # fmt: skip
    model.learn(450)  # Pendulum: 200-step episodes of 100 decisions (action_repeat 2): two ended, one under way
    buffer = model.replay_buffer
    assert isinstance(buffer, ReturnReplayBuffer) and buffer.gamma == 0.9 and buffer.n_steps == n_steps
    rewards, expected, running = buffer.rewards[:200, 0], np.zeros(200), 0.0
    for step in reversed(range(200)):
        running = rewards[step] + 0.9 * (0.0 if step in (99, 199) else running)
        expected[step] = running
    assert np.allclose(buffer.mc_returns[:200, 0], expected, atol=1e-3)
    assert np.isneginf(buffer.mc_returns[200:225, 0]).all()  # unfinished episode: no bound yet
    sample = buffer.sample(16)
    assert sample.mc_returns.shape == (16, 1)


def test_mc_return_bound_needs_a_buffer_that_stores_returns():
    from stable_baselines3.common.buffers import ReplayBuffer

    for buffer_args in (
        {"replay_buffer_class": ReplayBuffer},
        {"replay_buffer_class": ReturnReplayBuffer, "replay_buffer_kwargs": {"mc_returns": False}},
    ):
        with pytest.raises(ValueError, match="mc_return_bound=True needs the returns a ReturnReplayBuffer stores"):
            QTransformer("MlpPolicy", "Pendulum-v1", mc_return_bound=True, **buffer_args)
    model = QTransformer("MlpPolicy", "Pendulum-v1", mc_return_bound=True, replay_buffer_class=ReturnReplayBuffer)
    assert model.replay_buffer.mc_returns is not None  # a given ReturnReplayBuffer gets the returns


@pytest.mark.parametrize("mc_return_bound", [False, True])
def test_replay_round_trip_cuts_the_ongoing_episode(tmp_path, mc_return_bound):
    kwargs = dict(mc_return_bound=mc_return_bound, gamma=0.9, learning_starts=50, batch_size=8)
    kwargs["policy_kwargs"] = SMALL_POLICY
    model = QTransformer("MlpPolicy", "Pendulum-v1", **kwargs)
    model.learn(450)  # 225 decisions: two episodes of 100 ended, one under way
    saved = model.replay_buffer
    save_replay(saved, tmp_path / "replay.npz", model.num_timesteps)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replay.npz"]

    fresh = QTransformer("MlpPolicy", "Pendulum-v1", **kwargs)
    assert not load_replay(fresh.replay_buffer, tmp_path / "replay.npz", num_timesteps=449)  # another checkpoint
    assert fresh.replay_buffer.size() == 0
    assert load_replay(fresh.replay_buffer, tmp_path / "replay.npz", num_timesteps=model.num_timesteps)
    loaded = fresh.replay_buffer
    assert loaded.pos == saved.pos == 225 and not loaded.full
    for name in ("observations", "next_observations", "actions", "rewards"):
        assert np.array_equal(getattr(loaded, name)[:225], getattr(saved, name)[:225])
    # the episode under way ends at its last stored transition as a time-limit cut (bootstrapped)
    assert loaded.dones[224, 0] == 1 and loaded.timeouts[224, 0] and not saved.dones[224, 0]
    assert np.array_equal(loaded.dones[:224], saved.dones[:224])
    if mc_return_bound:  # its returns are filled in up to the cut
        rewards, running = saved.rewards[200:225, 0], 0.0
        for step in reversed(range(25)):
            running = rewards[step] + 0.9 * running
        assert np.isneginf(saved.mc_returns[200, 0]) and loaded.mc_returns[200, 0] == pytest.approx(running, abs=1e-3)
        assert np.array_equal(loaded.mc_returns[:200], saved.mc_returns[:200])
    fresh.learn(100, reset_num_timesteps=False)  # trains on it and goes on filling after it
    assert loaded.pos == 275


def test_bf16_precision_trains_with_fp32_q_values():
    assert not uses_bf16("fp32", th.device("cpu"), 128) and uses_bf16("bf16", th.device("cpu"), 16)
    assert not uses_bf16("auto", th.device("cpu"), 32)  # narrow networks: fp32 (faster)
    assert uses_bf16("auto", th.device("cpu"), 64) == bf16_supported("cpu")  # the default width: where it is fast
    model = QTransformer(
        "MlpPolicy", ContextualProduct(), seed=0, **{**SMALL, "policy_kwargs": {**SMALL_POLICY, "precision": "bf16"}}
    )
    model.learn(150)
    q = model.q_net(th.zeros(4, 1), th.zeros(4, 2, dtype=th.long))
    assert q.dtype == th.float32 and th.isfinite(q).all()
    assert all(p.dtype == th.float32 for p in model.q_net.parameters())
    # the fp32 and bf16 bodies agree to bf16's precision
    model.q_net.precision = "fp32"
    assert th.allclose(model.q_net(th.zeros(4, 1), th.zeros(4, 2, dtype=th.long)), q, rtol=0.05, atol=0.05)


def _losses_and_grads(model, batch):
    model.policy.optimizer.zero_grad()
    loss, td_loss, conservative_loss, _ = model._batch_losses(batch)
    loss.backward()
    return [loss, td_loss, conservative_loss], [p.grad.clone() for p in model.q_net.parameters()]


def test_compiled_update_equals_eager_and_survives_save(tmp_path):
    kwargs = dict(SMALL, eta=0.5, seed=3, policy_kwargs={**SMALL_POLICY, "precision": "fp32"})
    model = QTransformer("MlpPolicy", ContextualProduct(), compile_update=True, **kwargs)
    model.learn(120)  # 50 random steps, then an update per step: compiled at the first
    assert model._compiled_losses is not None and model.compile_update  # no fallback
    model.policy.set_training_mode(True)
    batch = model.replay_buffer.sample(32)
    compiled_losses, compiled_grads = _losses_and_grads(model, batch)
    model.compile_update = False
    eager_losses, eager_grads = _losses_and_grads(model, batch)
    for compiled, eager in zip(compiled_losses, eager_losses, strict=True):
        assert th.allclose(compiled, eager, rtol=1e-5, atol=1e-6)
    for compiled, eager in zip(compiled_grads, eager_grads, strict=True):
        assert th.allclose(compiled, eager, rtol=1e-4, atol=1e-6)
    model.compile_update = True
    model.save(tmp_path / "m.zip")
    loaded = QTransformer.load(tmp_path / "m.zip", env=ContextualProduct())
    assert loaded.compile_update and loaded._compiled_losses is None
    loaded.learn(20, reset_num_timesteps=False)  # compiles its own
    assert loaded._compiled_losses is not None


def test_failed_update_compile_trains_eagerly(monkeypatch):
    def broken_compile(fn, **kwargs):
        def raises(*args, **kw):
            raise RuntimeError("no C++ compiler")

        return raises

    monkeypatch.setattr(th, "compile", broken_compile)
    model = QTransformer("MlpPolicy", ContextualProduct(), compile_update=True, **SMALL)
    before = [p.detach().clone() for p in model.q_net.parameters()]
    with pytest.warns(UserWarning, match="compile_update: torch.compile failed .*no C\\+\\+ compiler.*eagerly"):
        model.learn(60)
    assert not model.compile_update  # eager from now on
    assert any(not th.equal(b, p) for b, p in zip(before, model.q_net.parameters(), strict=True))


@pytest.mark.parametrize("dropout, precision", [(0.0, "bf16"), (0.1, "bf16"), (0.0, "fp32")])
def test_auto_compiles_the_update_of_long_bf16_runs_without_dropout(monkeypatch, dropout, precision):
    from sb3_qtransformer.qtransformer import qtransformer

    policy_kwargs = {**SMALL_POLICY, "dropout": dropout, "precision": precision}
    model = QTransformer("MlpPolicy", ContextualProduct(), **{**SMALL, "policy_kwargs": policy_kwargs})
    assert model.compile_update == "auto"
    model.learn(100)  # 50 updates
    assert model._compiled_losses is None  # a short run: eager
    monkeypatch.setattr(qtransformer, "COMPILE_UPDATE_AFTER", 60)
    model.learn(30, reset_num_timesteps=False)
    compiles = dropout == 0 and precision == "bf16"  # fp32: the compile measured no gain
    assert (model._compiled_losses is not None) == compiles and model.compile_update == "auto"


def test_compile_update_must_be_true_false_or_auto():
    with pytest.raises(ValueError, match="compile_update must be True, False or 'auto'"):
        QTransformer("MlpPolicy", ContextualProduct(), compile_update="yes")
