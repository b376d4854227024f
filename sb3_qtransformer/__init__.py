"""Q-Transformer for Stable-Baselines3, with parallel agents (DQT), LR schedules and robust rewards."""

from importlib.metadata import PackageNotFoundError, version

from sb3_qtransformer.qtransformer import MlpPolicy, QTransformer, QTransformerPolicy

try:
    __version__ = version("sb3-qtransformer")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

__all__ = ["MlpPolicy", "QTransformer", "QTransformerPolicy", "__version__"]
