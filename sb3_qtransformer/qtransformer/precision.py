"""Mixed precision: bf16 autocast for the transformer's matmuls where the hardware runs bf16 fast.

Weights stay fp32 (the optimizer's master copy); the final LayerNorm, the Q-head, the targets, the
losses and the argmax over bins run in fp32, so Q-values keep fp32 resolution.

Measured on 2-core CPUs (``benchmarks/speed.py``; the A/B update script before it is in git history): bf16
speeds up an update of the paper's network (width 128, 2 layers) by 20-80%, and of the default width-64 one
by 8-14% at batch 256 and 23% at 512 (AVX512-BF16 EPYC), with the same learning curves (docs/results.md);
narrower networks are bound by small element-wise ops, and the one-token greedy decode at small batches is
slowed by the casts.
So ``"auto"`` turns it on for widths >= ``BF16_MIN_WIDTH`` and decodes small batches in fp32.
"""

import contextlib
from pathlib import Path

import torch as th

PRECISIONS = ("auto", "bf16", "fp32")
BF16_MIN_WIDTH = 64  # "auto": the default width and wider; narrower networks gain nothing from bf16
BF16_MIN_DECODE_BATCH = 256  # greedy decoding of smaller batches runs in fp32


_SUPPORTED: dict[str, bool] = {}  # device type -> bf16_supported (a dict, not functools.cache: Dynamo warns on those)


def bf16_supported(device_type: str) -> bool:
    """Whether bf16 matmuls are fast on this device: AMX or AVX512-BF16 on CPU, bf16 support on CUDA."""
    if device_type not in _SUPPORTED:
        _SUPPORTED[device_type] = _probe_bf16(device_type)
    return _SUPPORTED[device_type]


def _probe_bf16(device_type: str) -> bool:
    if device_type == "cuda":
        return th.cuda.is_available() and th.cuda.is_bf16_supported()
    if device_type != "cpu":
        return False
    for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"):
        check = getattr(th.cpu, probe, None)
        if check is not None and check():
            return True
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"Unknown precision {precision!r}; choose one of {PRECISIONS}")
    return precision


def uses_bf16(precision: str, device: th.device, width: int) -> bool:
    """``"auto"`` is bf16 where ``bf16_supported`` and ``width >= BF16_MIN_WIDTH``; ``"bf16"`` forces it;
    ``"fp32"`` turns it off."""
    if precision == "auto":
        return width >= BF16_MIN_WIDTH and bf16_supported(device.type)
    return precision == "bf16"


def autocast(enabled: bool, device: th.device) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` when ``enabled``, else a no-op context."""
    return th.autocast(device.type, dtype=th.bfloat16) if enabled else contextlib.nullcontext()
