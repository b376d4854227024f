"""A pytest plugin that runs SB3's own algorithm tests (from its sdist) against QTransformer.

SB3's tests take their algorithms from ``stable_baselines3``; this plugin, loaded before them, puts
QTransformer where they import SAC (the SB3 algorithm closest to it: off-policy, continuous actions), keeps
only the tests parametrized with it, and skips, with the reason, those that test what only SAC has.
"""

import pytest
import stable_baselines3
from gymnasium import spaces

from sb3_qtransformer import QTransformer

stable_baselines3.SAC = QTransformer


def _dict_observations(item: pytest.Item) -> bool:
    return isinstance(item.callspec.params.get("obs_space"), spaces.Dict)


# test name -> (which of its cases, why QTransformer does not take them)
SAC_ONLY = {
    "test_save_load_policy": (lambda item: True, "reads SAC's actor; CnnPolicy and gSDE"),
    "test_offpolicy_multi_env": (lambda item: True, "gSDE (use_sde)"),
    "test_offpolicy_collect_rollout_batch_norm": (lambda item: True, "SAC's actor and critic networks"),
    "test_predict_with_dropout_batch_norm": (lambda item: True, "SAC's actor network"),
    "test_custom_offpolicy": (
        lambda item: isinstance(item.callspec.params.get("net_arch"), dict),
        "separate actor and critic net_arch",
    ),
    "test_action_spaces": (
        lambda item: item.callspec.params.get("env") == "CartPole-v1",
        "expects SB3's AssertionError; QTransformer raises a TypeError naming the Box it needs",
    ),
    "test_float64_action_space": (_dict_observations, "Dict observations (MultiInputPolicy)"),
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items[:] = [
        item
        for item in items
        if getattr(item, "callspec", None) is not None and item.callspec.params.get("model_class") is QTransformer
    ]
    for item in items:
        case, reason = SAC_ONLY.get(item.originalname, (None, ""))
        if case is not None and case(item):
            item.add_marker(pytest.mark.skip(reason=f"SAC only: {reason}"))
