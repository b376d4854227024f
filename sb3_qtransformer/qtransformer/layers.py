"""A compact GPT-style causal transformer block with an incremental (KV cache) path."""

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_qtransformer.qtransformer.attention import causal_attention
from sb3_qtransformer.qtransformer.dropout import mask_dropout

KVCache = list[tuple[th.Tensor, th.Tensor]]


class CausalSelfAttention(nn.Module):
    """Multi-head causal self-attention; ``kv_cache`` turns it into one incremental step."""

    def __init__(self, d_model: int, n_heads: int, dropout: float = 0.0):
        super().__init__()
        if d_model % n_heads != 0:
            raise ValueError(f"d_model ({d_model}) must be divisible by n_heads ({n_heads})")
        self.n_heads = n_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.dropout = dropout

    def forward(
        self, x: th.Tensor, kv_cache: tuple[th.Tensor, th.Tensor] | None = None
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        batch, seq, d_model = x.shape
        # (B, T, 3D) -> 3 x (B, heads, T, D / heads)
        q, k, v = self.qkv(x).view(batch, seq, 3, self.n_heads, d_model // self.n_heads).permute(2, 0, 3, 1, 4)
        if kv_cache is not None:
            # Incremental step: the new query sees every cached position and itself.
            k = th.cat([kv_cache[0], k], dim=2)
            v = th.cat([kv_cache[1], v], dim=2)
        dropout = self.dropout if self.training else 0.0
        if seq == 1 and kv_cache is None and not self.training:
            y = v  # a lone token attends only to itself, with weight 1 (the targets' first dimension)
        elif seq == 1 and not self.training:
            # One new query over the cache (greedy decoding): plain attention beats SDPA's overhead here
            weights = (q @ k.transpose(-2, -1)) * q.shape[-1] ** -0.5  # (B, heads, 1, T)
            y = weights.softmax(dim=-1) @ v
        elif kv_cache is None and seq > 1:
            y = causal_attention(q, k, v, dropout_p=dropout)
        else:  # one token in training (nothing to mask), or a step over a cache
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout)
        # contiguous: the lone token's y is a strided view of qkv's output, for which linear falls back to a
        # bmm against its weight expanded over the batch (B, D, D): 1.1 ms of a 24 ms update in one CPU profile
        y = y.transpose(1, 2).contiguous().view(batch, seq, d_model)  # (B, T, D)
        return self.proj(y), (k, v)


class TransformerBlock(nn.Module):
    """Pre-norm transformer block: ``x + attn(ln(x))`` then ``x + mlp(ln(x))`` (ReLU MLP)."""

    def __init__(self, d_model: int, n_heads: int, ff_mult: int = 4, dropout: float = 0.0):
        super().__init__()
        self.ln_attn = nn.LayerNorm(d_model)
        self.attn = CausalSelfAttention(d_model, n_heads, dropout)
        self.ln_mlp = nn.LayerNorm(d_model)
        self.mlp_in = nn.Linear(d_model, ff_mult * d_model)
        self.mlp_out = nn.Linear(ff_mult * d_model, d_model)
        self.dropout = dropout

    def forward(
        self, x: th.Tensor, kv_cache: tuple[th.Tensor, th.Tensor] | None = None
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        attn_out, new_cache = self.attn(self.ln_attn(x), kv_cache)
        x = x + attn_out
        mlp_out = self.mlp_out(F.relu(self.mlp_in(self.ln_mlp(x))))  # ReLU: GELU costs 5-40x more on CPU here
        if self.dropout > 0:
            mlp_out = mask_dropout(mlp_out, self.dropout, self.training)
        return x + mlp_out, new_cache
