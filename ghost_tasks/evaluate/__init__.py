"""Evaluation: Soft IoU on OpenLaneV2 subset B (HD-map reachability) or against truth masks.

`export_ground_truth` writes the OpenLaneV2 masks; `evaluate` scores a predictions folder or a
checkpoint against them (paper, "Evaluation Setup" and Table I); `evaluate_masks` scores them
against a folder of 0/255 masks, beside two baselines of the training store. See docs/evaluation.md.
"""

from ghost_tasks.evaluate.evaluation import (
    EvalConfig,
    EvalResult,
    FrameScore,
    GroundTruthExport,
    GroundTruthExportConfig,
    evaluate,
    export_ground_truth,
    headline,
)
from ghost_tasks.evaluate.ground_truth import GroundTruthConfig
from ghost_tasks.evaluate.mask_truth import MaskEvalConfig, MaskEvalResult, evaluate_masks

__all__ = [
    "EvalConfig",
    "EvalResult",
    "FrameScore",
    "GroundTruthConfig",
    "GroundTruthExport",
    "GroundTruthExportConfig",
    "MaskEvalConfig",
    "MaskEvalResult",
    "evaluate",
    "evaluate_masks",
    "headline",
    "export_ground_truth",
]
