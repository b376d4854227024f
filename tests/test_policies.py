import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_qtransformer import QTransformer
from sb3_qtransformer.qtransformer import attention, dropout
from sb3_qtransformer.qtransformer.bins import actions_to_bins, bins_to_actions
from sb3_qtransformer.qtransformer.precision import BF16_MIN_DECODE_BATCH


@pytest.mark.parametrize("n_bins", [2, 3, 16, 256])
def test_bins_round_trip(n_bins):
    bins = th.arange(n_bins).repeat(3, 1)  # (3, K)
    assert th.equal(actions_to_bins(bins_to_actions(bins, n_bins), n_bins), bins)
    # every action in [-1, 1] lands in the bin whose centre is within half a bin width
    actions = th.linspace(-1, 1, 1001).unsqueeze(1)
    centres = bins_to_actions(actions_to_bins(actions, n_bins), n_bins)
    assert (centres - actions).abs().max() <= 1.0 / n_bins + 1e-6
    assert actions_to_bins(th.tensor([[-1.0, 1.0]]), n_bins).tolist() == [[0, n_bins - 1]]


def test_bin_centres_are_uniform():
    assert bins_to_actions(th.arange(4)[None], 4).tolist() == [[-0.75, -0.25, 0.25, 0.75]]


@pytest.mark.parametrize(
    "policy_kwargs",
    [
        {},
        {"n_layers": 2, "n_q_heads": 1},
        {"n_q_heads": 5},
        {"bin_basis": None},
    ],
)
def test_incremental_argmax_equals_full_recompute(policy_kwargs):
    space = gym.spaces.Box(-1, 1, (5,), np.float32)
    obs_space = gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)

    class Env(gym.Env):
        observation_space, action_space = obs_space, space

    # fp32: the cache's exactness (bf16 teacher forcing and the fp32 decode of small batches round apart)
    model = QTransformer("MlpPolicy", Env(), policy_kwargs={"n_bins": 32, "precision": "fp32", **policy_kwargs}, seed=3)
    q_net = model.q_net
    # random weights give many distinct argmaxes
    obs = th.randn(64, 7)
    incremental = q_net.greedy_bins(obs)
    chosen = th.zeros(64, 5, dtype=th.long)
    with th.no_grad():
        for dim in range(5):
            q = q_net(obs, chosen)[:, dim]  # full forward pass over the whole prefix, (B, H, K)
            chosen[:, dim] = q.amin(dim=1).argmax(dim=1)
    assert th.equal(incremental, chosen)
    assert len(th.unique(chosen[:, 1:], dim=0)) > 1  # the second and later dims really vary


@pytest.mark.parametrize("n_q_heads", [0, 2.5])
def test_n_q_heads_must_be_a_positive_integer(n_q_heads):
    with pytest.raises(ValueError, match=r"n_q_heads must be an integer >= 1"):
        QTransformer("MlpPolicy", "Pendulum-v1", policy_kwargs={"n_q_heads": n_q_heads})


def test_q_values_depend_only_on_previous_dims():
    space = gym.spaces.Box(-1, 1, (3,), np.float32)

    class Env(gym.Env):
        observation_space, action_space = gym.spaces.Box(-1, 1, (4,), np.float32), space

    q_net = QTransformer("MlpPolicy", Env(), policy_kwargs={"n_bins": 8}, seed=0).q_net
    obs = th.randn(2, 4)
    bins = th.tensor([[1, 2, 3], [1, 2, 3]])
    changed = bins.clone()
    changed[:, 1] = 7
    with th.no_grad():
        q, q_changed = q_net(obs, bins), q_net(obs, changed)
    assert q.shape == (2, 3, 2, 8)  # (B, N, H, K)
    assert th.allclose(q[:, :2], q_changed[:, :2])  # dims 1-2 do not see a2
    assert not th.allclose(q[:, 2], q_changed[:, 2])  # dim 3 does
    assert th.allclose(q_net.first_dim_q_values(obs), q[:, 0], atol=1e-6)


@pytest.mark.parametrize("bin_basis", [32, None])
def test_training_q_values_equal_forward_with_same_gradients(bin_basis):
    space = gym.spaces.Box(-1, 1, (4,), np.float32)

    class Env(gym.Env):
        observation_space, action_space = gym.spaces.Box(-1, 1, (6,), np.float32), space

    policy_kwargs = {"bin_basis": bin_basis, "precision": "fp32"}
    q_net = QTransformer("MlpPolicy", Env(), policy_kwargs=policy_kwargs, seed=1).q_net
    obs, bins = th.randn(16, 6), th.randint(0, 256, (16, 4))
    reference = q_net(obs, bins)  # (B, N, H, K)
    reference_taken = reference.gather(3, bins[:, :, None, None].expand(-1, -1, 2, 1)).squeeze(3)
    reference_grads = th.autograd.grad(reference_taken.square().sum(), list(q_net.parameters()), allow_unused=True)
    taken, q_values = q_net.taken_and_all_q_values(obs, bins)
    assert th.allclose(taken, reference_taken, atol=1e-4) and th.allclose(q_values, reference.detach(), atol=1e-4)
    assert q_values.requires_grad == (bin_basis is None)  # the basis path builds all bins without a graph
    grads = th.autograd.grad(taken.square().sum(), list(q_net.parameters()), allow_unused=True)
    for grad, reference_grad in zip(grads, reference_grads, strict=True):
        assert (grad is None) == (reference_grad is None)
        if grad is not None:
            assert th.allclose(grad, reference_grad, atol=1e-4, rtol=1e-3)


class _SmallEnv(gym.Env):
    observation_space = gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (3,), np.float32)


def test_compiled_decode_equals_eager_and_survives_save(tmp_path):
    compiled = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs={"n_bins": 32, "compile_decode": True}, seed=1)
    obs = th.randn(5, 7)
    with th.inference_mode():
        eager = compiled.q_net._greedy_bins(obs)
    assert th.equal(compiled.q_net.greedy_bins(obs), eager)
    with th.no_grad():  # an optimizer step changes the weights in place: the compiled graph must see it
        for parameter in compiled.q_net.parameters():
            parameter.add_(th.randn_like(parameter))
    with th.inference_mode():
        updated = compiled.q_net._greedy_bins(obs)
    assert not th.equal(updated, eager) and th.equal(compiled.q_net.greedy_bins(obs), updated)
    compiled.save(tmp_path / "m.zip")
    assert QTransformer.load(tmp_path / "m.zip").q_net.compile_decode


@pytest.mark.parametrize("batch", [2, BF16_MIN_DECODE_BATCH])
def test_compiled_decode_of_a_wide_network_traces_no_cached_hardware_probe(batch):
    # width 128 under "auto" asks bf16_supported; torch.compile warned on tracing it when it was a functools.cache
    model = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs={"n_bins": 32, "d_model": 128, "compile_decode": True})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.q_net.greedy_bins(th.randn(batch, 7))
    assert not [w for w in caught if "lru_cache" in str(w.message)]


def test_compile_failure_falls_back_to_eager(monkeypatch):
    def broken_compile(fn, **kwargs):
        def run(*args):
            raise RuntimeError("no C++ compiler")

        return run

    monkeypatch.setattr(th, "compile", broken_compile)
    model = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs={"n_bins": 32, "compile_decode": True}, seed=1)
    obs = th.randn(4, 7)
    with pytest.warns(UserWarning, match="torch.compile failed .*no C\\+\\+ compiler.*decoding eagerly"):
        bins = model.q_net.greedy_bins(obs)
    with th.inference_mode():
        assert th.equal(bins, model.q_net._greedy_bins(obs))
    assert not model.q_net.compile_decode  # eager from now on


def test_the_lone_state_token_gives_the_first_dimension_of_the_full_sequence():
    # the targets' first dimension runs the state token alone (attention weight 1, no product): the same Q-values
    kwargs = {"n_bins": 32, "n_layers": 2, "precision": "fp32"}  # fp32: equal, not equal to bf16 rounding
    q_net = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs=kwargs, seed=2).q_net
    q_net.set_training_mode(False)
    obs = th.randn(6, 7)
    with th.no_grad():
        _, all_bins = q_net.taken_and_all_q_values(obs, th.randint(0, 32, (6, 3)))  # (B, N, H, K)
        th.testing.assert_close(q_net.first_dim_q_values(obs), all_bins[:, 0])


@pytest.mark.parametrize("p", [0.1, 0.5])
def test_keep_mask_drops_p_in_every_lane_of_a_random_word(p):
    th.manual_seed(0)
    keep, scale = dropout.keep_mask((1000, 400), p)
    assert keep.dtype == th.bool and scale == pytest.approx(1 / (1 - p), rel=1e-4)
    dropped = (~keep).view(-1, 4).double()  # column j: lane j of each int64 word
    assert dropped.mean(0).sub(p).abs().max() < 0.005  # 100k draws a lane: 0.005 is over 3 standard errors
    lanes = th.corrcoef(dropped.T)
    assert (lanes - th.eye(4, dtype=th.float64)).abs().max() < 0.02  # the lanes are independent
    assert (keep * scale).double().mean().item() == pytest.approx(1.0, abs=0.01)  # unbiased
    th.manual_seed(0)
    assert th.equal(dropout.keep_mask((1000, 400), p)[0], keep)  # follows torch's seed


def test_mask_dropout_keeps_dtype_and_gradient_and_is_off_outside_training():
    x = th.randn(64, 32, dtype=th.bfloat16, requires_grad=True)
    th.manual_seed(1)
    y = dropout.mask_dropout(x, 0.2)
    th.manual_seed(1)
    keep, scale = dropout.keep_mask((64, 32), 0.2)
    assert y.dtype == th.bfloat16
    th.testing.assert_close(y, (x.float() * keep * scale).bfloat16())
    y.float().sum().backward()
    th.testing.assert_close(x.grad, (keep * scale).bfloat16())
    assert dropout.mask_dropout(x, 0.2, training=False) is x
    assert not dropout.mask_dropout(x, 1.0).any()  # p = 1: F.dropout's zeros


def _qkv(dtype=th.float32, seed=0):
    generator = th.Generator().manual_seed(seed)
    return [th.randn(3, 2, 4, 8, generator=generator).to(dtype).requires_grad_() for _ in range(3)]  # (B, heads, T, d)


def test_written_out_attention_equals_sdpa_in_value_and_gradient():
    written, reference = _qkv(), _qkv()
    out = attention.written_out_attention(*written)
    expected = th.nn.functional.scaled_dot_product_attention(*reference, is_causal=True)
    th.testing.assert_close(out, expected)
    weights = th.randn_like(out)
    (out * weights).sum().backward()
    (expected * weights).sum().backward()
    for mine, theirs in zip(written, reference, strict=True):
        th.testing.assert_close(mine.grad, theirs.grad)
    keep, scale = dropout.keep_mask((3, 2, 4, 4), 0.5)
    dropped = attention.written_out_attention(*_qkv(), keep, scale)
    assert not th.allclose(dropped, out)


def test_bf16_attention_on_cpu_is_the_compiled_product_and_matches_fp32():
    q, k, v = _qkv(th.bfloat16)
    out = attention.causal_attention(q, k, v)
    assert out.dtype == th.bfloat16 and attention.use_compiled
    expected = th.nn.functional.scaled_dot_product_attention(q.float(), k.float(), v.float(), is_causal=True)
    th.testing.assert_close(out.float(), expected, atol=2e-2, rtol=2e-2)  # bf16 rounding of the output only
    out.float().sum().backward()
    assert all(t.grad is not None and t.grad.isfinite().all() for t in (q, k, v))


def test_bf16_training_runs_its_attention_through_the_compiled_product(monkeypatch):
    shapes = []

    def recording(q, k, v, keep=None, scale=1.0):  # stands in for the compiled product: runs eagerly, records the call
        shapes.append((tuple(q.shape), q.dtype, None if keep is None else (tuple(keep.shape), round(1 - 1 / scale, 4))))
        return attention.written_out_attention(q, k, v, keep, scale)

    monkeypatch.setattr(attention, "compiled_attention", lambda: recording)
    kwargs = {"n_bins": 32, "d_model": 64, "precision": "bf16", "dropout": 0.1}
    q_net = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs=kwargs, seed=1).q_net
    q_net.set_training_mode(True)
    q_taken, _ = q_net.taken_and_all_q_values(th.randn(8, 7), th.randint(0, 32, (8, 3)))
    q_taken.sum().backward()
    # (batch, heads, state + 2 action tokens, 64 / 2), and a dropout mask on the (3, 3) weights with p = 0.1
    assert shapes == [((8, 2, 3, 32), th.bfloat16, ((8, 2, 3, 3), 0.1))]
    q_net.set_training_mode(False)
    q_net.taken_and_all_q_values(th.randn(8, 7), th.randint(0, 32, (8, 3)))
    assert shapes[1:] == [((8, 2, 3, 32), th.bfloat16, None)]  # no dropout outside training


def test_bf16_attention_inside_a_compiled_loss_joins_its_graph_without_a_cache_warning():
    # the compiled loss and decode trace causal_attention: it must not trace through compiled_attention's cache
    q, k, v = (t.detach() for t in _qkv(th.bfloat16))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = th.compile(attention.causal_attention, dynamic=False)(q, k, v)
    assert not [w for w in caught if "lru_cache" in str(w.message)]
    th.testing.assert_close(out, attention.written_out_attention(q, k, v))


def test_attention_compile_failure_falls_back_to_sdpa(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no C++ compiler")

    monkeypatch.setattr(attention, "compiled_attention", lambda: broken)
    monkeypatch.setattr(attention, "use_compiled", True)
    q, k, v = _qkv(th.bfloat16)
    with pytest.warns(UserWarning, match="torch.compile failed .*no C\\+\\+ compiler.*using SDPA"):
        out = attention.causal_attention(q, k, v)
    assert not attention.use_compiled  # SDPA from now on
    th.testing.assert_close(out, th.nn.functional.scaled_dot_product_attention(q, k, v, is_causal=True))


def test_adam_is_fused_by_default_and_user_choices_stand():
    assert QTransformer("MlpPolicy", _SmallEnv()).policy.optimizer.defaults["fused"]
    looped = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs={"optimizer_kwargs": {"foreach": False}})
    assert not looped.policy.optimizer.defaults["fused"] and looped.policy.optimizer.defaults["foreach"] is False
    sgd = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs={"optimizer_class": th.optim.SGD})
    assert "fused" not in sgd.policy.optimizer_kwargs and not sgd.policy.optimizer.defaults.get("fused")


def test_compile_decode_auto_compiles_a_batch_size_after_its_eager_decodes(monkeypatch):
    import sb3_qtransformer.qtransformer.policies as policies

    compiled_calls = []

    def recording_compile(fn, **kwargs):  # stands in for torch.compile: runs eagerly, records each call
        def run(obs):
            compiled_calls.append(len(obs))
            return fn(obs)

        return run

    monkeypatch.setattr(policies, "COMPILE_DECODE_AFTER", 3)
    monkeypatch.setattr(th, "compile", recording_compile)
    model = QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs={"n_bins": 32}, seed=1)
    assert model.q_net.compile_decode == "auto"
    one, four = th.randn(1, 7), th.randn(4, 7)
    for _ in range(3):
        model.q_net.greedy_bins(one)
        model.q_net.greedy_bins(four)
    assert compiled_calls == []  # 3 eager decodes of each batch size
    bins = model.q_net.greedy_bins(one)
    assert compiled_calls == [1]  # the 4th of batch 1 is compiled, batch 4 not yet
    with th.inference_mode():
        assert th.equal(bins, model.q_net._greedy_bins(one))
    model.q_net.greedy_bins(four)
    assert compiled_calls == [1, 4]
    with pytest.raises(ValueError, match="compile_decode must be True, False or 'auto'"):
        QTransformer("MlpPolicy", _SmallEnv(), policy_kwargs={"compile_decode": "yes"})


def test_fused_adam_updates_like_the_loop():
    def trained(optimizer_kwargs):
        model = QTransformer(
            "MlpPolicy",
            _SmallEnv(),
            seed=3,
            policy_kwargs={"n_bins": 16, "optimizer_kwargs": {"eps": 1e-5, "weight_decay": 1e-6, **optimizer_kwargs}},
        )
        before = th.cat([p.detach().flatten() for p in model.q_net.parameters()])
        th.manual_seed(0)
        for _ in range(5):  # the same fixed gradients for both
            for parameter in model.q_net.parameters():
                parameter.grad = th.randn_like(parameter)
            model.policy.optimizer.step()
        return before, th.cat([p.detach().flatten() for p in model.q_net.parameters()])

    (start, fused), (_, loop) = trained({}), trained({"fused": False})
    assert (fused - start).abs().max() > 1e-3  # 5 steps of 3e-4 moved the weights
    assert th.allclose(fused, loop, rtol=0, atol=1e-6)  # the same steps, up to rounding
