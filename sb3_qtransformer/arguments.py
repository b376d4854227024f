"""Check an algorithm's keyword arguments (and its ``policy_kwargs``) by name, before anything is built or written."""

import difflib
import inspect
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm


def _names(function: Any) -> list[str]:
    return [name for name in inspect.signature(function).parameters if name not in ("self", "args", "kwargs")]


def _check(names: list[str], given: dict[str, Any], what: str) -> None:
    for key in given:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=3, cutoff=0.6)
            hint = f" Did you mean {', '.join(close)}?" if close else ""
            raise ValueError(f"Unknown {what} {key!r}.{hint} Valid names: {', '.join(sorted(names))}")


def check_algorithm_kwargs(
    algorithm: type[BaseAlgorithm], kwargs: dict[str, Any], what: str = "hyperparameter"
) -> None:
    """Raise ``ValueError`` naming an unknown keyword argument of ``algorithm`` or of its ``MlpPolicy``'s
    ``policy_kwargs``, with the close valid names.

    :param algorithm: e.g. ``QTransformer`` or ``SAC``
    :param kwargs: keyword arguments for its constructor
    :param what: how the message calls a key (``hyperparameter``, ``-params key``, ...)
    """
    fixed = {"policy", "env", "_init_setup_model"}  # given by the caller, not by a user's hyperparameters
    _check([name for name in _names(algorithm.__init__) if name not in fixed], kwargs, what)
    policy_kwargs = kwargs.get("policy_kwargs") or {}
    if not isinstance(policy_kwargs, dict):
        raise ValueError(f"policy_kwargs must be a mapping, got {policy_kwargs!r}")
    policy = algorithm.policy_aliases["MlpPolicy"]
    spaces = {"observation_space", "action_space", "lr_schedule"}
    _check([name for name in _names(policy.__init__) if name not in spaces], policy_kwargs, "policy argument")
