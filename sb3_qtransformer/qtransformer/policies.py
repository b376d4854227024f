"""Policies for Q-Transformer: the causal transformer Q-network and the SB3 policy.

Shapes in comments use B = batch, N = action dimensions, K = bins per dimension,
H = Q-heads (2: twin heads), D = ``d_model``.
"""

import warnings
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_qtransformer.qtransformer.bins import bins_to_actions, rbf_basis
from sb3_qtransformer.qtransformer.layers import KVCache, TransformerBlock
from sb3_qtransformer.qtransformer.precision import BF16_MIN_DECODE_BATCH, autocast, check_precision, uses_bf16

# compile_decode="auto": eager decodes of one batch size before it is compiled. On the 2-core CPU here the
# compile takes 9 s (30 s with a cold inductor cache) and saves 0.5-0.7 ms per decode at batch 1, so it
# pays back 15k-60k decodes later: runs of 20k steps or fewer never compile.
COMPILE_DECODE_AFTER = 20_000


def batch_size(obs: PyTorchObs) -> int:
    """Number of observations in a (dict) batch."""
    return len(next(iter(obs.values()))) if isinstance(obs, dict) else len(obs)


def true_false_or(name: str, value: bool | str, word: str) -> bool | str:
    """An option that is True, False or one ``word`` (``compile_decode="auto"``)."""
    if isinstance(value, str) and value == word:
        return word
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be True, False or {word!r}, got {value!r}")


def fused_if_supported(optimizer_class: type[th.optim.Optimizer], kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with ``fused=True`` for Adam/AdamW unless the user chose ``fused`` or ``foreach``.

    The fused step updates all parameters in one kernel: about 4x faster than the per-tensor loop
    on CPU for this network's 44 small tensors (docs/benchmarks.md).
    """
    if optimizer_class in (th.optim.Adam, th.optim.AdamW) and not {"fused", "foreach"} & kwargs.keys():
        return {**kwargs, "fused": True}
    return kwargs


class QTransformerNetwork(BasePolicy):
    """Causal transformer over [state token, tokens of action dimensions 1..N-1].

    The output at position i holds the Q-values of every bin of dimension i+1 given the state and
    the bins of dimensions 1..i (eq. 9 of the paper, Q-Transformer's autoregressive Q-function).

    :param observation_space: Observation space
    :param action_space: bounded Box action space
    :param features_extractor: SB3 features extractor for the state
    :param features_dim: its output size
    :param n_bins: bins per action dimension
    :param d_model: token width
    :param n_layers: transformer blocks
    :param n_heads: attention heads
    :param ff_mult: width of the block MLP, as a multiple of ``d_model``
    :param dropout: dropout in attention and MLP
    :param net_arch: hidden sizes of the MLP from features to the state token
    :param n_q_heads: Q-heads on the shared body: 1, 2 (twin heads) or more (an ensemble); their minimum is used
    :param bin_basis: ``None``: one output and one input embedding per bin (Q-Transformer); M: M smooth
        basis functions per dimension, interpolated across the bins (``rbf_basis``) for both the Q-values
        and the action tokens, so neighbouring bins share what they learn
    :param precision: "auto" (bf16 autocast where the hardware runs it fast), "bf16" or "fp32"
    :param compile_decode: ``torch.compile`` the greedy decode (one graph for all dimensions; eager if
        compiling fails): ``True``: on the first call for each batch size; ``"auto"``: once a batch size has
        been decoded ``COMPILE_DECODE_AFTER`` times eagerly, so only long runs pay the compile; ``False``: never
    :param normalize_images: as in SB3
    """

    action_space: spaces.Box

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        n_bins: int = 256,
        d_model: int = 64,
        n_layers: int = 1,
        n_heads: int = 2,
        ff_mult: int = 2,
        dropout: float = 0.0,
        net_arch: list[int] | None = None,
        n_q_heads: int = 2,
        bin_basis: int | None = 32,
        precision: str = "auto",
        compile_decode: bool | str = "auto",
        normalize_images: bool = True,
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.precision = check_precision(precision)
        self.compile_decode = true_false_or("compile_decode", compile_decode, "auto")
        self._compiled_decode: Any = None
        self._eager_decodes: dict[int, int] = {}  # batch size -> eager greedy decodes so far ("auto")
        self.n_dims = int(np.prod(action_space.shape))
        self.n_bins = n_bins
        self.n_q_heads = n_q_heads
        self.bin_basis = bin_basis if bin_basis is not None and bin_basis < n_bins else None
        net_arch = [256] if net_arch is None else net_arch

        self.state_encoder = nn.Sequential(*create_mlp(features_dim, d_model, net_arch, nn.ReLU))
        # One embedding table per previous action dimension (of its K bins, or of its M basis functions)
        self.action_embedding = nn.Embedding(max(self.n_dims - 1, 1) * (self.bin_basis or n_bins), d_model)
        self.position_embedding = nn.Parameter(th.zeros(self.n_dims, d_model))
        nn.init.normal_(self.position_embedding, std=0.02)
        self.blocks = nn.ModuleList([TransformerBlock(d_model, n_heads, ff_mult, dropout) for _ in range(n_layers)])
        self.ln_final = nn.LayerNorm(d_model)
        n_outputs = n_bins if self.bin_basis is None else self.bin_basis
        self.q_head_layer = nn.Linear(d_model, n_q_heads * n_outputs)
        if self.bin_basis is not None:
            self.register_buffer("basis", rbf_basis(n_bins, self.bin_basis).T.contiguous(), persistent=False)  # (M, K)

    # --- building blocks ---------------------------------------------------------------------
    def state_token(self, obs: PyTorchObs) -> th.Tensor:
        """(B, 1, D): the encoded state at position 0."""
        features = self.extract_features(obs, self.features_extractor)
        return (self.state_encoder(features) + self.position_embedding[0]).unsqueeze(1)

    def action_tokens(self, bins: th.Tensor, first_dim: int = 0) -> th.Tensor:
        """(B, T, D): tokens of action dimensions ``first_dim..first_dim+T-1`` (0-based) for positions after them.

        With ``bin_basis`` a bin's embedding interpolates those of the basis functions, as its Q-value does.
        """
        n_tokens = bins.shape[1]
        dims = th.arange(first_dim, first_dim + n_tokens, device=bins.device)
        table = self.action_embedding.weight.unflatten(0, (max(self.n_dims - 1, 1), -1))[dims]  # (T, K or M, D)
        positions = self.position_embedding[first_dim + 1 : first_dim + 1 + n_tokens]  # (T, D)
        if self.bin_basis is None:
            return table[th.arange(n_tokens, device=bins.device), bins] + positions
        weights = self.basis.T[bins]  # (B, T, M): each bin's weights over the basis functions
        return th.einsum("btm,tmd->btd", weights, table) + positions

    def bf16(self) -> bool:
        """Whether the transformer body runs under bf16 autocast (the Q-head never does)."""
        return uses_bf16(self.precision, self.position_embedding.device, self.position_embedding.shape[1])

    def q_head(self, hidden: th.Tensor) -> th.Tensor:
        """(B, T, D) -> Q-values (B, T, H, K), in fp32."""
        out = self.q_head_layer(self.ln_final(hidden.float()))
        if self.bin_basis is None:
            return out.unflatten(-1, (self.n_q_heads, self.n_bins))
        # M coefficients per head, then the basis: fewer FLOPs than a K-wide head
        return out.unflatten(-1, (self.n_q_heads, -1)) @ self.basis  # (B, T, H, K)

    def _run_blocks(self, x: th.Tensor, kv_caches: KVCache | None = None) -> tuple[th.Tensor, KVCache]:
        new_caches = []
        for layer, block in enumerate(self.blocks):
            x, cache = block(x, None if kv_caches is None else kv_caches[layer])
            new_caches.append(cache)
        return x, new_caches

    # --- the three uses: teacher forcing, first dimension only, greedy decoding ---------------
    def forward(self, obs: PyTorchObs, action_bins: th.Tensor) -> th.Tensor:
        """Q-values of every dimension given the dataset's previous dimensions (teacher forcing).

        :param obs: observations (B, ...)
        :param action_bins: bins of the taken actions (B, N); the last one is not an input
        :return: Q-values (B, N, H, K)
        """
        return self.q_head(self._teacher_forced_hidden(obs, action_bins))

    def _teacher_forced_hidden(self, obs: PyTorchObs, action_bins: th.Tensor) -> th.Tensor:
        """(B, N, D): the blocks' output over [state token, tokens of the dataset's dims 1..N-1]."""
        with autocast(self.bf16(), self.position_embedding.device):
            tokens = th.cat([self.state_token(obs), self.action_tokens(action_bins[:, : self.n_dims - 1])], dim=1)
            hidden, _ = self._run_blocks(tokens)
        return hidden

    def taken_and_all_q_values(
        self, obs: PyTorchObs, action_bins: th.Tensor, grad_all_bins: bool = False
    ) -> tuple[th.Tensor, th.Tensor]:
        """Teacher forcing for training: Q of the dataset bins (B, N, H), and of every bin (B, N, H, K).

        With ``bin_basis``, the dataset bins' Q-values come straight from the basis coefficients, so the
        (B, N, H, K) tensor is built without gradients (it only gives targets) unless ``grad_all_bins``
        (a conservative term over all bins needs them). Same values as ``forward``, a smaller backward.
        """
        if self.bin_basis is None or grad_all_bins:
            q_values = self(obs, action_bins)  # (B, N, H, K)
            index = action_bins[:, :, None, None].expand(-1, -1, self.n_q_heads, 1)
            return q_values.gather(dim=3, index=index).squeeze(3), q_values
        hidden = self.ln_final(self._teacher_forced_hidden(obs, action_bins).float())  # (B, N, D)
        coefficients = self.q_head_layer(hidden).unflatten(-1, (self.n_q_heads, -1))  # (B, N, H, M)
        q_taken = (coefficients * self.basis.T[action_bins].unsqueeze(2)).sum(dim=-1)  # (B, N, H)
        with th.no_grad():
            q_values = coefficients @ self.basis  # (B, N, H, K)
        return q_taken, q_values

    def first_dim_q_values(self, obs: PyTorchObs) -> th.Tensor:
        """Q-values of dimension 1 only, (B, H, K): position 0 sees only the state token."""
        with autocast(self.bf16(), self.position_embedding.device):
            hidden, _ = self._run_blocks(self.state_token(obs))
        return self.q_head(hidden)[:, 0]

    def greedy_bins(self, obs: PyTorchObs) -> th.Tensor:
        """Autoregressive argmax (eq. 1) over the twin heads' minimum, one dimension at a time with a KV cache.

        :return: bins (B, N)
        """
        with th.inference_mode():
            if self._compiled_now(batch_size(obs)):
                return self._decode_compiled(obs)
            return self._greedy_bins(obs)

    def _compiled_now(self, batch: int) -> bool:
        """Whether this greedy decode runs compiled (``compile_decode``); counts eager ones under "auto"."""
        if self.compile_decode != "auto":
            return bool(self.compile_decode)
        self._eager_decodes[batch] = self._eager_decodes.get(batch, 0) + 1
        return self._eager_decodes[batch] > COMPILE_DECODE_AFTER

    def _decode_compiled(self, obs: PyTorchObs) -> th.Tensor:
        if self._compiled_decode is None:
            # cpp_wrapper: the compiled graph is called from C++, not Python (about 1.6x faster at batch 1 on CPU)
            self._compiled_decode = th.compile(self._greedy_bins, dynamic=False, options={"cpp_wrapper": True})
        try:
            return self._compiled_decode(obs)
        except Exception as error:  # no C++ toolchain, an unsupported op, ...: stay eager from now on
            warnings.warn(
                f"compile_decode: torch.compile failed ({type(error).__name__}: {error}); decoding eagerly",
                stacklevel=3,
            )
            self.compile_decode = False
            return self._greedy_bins(obs)

    def _greedy_bins(self, obs: PyTorchObs) -> th.Tensor:
        # one-token steps: casts cost more than they save, so small batches decode in fp32
        bf16 = batch_size(obs) >= BF16_MIN_DECODE_BATCH and self.bf16()
        device = self.position_embedding.device
        with autocast(bf16, device):
            tokens = self.state_token(obs)  # (B, 1, D)
        kv_caches: KVCache | None = None
        chosen = []
        for dim in range(self.n_dims):
            with autocast(bf16, device):
                hidden, kv_caches = self._run_blocks(tokens, kv_caches)
            best = self.q_head(hidden)[:, 0].amin(dim=1).argmax(dim=1)  # (B,): argmax over bins of min over heads
            chosen.append(best)
            if dim < self.n_dims - 1:
                tokens = self.action_tokens(best[:, None], dim)  # (B, 1, D)
        return th.stack(chosen, dim=1)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return bins_to_actions(self.greedy_bins(observation), self.n_bins)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            n_bins=self.n_bins,
            n_q_heads=self.n_q_heads,
            bin_basis=self.bin_basis,
            precision=self.precision,
            compile_decode=self.compile_decode,
        )
        return data


class QTransformerPolicy(BasePolicy):
    """Policy holding the online and the target Q-Transformer networks and the optimizer.

    Actions are produced in [-1, 1] (``squash_output=True``) and unscaled by ``predict``.

    :param observation_space: Observation space
    :param action_space: bounded Box action space
    :param lr_schedule: learning rate schedule
    :param n_bins: bins per action dimension (>= 2)
    :param d_model: token width
    :param n_layers: transformer blocks
    :param n_heads: attention heads
    :param ff_mult: block MLP width as a multiple of ``d_model``
    :param dropout: dropout rate
    :param net_arch: hidden sizes of the state-token MLP
    :param n_q_heads: Q-heads on the shared body, their minimum used: 1, 2 (twin heads, default) or more
    :param bin_basis: ``None`` (a Q-value per bin) or the number of smooth basis functions per dimension
    :param precision: "auto" (bf16 autocast for the transformer where the hardware runs it fast: AMX or
        AVX512-BF16 CPUs, CUDA GPUs with bf16), "bf16", or "fp32" (off)
    :param compile_decode: ``torch.compile`` the greedy decode (``predict``): about 3x faster at batch 1
        on CPU once compiled (1.6x SAC's latency, see docs/benchmarks.md), after a compile of 7-17 s per batch
        size. ``"auto"`` (default): compile a batch size after ``COMPILE_DECODE_AFTER`` eager decodes of it;
        ``True``: at once; ``False``: never
    :param features_extractor_class: SB3 features extractor class
    :param features_extractor_kwargs: its keyword arguments
    :param normalize_images: as in SB3
    :param optimizer_class: optimizer class
    :param optimizer_kwargs: optimizer keyword arguments, excluding the learning rate
    """

    q_net: QTransformerNetwork
    q_net_target: QTransformerNetwork

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        n_bins: int = 256,
        d_model: int = 64,
        n_layers: int = 1,
        n_heads: int = 2,
        ff_mult: int = 2,
        dropout: float = 0.0,
        net_arch: list[int] | None = None,
        n_q_heads: int = 2,
        bin_basis: int | None = 32,
        precision: str = "auto",
        compile_decode: bool | str = "auto",
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        if not isinstance(n_bins, (int, np.integer)) or n_bins < 2:
            raise ValueError(f"n_bins must be an integer >= 2, got {n_bins!r}")
        if bin_basis is not None and (int(bin_basis) != bin_basis or bin_basis < 2):
            raise ValueError(f"bin_basis must be None or an integer >= 2, got {bin_basis!r}")
        if not isinstance(n_q_heads, (int, np.integer)) or n_q_heads < 1:
            raise ValueError(f"n_q_heads must be an integer >= 1 (2: twin Q-heads), got {n_q_heads!r}")
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=normalize_images,
            squash_output=True,
        )
        self.n_bins = int(n_bins)
        self.net_args = {
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "n_bins": self.n_bins,
            "d_model": d_model,
            "n_layers": n_layers,
            "n_heads": n_heads,
            "ff_mult": ff_mult,
            "dropout": dropout,
            "net_arch": net_arch,
            "n_q_heads": n_q_heads,
            "bin_basis": bin_basis,
            "precision": check_precision(precision),
            "compile_decode": true_false_or("compile_decode", compile_decode, "auto"),
            "normalize_images": normalize_images,
        }
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.q_net = self.make_q_net()
        self.q_net_target = self.make_q_net()
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.q_net_target.set_training_mode(False)
        self.q_net_target.requires_grad_(False)
        optimizer_kwargs = fused_if_supported(self.optimizer_class, self.optimizer_kwargs)
        self.optimizer = self.optimizer_class(self.q_net.parameters(), lr=lr_schedule(1), **optimizer_kwargs)  # type: ignore[call-arg]

    def make_q_net(self) -> QTransformerNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return QTransformerNetwork(**net_args).to(self.device)

    def forward(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        """Greedy actions (exploration is the algorithm's, in ``QTransformer.predict``)."""
        return self.q_net._predict(obs, deterministic=True)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        net_args = {k: v for k, v in self.net_args.items() if k not in ("observation_space", "action_space")}
        data.update(
            lr_schedule=self._dummy_schedule,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            features_extractor_class=self.features_extractor_class,
            features_extractor_kwargs=self.features_extractor_kwargs,
            **net_args,
        )
        return data

    def set_training_mode(self, mode: bool) -> None:
        # predict() calls this on every step: skip walking the module tree when nothing changes
        if self.q_net.training != mode:
            self.q_net.set_training_mode(mode)
        self.training = mode


MlpPolicy = QTransformerPolicy
