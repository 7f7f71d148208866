"""Evaluation: pure metrics, every method behind one predictor interface, the benchmark table
(paper Table 1) and its figures. The protocol and the ``results.json`` schema: docs/evaluation.md.

Geometry conventions (body-local frame, head vectors): docs/conventions.md.
"""

from egopose.evaluation.constant import ConstantPredictor, all_sit, all_stand
from egopose.evaluation.ground_truth import GroundTruth, ground_truth
from egopose.evaluation.metrics import (
    METRICS,
    VISIBILITY_CLASSES,
    FrameErrors,
    angle_deg,
    frame_errors,
    mpjpe_cm,
    pa_mpjpe_cm,
    procrustes_align,
    summarize,
    visibility_classes,
)
from egopose.evaluation.prediction import Prediction, Predictor, evenly_spaced
from egopose.evaluation.run_predictor import RunPredictor, method_name
from egopose.evaluation.table import evaluate, format_table, results_markdown, write_results

__all__ = [
    "METRICS",
    "VISIBILITY_CLASSES",
    "ConstantPredictor",
    "FrameErrors",
    "GroundTruth",
    "Prediction",
    "Predictor",
    "RunPredictor",
    "all_sit",
    "all_stand",
    "angle_deg",
    "evaluate",
    "evenly_spaced",
    "format_table",
    "frame_errors",
    "ground_truth",
    "method_name",
    "mpjpe_cm",
    "pa_mpjpe_cm",
    "procrustes_align",
    "results_markdown",
    "summarize",
    "visibility_classes",
    "write_results",
]
