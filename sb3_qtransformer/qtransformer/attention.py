"""Causal self-attention over an action's few tokens (T = action dimensions: 4 for MetaWorld).

PyTorch's CPU kernel for ``scaled_dot_product_attention`` is built for long sequences: in bf16 over T = 4
its forward and backward take several times longer than the product written out and compiled into one
loop (the paper's network, 8 heads of 16 at batch 512: 23 ms against 7 ms; docs/benchmarks.md). So
bf16 attention on CPU runs that compiled product (in fp32 inside); everything else, and everything after a
failed compile (or with ``use_compiled = False``), runs SDPA. Its dropout mask is drawn outside the
compiled graph (:mod:`.dropout`): inductor's in-graph RNG added 78% to its time at batch 512.
"""

import functools
import warnings
from collections.abc import Callable

import torch as th
import torch.nn.functional as F

from sb3_qtransformer.qtransformer.dropout import keep_mask


def written_out_attention(
    q: th.Tensor, k: th.Tensor, v: th.Tensor, keep: th.Tensor | None = None, scale: float = 1.0
) -> th.Tensor:
    """``softmax(q k^T / sqrt(d) + causal mask) v`` for (B, heads, T, d) inputs, computed in fp32.

    ``keep`` (B, heads, T, T) and ``scale``: a dropout mask on the weights (:func:`.dropout.keep_mask`).
    """
    seq, dtype = q.shape[-2], q.dtype
    q, k, v = q.float(), k.float(), v.float()
    scores = (q.unsqueeze(-2) * k.unsqueeze(-3)).sum(-1) * q.shape[-1] ** -0.5  # (B, heads, T, T)
    future = th.ones(seq, seq, dtype=th.bool, device=q.device).triu(1)
    weights = scores.masked_fill(future, float("-inf")).softmax(dim=-1)
    if keep is not None:
        weights = weights * keep * scale
    return (weights.unsqueeze(-1) * v.unsqueeze(-3)).sum(-2).to(dtype)  # (B, heads, T, d)


@functools.cache
def compiled_attention() -> Callable[..., th.Tensor]:
    """``written_out_attention`` under ``torch.compile``, one static graph per input shape (dynamic shapes halve
    the gain). Made at its first use: importing the compiler takes seconds, which no import should pay."""
    return th.compile(written_out_attention, dynamic=False)


use_compiled = True  # False: SDPA everywhere (set after a failed compile)


def causal_attention(q: th.Tensor, k: th.Tensor, v: th.Tensor, dropout_p: float = 0.0) -> th.Tensor:
    """Causal attention of (B, heads, T, d) tensors: the compiled written-out product for bf16 on CPU, else SDPA."""
    global use_compiled
    if use_compiled and q.dtype == th.bfloat16 and q.device.type == "cpu":
        # inside a compiled loss or decode, the written-out product joins that graph (Dynamo inlines a nested
        # compile anyway, and warns when it traces through the cache of compiled_attention)
        attend = written_out_attention if th.compiler.is_compiling() else compiled_attention()
        try:
            if dropout_p > 0:
                return attend(q, k, v, *keep_mask((*q.shape[:-1], q.shape[-2]), dropout_p, q.device))
            return attend(q, k, v)
        except Exception as error:  # no C++ toolchain, an unsupported op, ...: SDPA from now on
            warnings.warn(
                f"causal_attention: torch.compile failed ({type(error).__name__}: {error}); using SDPA",
                stacklevel=2,
            )
            use_compiled = False
    return F.scaled_dot_product_attention(q, k, v, dropout_p=dropout_p, is_causal=True)
