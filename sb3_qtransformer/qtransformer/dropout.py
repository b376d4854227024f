"""Dropout with a cheap mask on CPU.

``F.dropout`` on CPU draws one ``bernoulli_`` sample per element (9% of the paper network's update at batch
512 in one profile), and inductor's in-graph RNG took the compiled attention from 2.8 to 4.9 ms at batch 512
(3.3 ms with this mask; docs/benchmarks.md). Here one int64 random word gives four 15-bit uniform lanes, so
a mask costs a quarter of the draws and a compare. The drop probability is ``p`` rounded to a multiple of
2^-15, and kept elements are scaled by ``1 / (1 - that)``, so the expectation is exact. Other devices use
``F.dropout``.
"""

import math

import torch as th
import torch.nn.functional as F

LANE_BITS = 15
LANE_VALUES = 1 << LANE_BITS


def keep_mask(shape: tuple[int, ...], p: float, device: th.device | str = "cpu") -> tuple[th.Tensor, float]:
    """Boolean mask of ``shape``, False with probability ~``p``, and the scale ``1 / (1 - p)`` for what it keeps."""
    numel = math.prod(shape)
    threshold = round(p * LANE_VALUES)
    words = th.empty((numel + 3) // 4, dtype=th.int64, device=device).random_()  # 63 uniform bits each
    lanes = words.view(th.int16)[:numel].view(shape) & (LANE_VALUES - 1)  # uniform on [0, 2^15)
    return lanes >= threshold, LANE_VALUES / (LANE_VALUES - threshold)


def mask_dropout(x: th.Tensor, p: float, training: bool = True) -> th.Tensor:
    """``F.dropout(x, p, training)``, with :func:`keep_mask` on CPU (the scale applied in fp32, as there)."""
    if not training or p == 0.0:
        return x
    if x.device.type != "cpu" or not 0.0 < p < 1.0:
        return F.dropout(x, p, training)
    keep, scale = keep_mask(tuple(x.shape), p, x.device)
    return x * keep * scale
