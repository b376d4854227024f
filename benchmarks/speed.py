"""Training speed, achieved GFLOP/s and predict latency: QTransformer vs SAC, side by side.

- ``learn()`` env steps/s on door-unlock-v3, one process, same batch size (256), same update ratio
  (1 gradient step per env step) and same ``learning_starts``; median of ``--repeats`` alternating
  rounds, and the ratio QT / SAC, with the greedy decode eager (as in the first 20k steps) and
  compiled (as `compile_decode="auto"` after them), and the fp32 body with the compiled decode (the default
  before bf16 at width 64), and both the decode and the loss compiled (``compile_update=True``).
  ``--qt-kwargs`` changes QTransformer's side only
  (here and in the predict table), to measure a candidate default (e.g. ``'{"batch_size": 512}'``)
  against SAC at batch 256.
- FLOPs of one QTransformer update (counted by ``torch.utils.flop_counter``), its achieved GFLOP/s,
  and this machine's fp32 matmul peak measured with the same number of threads.
- ``predict`` latency (deterministic) at batch 1 and at a batch of n agents: medians over rounds that
  alternate between the models.
- Update time at batch 256 / 512 / 2048 for the default and the paper's network (``--protocol paper``
  kwargs), fp32 vs bf16 autocast, against an anchor (fp32, one output per bin as Q-Transformer, torch's
  per-tensor Adam loop; the default is the smooth-bin basis and the fused Adam step; the anchor also with the
  MLP's dropout on ``F.dropout``), and fp32 and bf16
  with the loss compiled (``compile_update=True``), with this machine's fp32 and bf16 matmul peaks; medians of
  rounds that alternate between the paths. On a CPU without fast bf16 (no AMX or AVX512-BF16) the bf16 rows
  are left out, as ``precision="auto"`` is fp32 there.

    python benchmarks/speed.py --threads 1
    python benchmarks/speed.py --device cuda   # on a GPU machine: the same tables with absolute times

With ``--device cuda`` the networks of both algorithms train and act on the GPU (the envs stay on the CPU), every
timer waits for the GPU's queued work first, and the matmul peaks are measured on the GPU (at 8192^3).
"""

import argparse
import contextlib
import json
import platform
import statistics
import time
from unittest import mock

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from torch.utils.flop_counter import FlopCounterMode

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.protocols import get_protocol
from sb3_qtransformer.qtransformer import layers
from sb3_qtransformer.qtransformer.precision import bf16_supported

COMMON = {"batch_size": 256, "train_freq": 1, "gradient_steps": 1, "learning_starts": 1000}


def make(algo, seed=0, **kwargs):
    return algo("MlpPolicy", make_agents("door-unlock-v3", 1, seed=seed), seed=seed, **kwargs)


def clock() -> float:
    """``time.perf_counter()`` once the GPU's queued work is done (CUDA runs asynchronously)."""
    if th.cuda.is_initialized():
        th.cuda.synchronize()
    return time.perf_counter()


def learn_speed(model, steps: int) -> float:
    start = clock()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (clock() - start)


def matmul_peak(device: str = "cpu", repeats: int = 20, dtype: th.dtype = th.float32) -> float:
    """GFLOP/s of a square matmul: 1024^3 on the CPU, 8192^3 on a GPU."""
    size = 1024 if device == "cpu" else 8192
    a, b = (th.randn(size, size, dtype=dtype, device=device) for _ in range(2))
    for _ in range(3):
        a @ b
    start = clock()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (clock() - start) / 1e9


def update_flops(model: QTransformer) -> float:
    with FlopCounterMode(display=False) as counter:
        model.train(1, model.batch_size)
    return counter.get_total_flops()


def time_train(model, n: int = 50) -> float:
    model.train(1, model.batch_size)
    start = clock()
    model.train(n, model.batch_size)
    return (clock() - start) / n


LOOP_ADAM = {"optimizer_kwargs": {"fused": False}}  # torch's per-tensor Adam
UPDATE_PATHS = {  # name: (QTransformer kwargs, policy kwargs); the first is the baseline of the ratios
    "anchor (fp32, per-bin head, loop Adam)": ({}, {"precision": "fp32", "bin_basis": None, **LOOP_ADAM}),
    "fp32, loop Adam": ({}, {"precision": "fp32", **LOOP_ADAM}),
    "fp32": ({}, {"precision": "fp32"}),
    "fp32, compiled loss": ({"compile_update": True}, {"precision": "fp32"}),
    "bf16": ({}, {"precision": "bf16"}),
    "bf16, compiled loss": ({"compile_update": True}, {"precision": "bf16"}),
}


def update_table(device: str = "cpu", batches: tuple[int, ...] = (256, 512, 2048), rounds_per_batch: int = 5) -> None:
    """ms per update (median of alternating rounds) and its ratio to the first path (the anchor), for the
    default and the paper's network."""
    env = make_agents("door-unlock-v3", 1, seed=0)
    paths = UPDATE_PATHS
    if not bf16_supported(device):  # forced bf16 would run unvectorized matmuls: hours, and nothing a user runs
        paths = {name: path for name, path in UPDATE_PATHS.items() if not name.startswith("bf16")}
        print(f"\nbf16 rows left out: no fast bf16 on this {device} (CPU: AMX or AVX512-BF16); 'auto' is fp32")
    for network, base in (("default", {}), ("paper", get_protocol("paper").algo_kwargs(1))):
        print(f"\n## update time, {network} network (ms per update; speed-up vs {next(iter(paths))})")
        print("batch  " + "  ".join(f"{name:>30s}" for name in paths))
        models = {}
        for name, (algo_kwargs, policy_kwargs) in paths.items():
            kwargs = {"compile_update": False, **base, **algo_kwargs, "learning_starts": 0}
            base_policy = base.get("policy_kwargs", {})
            optimizer_kwargs = {**base_policy.get("optimizer_kwargs", {}), **policy_kwargs.get("optimizer_kwargs", {})}
            kwargs["policy_kwargs"] = {**base_policy, **policy_kwargs, "optimizer_kwargs": optimizer_kwargs}
            models[name] = QTransformer("MlpPolicy", env, seed=0, device=device, **kwargs)
            models[name].learn(300)
        times: dict[str, dict[int, float]] = {name: {} for name in models}
        old = next(iter(paths))
        for batch in batches:  # alternating rounds over the paths, so host drift hits them alike
            n = max(3, 2048 // batch)
            rounds: dict[str, list[float]] = {name: [] for name in models}
            for model in models.values():
                model.train(2, batch)
            for _ in range(rounds_per_batch):
                for name, model in models.items():
                    # the anchor's MLP dropout on F.dropout (a bernoulli_ draw per element)
                    filed = mock.patch.object(layers, "mask_dropout", F.dropout) if name == old else None
                    with filed or contextlib.nullcontext():
                        start = clock()
                        model.train(n, batch)
                        rounds[name].append((clock() - start) / n * 1e3)
            for name in models:
                times[name][batch] = statistics.median(rounds[name])
        for batch in batches:
            cells = [f"{times[name][batch]:8.1f} ms ({times[old][batch] / times[name][batch]:4.2f}x)" for name in times]
            print(f"{batch:5d}  " + "  ".join(f"{cell:>30s}" for cell in cells))
    env.close()


def latencies_ms(models: dict, obs: np.ndarray, rounds: int = 10, calls: int = 30) -> dict[str, float]:
    """Median predict latency of each model, in rounds that alternate between them (host drift hits all alike)."""
    medians: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, model in models.items():
            times = []
            for _ in range(calls):
                start = clock()
                model.predict(obs, deterministic=True)
                times.append(clock() - start)
            medians[name].append(statistics.median(times) * 1e3)
    return {name: statistics.median(values) for name, values in medians.items()}


def with_policy_kwargs(qt_kwargs: dict, **policy_kwargs) -> dict:
    """``qt_kwargs`` with these ``policy_kwargs`` set, its other policy kwargs kept."""
    return {**qt_kwargs, "policy_kwargs": {**qt_kwargs.get("policy_kwargs", {}), **policy_kwargs}}


def predict_table(qt, sac, qt_kwargs: dict) -> None:
    """Deterministic predict latency of QT (eager, and with ``compile_decode``) and SAC, same weights."""
    compiled, eager = (
        QTransformer("MlpPolicy", qt.env, seed=0, **with_policy_kwargs(qt_kwargs, compile_decode=on))  # its device too
        for on in (True, False)
    )
    for model in (compiled, eager):
        model.policy.load_state_dict(qt.policy.state_dict())
    print(
        "\n## predict latency, deterministic (median ms over 10 alternating rounds of 30 calls); "
        "compiled = policy_kwargs compile_decode=True"
    )
    obs_space = qt.observation_space
    for batch in (1, 4, 11):
        obs = np.stack([obs_space.sample() for _ in range(batch)]) if batch > 1 else obs_space.sample()
        start = clock()
        compiled.predict(obs, deterministic=True)  # compiles for this batch size
        compile_s = clock() - start
        times = latencies_ms({"eager": eager, "compiled": compiled, "sac": sac}, obs)
        qt_ms, compiled_ms, sac_ms = times["eager"], times["compiled"], times["sac"]
        print(
            f"batch {batch:2d}: QT {qt_ms:.3f} ms ({qt_ms / sac_ms:.2f}x SAC), compiled {compiled_ms:.3f} ms "
            f"({compiled_ms / sac_ms:.2f}x SAC, compiled in {compile_s:.0f} s), SAC {sac_ms:.3f} ms"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu", help="torch device of both algorithms' networks, e.g. cuda")
    parser.add_argument("--steps", type=int, default=1500, help="timed env steps per round")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--updates-only", action="store_true", help="only the update-time tables")
    parser.add_argument("--predict-only", action="store_true", help="only the predict latency table")
    parser.add_argument("--learn-only", action="store_true", help="only the learn() env steps/s table")
    parser.add_argument(
        "--qt-kwargs",
        type=json.loads,
        default={},
        help="QTransformer kwargs on top of the common ones (learn() and predict tables), as JSON",
    )
    args = parser.parse_args()
    device = th.device(args.device).type
    if device == "cuda" and not th.cuda.is_available():
        parser.error("--device cuda: torch sees no CUDA device here")
    th.set_num_threads(args.threads)
    gpu = f", {th.cuda.get_device_name()}" if device == "cuda" else ""
    print(f"machine: {platform.processor() or platform.machine()}{gpu}, torch {th.__version__}, threads {args.threads}")
    if args.updates_only:
        fp32, bf16 = matmul_peak(device), matmul_peak(device, dtype=th.bfloat16)
        print(f"fp32 matmul peak {fp32:.1f} GFLOP/s, bf16 {bf16:.1f} GFLOP/s ({device})")
        update_table(device)
        return

    common = {**COMMON, "device": args.device}
    qt_kwargs = {**common, "compile_update": False, **args.qt_kwargs}  # eager loss unless asked ("auto": after 10k)
    if args.predict_only:  # the two models it times (it builds its compiled and eager copies itself)
        predict_table(make(QTransformer, **qt_kwargs), make(SAC, **common), qt_kwargs)
        return
    models = {
        "qtransformer": make(QTransformer, **qt_kwargs),  # compile_decode="auto": eager for the first 20k decodes
        "qt-compiled": make(QTransformer, **with_policy_kwargs(qt_kwargs, compile_decode=True)),  # "auto" after them
        # the fp32 body (the default before bf16 at width 64), decode compiled: the baseline of the precision
        "qt-fp32-comp": make(QTransformer, **with_policy_kwargs(qt_kwargs, compile_decode=True, precision="fp32")),
        # and the loss compiled too (compile_update=True): the defaults after 20k decodes and 10k updates
        "qt-comp-upd": make(
            QTransformer, **with_policy_kwargs({**qt_kwargs, "compile_update": True}, compile_decode=True)
        ),
        "sac": make(SAC, **common),
    }
    for model in models.values():
        model.learn(COMMON["learning_starts"] + 200)  # fill the buffer past learning_starts, warm up
    speeds: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(args.repeats):
        for name, model in models.items():
            speeds[name].append(learn_speed(model, args.steps))
    median = {name: statistics.median(values) for name, values in speeds.items()}
    label = f"QT kwargs {json.dumps(args.qt_kwargs)} on top of " if args.qt_kwargs else ""
    print(f"\n## learn() env steps/s, door-unlock-v3, {label}batch 256, 1 update per step (median of rounds)")
    for name, values in speeds.items():
        print(f"{name:13s} {median[name]:7.1f}   rounds: {', '.join(f'{v:.1f}' for v in values)}")
    print(f"ratio QT/SAC  {median['qtransformer'] / median['sac']:.2f} (decode and loss eager, the first 10k steps)")
    print(f"ratio QT/SAC  {median['qt-compiled'] / median['sac']:.2f} (decode compiled: 'auto' after 20k)")
    print(f"ratio QT/SAC  {median['qt-fp32-comp'] / median['sac']:.2f} (fp32 body, decode compiled)")
    print(f"ratio QT/SAC  {median['qt-comp-upd'] / median['sac']:.2f} (decode and loss compiled, compile_update)")
    if args.learn_only:
        return

    qt = models["qtransformer"]
    flops = update_flops(qt)
    seconds = {name: time_train(models[name]) for name in ("qtransformer", "sac")}
    peak = matmul_peak(device)
    print("\n## update step")
    print(f"QT FLOPs per update: {flops / 1e9:.3f} GFLOP; {seconds['qtransformer'] * 1e3:.1f} ms per update")
    print(f"SAC: {seconds['sac'] * 1e3:.1f} ms per update")
    bf16_peak = matmul_peak(device, dtype=th.bfloat16)
    achieved = flops / seconds["qtransformer"] / 1e9
    print(f"QT achieved {achieved:.1f} GFLOP/s; fp32 matmul peak {peak:.1f} GFLOP/s ({100 * achieved / peak:.0f}%)")
    print(f"bf16 matmul peak {bf16_peak:.1f} GFLOP/s")

    predict_table(qt, models["sac"], qt_kwargs)

    update_table(device)


if __name__ == "__main__":
    main()
