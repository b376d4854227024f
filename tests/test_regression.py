"""Regression pin: the losses of the first 200 updates on door-unlock-v3, at QTransformer's defaults and
under the paper protocol (fp32, fixed seed), equal the values recorded in ``tests/data/pinned_losses.json``.

A refactoring of the algorithm must leave them unchanged. Only a deliberate change of behaviour may
re-record them (``python tests/test_regression.py``), and its commit says why.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import Logger

from sb3_qtransformer import QTransformer
from sb3_qtransformer.agents import make_agents
from sb3_qtransformer.protocols import get_protocol

PINNED = Path(__file__).parent / "data" / "pinned_losses.json"
N_UPDATES = 200
SEED = 0
TASK = "door-unlock-v3"
# The same float32 kernels reorder sums on other CPUs; 200 Adam updates keep such differences far below this.
RTOL = 2e-3


class _LossRecorder(Logger):
    """SB3 logger that keeps every ``train/loss`` recorded (one per ``train()`` call)."""

    def __init__(self):
        super().__init__(folder=None, output_formats=[])
        self.losses: list[float] = []

    def record(self, key, value, exclude=None):
        if key == "train/loss":
            self.losses.append(float(value))
        super().record(key, value, exclude)


def first_losses(protocol_name: str | None) -> list[float]:
    """Losses of the first ``N_UPDATES`` updates, at the defaults (``None``) or under a protocol."""
    th.manual_seed(SEED)
    if protocol_name is None:
        env = make_agents(TASK, 1, seed=SEED)
        kwargs = {"learning_starts": 500}
    else:
        protocol = get_protocol(protocol_name)
        env = make_agents(TASK, 1, seed=SEED, env_kwargs=protocol.env_kwargs())
        kwargs = protocol.algo_kwargs(1, {"learning_starts": 250})
    kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), "precision": "fp32"}
    model = QTransformer("MlpPolicy", env, seed=SEED, buffer_size=10_000, compile_update=False, **kwargs)
    recorder = _LossRecorder()
    model.set_logger(recorder)
    steps = model.learning_starts
    while len(recorder.losses) < N_UPDATES:
        steps += N_UPDATES
        model.learn(steps - model.num_timesteps, reset_num_timesteps=False)
    env.close()
    return recorder.losses[:N_UPDATES]


CASES = {"defaults": None, "paper": "paper", "paper-small": "paper-small"}


@pytest.mark.parametrize("case", CASES)
def test_first_losses_are_pinned(case):
    pinned = json.loads(PINNED.read_text())[case]
    losses = first_losses(CASES[case])
    assert len(losses) == len(pinned) == N_UPDATES
    np.testing.assert_allclose(losses, pinned, rtol=RTOL, err_msg=f"losses of case {case!r} moved")


if __name__ == "__main__":  # re-record, on purpose only
    cases = sys.argv[1:] or list(CASES)
    data = json.loads(PINNED.read_text()) if PINNED.exists() else {}
    for case in cases:
        data[case] = first_losses(CASES[case])
        print(case, data[case][:3], "...", data[case][-3:])
    PINNED.write_text(json.dumps(data, indent=1) + "\n")
