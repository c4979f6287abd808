"""Evaluation: trajectory metrics (ATE, rotation RMSE, MPE, RPE, coverage), alignment, plots,
the paper's published figures and the benchmark datasets' native layouts.

evo (GPL) is used only in the tests, as an independent reference for these metrics.
"""

from .align import ALIGN_MODES, Alignment, DegenerateAlignmentError, orientation_alignment, umeyama
from .metrics import (
    Association,
    EvalConfig,
    Evaluation,
    Metrics,
    RPEStats,
    associate,
    coverage,
    evaluate,
    format_metrics,
)

__all__ = [
    "ALIGN_MODES",
    "Alignment",
    "Association",
    "DegenerateAlignmentError",
    "EvalConfig",
    "Evaluation",
    "Metrics",
    "RPEStats",
    "associate",
    "coverage",
    "evaluate",
    "format_metrics",
    "orientation_alignment",
    "umeyama",
]
