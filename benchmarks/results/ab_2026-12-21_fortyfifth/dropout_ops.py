"""The dropout ops alone: a mask by ``bernoulli_`` vs by ``dropout.keep_mask``, and the compiled attention
(the paper network's 8 heads of 16 over 4 tokens, forward and backward) with inductor's in-graph dropout, with
the mask drawn outside the graph, and with none. Medians of alternating rounds, ms.

    python benchmarks/results/ab_2026-12-21_fortyfifth/dropout_ops.py
"""

import statistics
import time

import torch as th
from ab_dropout import old_compiled  # the attention as before the lane mask: F.dropout inside the graph

from sb3_qtransformer.qtransformer import attention, dropout


def medians(functions: dict, rounds: int = 15, calls: int = 5) -> dict[str, float]:
    for function in functions.values():
        for _ in range(3):
            function()
    times: dict[str, list[float]] = {name: [] for name in functions}
    for _ in range(rounds):
        for name, function in functions.items():
            start = time.perf_counter()
            for _ in range(calls):
                function()
            times[name].append((time.perf_counter() - start) / calls * 1e3)
    return {name: round(statistics.median(values), 3) for name, values in times.items()}


def main() -> None:
    th.set_num_threads(1)
    rows = 512 * 4  # the MLP output at batch 512: (B * T, 128)
    print(
        f"mask of ({rows}, 128), p = 0.1:",
        medians(
            {
                "bernoulli_ (F.dropout's draw)": lambda: th.empty(rows, 128, dtype=th.bfloat16).bernoulli_(0.9),
                "keep_mask": lambda: dropout.keep_mask((rows, 128), 0.1),
            }
        ),
    )
    for batch in (512, 2048):
        print(f"compiled attention, batch {batch}, forward + backward:", attention_times(old_compiled, batch))


def attention_times(compiled_in_graph, batch: int) -> dict[str, float]:
    compiled = attention._compiled_attention  # the library's: written_out_attention with keep and scale
    q, k, v = (th.randn(batch, 8, 4, 16, dtype=th.bfloat16, requires_grad=True) for _ in range(3))

    def step(function, *extra) -> None:
        function(q, k, v, *extra).float().sum().backward()

    return medians(
        {
            "in-graph dropout": lambda: step(compiled_in_graph, 0.1),
            "keep_mask outside": lambda: step(compiled, *dropout.keep_mask((batch, 8, 4, 4), 0.1)),
            "no dropout": lambda: step(compiled),
        }
    )


if __name__ == "__main__":
    main()
