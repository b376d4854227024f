from sb3_qtransformer.qtransformer.policies import MlpPolicy, QTransformerPolicy
from sb3_qtransformer.qtransformer.qtransformer import QTransformer

__all__ = ["MlpPolicy", "QTransformer", "QTransformerPolicy"]
