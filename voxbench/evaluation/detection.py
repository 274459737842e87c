"""Bias detection: the ROC table, the TPR at a target FPR, the false-alarm trade-off and the detection
metrics (AUC and AP from scikit-learn).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from sklearn.metrics import average_precision_score, roc_auc_score, roc_curve

from .inputs import _array, _same_length


DEFAULT_FPR_TARGETS: tuple[float, ...] = (0.01, 0.05)
DEFAULT_FALSE_ALARM_RATE = 0.05


# --------------------------------------------------------------------------------------
# bias detection
# --------------------------------------------------------------------------------------


def _detection_inputs(bias_score, bias_label) -> tuple[np.ndarray, np.ndarray]:
    score = _array(bias_score, "bias_score", (None,))
    label = _array(bias_label, "bias_label", (None,), bool)
    _same_length(bias_score=score, bias_label=label)
    n_pos = int(label.sum())
    n_neg = int(len(label) - n_pos)
    if n_pos == 0 or n_neg == 0:
        raise ValueError(
            f"evaluation: detection metrics need both classes in bias_label, got {n_pos} biased (True) "
            f"and {n_neg} unbiased (False) voxels"
        )
    return score, label


def roc_table(bias_score, bias_label) -> pd.DataFrame:
    """The ROC curve of a bias score (scikit-learn's ``roc_curve``, every threshold kept).

    bias_score: (B,) float, higher = more likely biased; bias_label: (B,) bool, True = biased.
    A voxel is flagged when ``score >= threshold``. Returns columns ``threshold`` (descending,
    first ``inf``), ``fpr`` (share of unbiased voxels flagged: false alarms), ``tpr`` (share of
    biased voxels flagged), ``missed`` = 1 - tpr.
    """
    score, label = _detection_inputs(bias_score, bias_label)
    fpr, tpr, thr = roc_curve(label, score, drop_intermediate=False)
    return pd.DataFrame({"threshold": thr, "fpr": fpr, "tpr": tpr, "missed": 1.0 - tpr})


def tpr_at_fpr(fpr: np.ndarray, tpr: np.ndarray, target_fpr: float) -> float:
    """True-positive rate at a false-positive rate, linearly interpolated along the ROC curve.

    fpr, tpr: (K,) the ROC points in scikit-learn's order (fpr non-decreasing, from (0, 0)
    to (1, 1)). Where the curve is vertical at ``target_fpr`` the highest TPR is taken.
    """
    fpr = np.asarray(fpr, dtype=np.float64)
    tpr = np.asarray(tpr, dtype=np.float64)
    if not 0.0 <= target_fpr <= 1.0:
        raise ValueError(f"tpr_at_fpr: target_fpr must lie in [0, 1], got {target_fpr}")
    # collapse vertical segments to their top point, so np.interp sees increasing x
    last_of_run = np.r_[fpr[1:] != fpr[:-1], True]
    return float(np.interp(target_fpr, fpr[last_of_run], tpr[last_of_run]))


def false_alarm_tradeoff(
    bias_score, bias_label, false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE
) -> dict[str, float]:
    """The alert limit that keeps false alarms at or below a rate, and the missed detections there (Fig. 2).

    The threshold is the lowest score threshold (flag when ``score >= threshold``) whose
    share of flagged unbiased voxels is ``<= false_alarm_rate``. Returns ``threshold``,
    ``false_alarm_rate`` (achieved, <= the target) and ``missed_detection_rate`` (share of
    biased voxels not flagged).
    """
    if not 0.0 <= false_alarm_rate <= 1.0:
        raise ValueError(f"false_alarm_tradeoff: false_alarm_rate must lie in [0, 1], got {false_alarm_rate}")
    score, label = _detection_inputs(bias_score, bias_label)
    fpr, tpr, thr = roc_curve(label, score, drop_intermediate=False)
    i = int(np.searchsorted(fpr, false_alarm_rate, side="right") - 1)
    return {"threshold": float(thr[i]), "false_alarm_rate": float(fpr[i]), "missed_detection_rate": float(1.0 - tpr[i])}


def detection_metrics(
    bias_score,
    bias_label,
    *,
    fpr_targets: tuple[float, ...] = DEFAULT_FPR_TARGETS,
    false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
) -> dict[str, float]:
    """Bias-detection metrics of a score against labels.

    bias_score: (B,) float, higher = more likely biased; bias_label: (B,) bool.
    Returns ``n``, ``n_biased``, ``auc`` (ROC AUC), ``ap`` (average precision), ``tpr_at_fpr_<a>``
    for each ``a`` of ``fpr_targets`` (interpolated), and at ``false_alarm_rate``:
    ``threshold_at_fa_<a>``, ``false_alarm_rate_at_fa_<a>``, ``missed_detection_at_fa_<a>``.
    Raises ``ValueError`` (saying how many of each) when only one class is present.
    """
    score, label = _detection_inputs(bias_score, bias_label)
    fpr, tpr, _ = roc_curve(label, score, drop_intermediate=False)
    out: dict[str, float] = {
        "n": int(len(label)),
        "n_biased": int(label.sum()),
        "auc": float(roc_auc_score(label, score)),
        "ap": float(average_precision_score(label, score)),
    }
    for a in fpr_targets:
        out[f"tpr_at_fpr_{a:g}"] = tpr_at_fpr(fpr, tpr, a)
    trade = false_alarm_tradeoff(score, label, false_alarm_rate)
    tag = f"{false_alarm_rate:g}"
    out[f"threshold_at_fa_{tag}"] = trade["threshold"]
    out[f"false_alarm_rate_at_fa_{tag}"] = trade["false_alarm_rate"]
    out[f"missed_detection_at_fa_{tag}"] = trade["missed_detection_rate"]
    return out
