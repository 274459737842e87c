"""Scores estimators: per-voxel translation error, bias-detection ROC, and scan-registration (trajectory) error.

An :class:`Evaluator` is built for one task (``"translation"``, ``"detection"`` or
``"registration"``), states its ``expected_input_format`` and returns a dict of named
scalar metrics from :meth:`Evaluator.eval`, as OGB's evaluators do. The functions it
calls are public too, for tables and plots:

- translation: :func:`translation_error_table` (one row per voxel), :func:`translation_metrics`,
  :func:`group_metrics` (a tidy table by class, range band and cause), :func:`bootstrap_rms_ratio`
  (a ratio of two estimators' RMS errors with a bootstrap interval over groups, e.g. object classes);
- detection: :func:`roc_table`, :func:`tpr_at_fpr`, :func:`false_alarm_tradeoff`, :func:`detection_metrics`
  (ROC, AUC and AP from scikit-learn);
- registration: :func:`pose_errors`, :func:`nees`, :func:`frame_error_table`, :func:`trajectory_metrics`,
  :func:`sequence_metrics`, :func:`bootstrap_frames` (an RMS, mean or median over frames with a
  bootstrap interval that resamples the frames).

Conventions (docs/design.md): errors are ``prediction - t_true`` in the keyframe frame, metres;
the compact error is ``L U^T e`` (eigen frame of the keyframe voxel, masked axes 0);
a higher bias score means "more likely biased". A pose error compares an estimated
correction ``T_est`` with the true ``T_true`` (both 4x4, keyframe frame):
``e_t = t_est - t_true`` (x forward) and ``e_r = Log(R_est R_true^T)`` (rotation vector,
rad), the same parameters ``(tx, ty, tz, rx, ry, rz)`` in which
:func:`voxbench.scan.solver.solve_scan` predicts its covariance.
"""

from __future__ import annotations

from .translation import (
    DEFAULT_RANGE_BINS_M,
    GroupBins,
    PLACEMENT_BANDS_M,
    group_metrics,
    placement_band,
    translation_error_table,
    translation_metrics,
)
from .bootstrap import (
    BOOTSTRAP_SEED,
    DEFAULT_BOOTSTRAP_RESAMPLES,
    FRAME_STATISTICS,
    bootstrap_auc_difference,
    bootstrap_frames,
    bootstrap_rms_ratio,
)
from .detection import (
    DEFAULT_FALSE_ALARM_RATE,
    DEFAULT_FPR_TARGETS,
    detection_metrics,
    false_alarm_tradeoff,
    roc_table,
    tpr_at_fpr,
)
from .trajectory import (
    DEFAULT_SIGMA_BOUND,
    KITTI_SEGMENT_LENGTHS_M,
    KITTI_SEGMENT_STEP,
    frame_error_table,
    nees,
    odometry_errors,
    pose_errors,
    sequence_metrics,
    trajectory_metrics,
)
from .evaluator import Evaluator, evaluate_prediction

__all__ = [
    "translation_error_table",
    "translation_metrics",
    "GroupBins",
    "placement_band",
    "group_metrics",
    "DEFAULT_RANGE_BINS_M",
    "PLACEMENT_BANDS_M",
    "bootstrap_rms_ratio",
    "bootstrap_auc_difference",
    "FRAME_STATISTICS",
    "bootstrap_frames",
    "DEFAULT_BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_SEED",
    "roc_table",
    "tpr_at_fpr",
    "false_alarm_tradeoff",
    "detection_metrics",
    "DEFAULT_FPR_TARGETS",
    "DEFAULT_FALSE_ALARM_RATE",
    "pose_errors",
    "nees",
    "frame_error_table",
    "trajectory_metrics",
    "sequence_metrics",
    "KITTI_SEGMENT_LENGTHS_M",
    "KITTI_SEGMENT_STEP",
    "odometry_errors",
    "DEFAULT_SIGMA_BOUND",
    "Evaluator",
    "evaluate_prediction",
]
