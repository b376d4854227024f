"""Forty-first session's A/Bs of one update, interleaved in one process so they hold on a busy machine.

- ``lone_token``: the attention output before its projection, as a strided view (before ad3883c) or contiguous.
- ``q_head``: the smooth-bin head folded into a K-wide layer for 256+ tokens (before 058a81c) or coefficients
  then the basis at every token count.
- ``bf16_body``: fp32, bf16 autocast, and bf16 autocast with the body's weights stored in bf16 (no per-forward
  weight casts; a probe with its own Adam, not a training path).

    python benchmarks/results/ab_2026-12-21_fortyfirst/ab.py
"""

import statistics
import time

import torch as th
import torch.nn.functional as F

from sb3_qtransformer import QTransformer
from sb3_qtransformer.envs import make_agents
from sb3_qtransformer.qtransformer import policies

NEW_ATTENTION, NEW_Q_HEAD = policies.CausalSelfAttention.forward, policies.QTransformerNetwork.q_head


def old_attention(self, x, kv_cache=None):
    batch, seq, d_model = x.shape
    q, k, v = self.qkv(x).view(batch, seq, 3, self.n_heads, d_model // self.n_heads).permute(2, 0, 3, 1, 4)
    if kv_cache is not None:
        k, v = th.cat([kv_cache[0], k], dim=2), th.cat([kv_cache[1], v], dim=2)
    dropout = self.dropout if self.training else 0.0
    if seq == 1 and kv_cache is None and not self.training:
        y = v
    elif seq == 1 and not self.training:
        y = ((q @ k.transpose(-2, -1)) * q.shape[-1] ** -0.5).softmax(dim=-1) @ v
    elif kv_cache is None and seq > 1:
        y = policies.causal_attention(q, k, v, dropout_p=dropout)
    else:
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout)
    return self.proj(y.transpose(1, 2).reshape(batch, seq, d_model)), (k, v)


def old_q_head(self, hidden, first_dim=0):
    hidden = self.ln_final(hidden.float())
    weight, bias = self.head_weights(first_dim, hidden.shape[1])
    if hidden.shape[:-1].numel() < self.n_bins:
        return self.apply_head(hidden, weight, bias).unflatten(-1, (self.n_q_heads, -1)) @ self.basis
    weight = (self.basis.T @ weight.unflatten(-2, (self.n_q_heads, -1))).flatten(-3, -2)
    bias = (bias.unflatten(-1, (self.n_q_heads, -1)) @ self.basis).flatten(-2)
    return self.apply_head(hidden, weight, bias).unflatten(-1, (self.n_q_heads, self.n_bins))


def model(precision: str = "auto", bf16_weights: bool = False) -> QTransformer:
    m = QTransformer(
        "MlpPolicy", make_agents("door-unlock-v3", 1, seed=0), learning_starts=0, seed=0,
        policy_kwargs={"precision": precision},
    )  # fmt: skip
    m.learn(600)
    if bf16_weights:
        for net in (m.q_net, m.q_net_target):
            for module in (net.blocks, net.state_encoder, net.action_embedding):
                module.to(th.bfloat16)
            net.position_embedding.data = net.position_embedding.data.bfloat16()
        m.policy.optimizer = th.optim.Adam(m.q_net.parameters(), lr=3e-4, fused=True)
    m.train(5, 256)
    return m


def interleaved(arms: dict, batch: int, rounds: int = 16, block: int = 20) -> dict[str, list[float]]:
    """ms per update of each arm, (model, attention forward, q_head), in each round."""
    times: dict[str, list[float]] = {name: [] for name in arms}
    for _ in range(rounds):
        for name, (m, attention, q_head) in arms.items():
            policies.CausalSelfAttention.forward, policies.QTransformerNetwork.q_head = attention, q_head
            start = time.perf_counter()
            m.train(block, batch)
            times[name].append((time.perf_counter() - start) / block * 1e3)
    policies.CausalSelfAttention.forward, policies.QTransformerNetwork.q_head = NEW_ATTENTION, NEW_Q_HEAD
    return times


def report(title: str, times: dict[str, list[float]]) -> None:
    """Each arm's median ms and the median over rounds of its speed-up on the first arm (above 1: faster)."""
    first = next(iter(times.values()))
    speedups = {name: statistics.median(a / b for a, b in zip(first, t, strict=True)) for name, t in times.items()}
    arms = (f"{name} {statistics.median(t):.2f} ms (x{speedups[name]:.3f})" for name, t in times.items())
    print(title, "  ".join(arms))


def main() -> None:
    th.set_num_threads(1)
    m = model()
    for batch in (256, 512):  # each arm's rounds alternate with the other's
        arms = {"old": (m, old_attention, NEW_Q_HEAD), "new": (m, NEW_ATTENTION, NEW_Q_HEAD)}
        report(f"lone_token, batch {batch}:", interleaved(arms, batch))
        arms = {"old": (m, NEW_ATTENTION, old_q_head), "new": (m, NEW_ATTENTION, NEW_Q_HEAD)}
        report(f"q_head, batch {batch}:", interleaved(arms, batch))
    variants = {"fp32": ("fp32", False), "bf16": ("bf16", False), "bf16_weights": ("bf16", True)}
    arms = {name: (model(*variant), NEW_ATTENTION, NEW_Q_HEAD) for name, variant in variants.items()}
    for batch in (256, 512):
        report(f"bf16_body, batch {batch}:", interleaved(arms, batch))


if __name__ == "__main__":
    main()
