"""Evaluation on OpenLaneV2 subset B: HD-map reachability ground truth and Soft IoU.

`export_ground_truth` writes the masks; `evaluate` scores a predictions folder or a
checkpoint against them (paper, "Evaluation Setup" and Table I). See docs/evaluation.md.
"""

from ghost_tasks.evaluate.evaluation import (
    EvalConfig,
    EvalResult,
    FrameScore,
    GroundTruthExport,
    GroundTruthExportConfig,
    evaluate,
    export_ground_truth,
)
from ghost_tasks.evaluate.ground_truth import GroundTruthConfig

__all__ = [
    "EvalConfig",
    "EvalResult",
    "FrameScore",
    "GroundTruthConfig",
    "GroundTruthExport",
    "GroundTruthExportConfig",
    "evaluate",
    "export_ground_truth",
]
