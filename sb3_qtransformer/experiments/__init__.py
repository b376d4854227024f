"""The paper's studies: a config file -> grid of runs -> result files -> figures and AUC table."""

from sb3_qtransformer.experiments.config import Cell, StudyConfig, load_study
from sb3_qtransformer.experiments.report import auc, load_results, report
from sb3_qtransformer.experiments.runner import run_study

__all__ = ["Cell", "StudyConfig", "auc", "load_results", "load_study", "report", "run_study"]
