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

from dataclasses import dataclass
from typing import Mapping

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation
from scipy.stats import chi2
from sklearn.metrics import average_precision_score, roc_auc_score, roc_curve

from voxbench.d2d import compact

DEFAULT_FPR_TARGETS: tuple[float, ...] = (0.01, 0.05)
DEFAULT_FALSE_ALARM_RATE = 0.05
DEFAULT_SIGMA_BOUND = 2.0
DEFAULT_RANGE_BINS_M: tuple[float, ...] = (0.0, 10.0, 20.0, 40.0, np.inf)
DEFAULT_BOOTSTRAP_RESAMPLES = 2000
#: The seed of every bootstrap the leaderboard, Table II and the sweeps report (one owner: this module).
BOOTSTRAP_SEED = 0

#: Bands of a scene task's placement (the frames table's ``placement_sigma_m``, the horizontal sigma of the
#: error its new scan was placed with): name -> (low, high] in metres. ``converged`` is where the paper's
#: filter runs (a re-binned D2D solve's residual), ``far`` where a solve starts (the scan-level error, 20 cm).
PLACEMENT_BANDS_M: dict[str, tuple[float, float]] = {
    "converged": (0.0, 0.02),
    "middle": (0.02, 0.07),
    "far": (0.07, np.inf),
}


# --------------------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------------------


def _array(value, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
    """``value`` as an array of ``dtype`` whose shape matches ``shape`` (None = any size)."""
    if value is None:
        raise ValueError(f"evaluation: input {name!r} is missing")
    a = np.asarray(value)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"evaluation: input {name!r} has shape {a.shape}, expected {want}")
    if dtype is bool:
        if a.dtype != bool:
            if not np.isin(a, (0, 1)).all():
                raise ValueError(f"evaluation: input {name!r} must be boolean (or 0/1), got dtype {a.dtype}")
            a = a.astype(bool)
        return a
    a = a.astype(dtype, copy=False)
    if not np.isfinite(a).all():
        bad = int(np.count_nonzero(~np.isfinite(a).reshape(len(a), -1).all(axis=1)))
        raise ValueError(f"evaluation: input {name!r} has non-finite values in {bad} of {len(a)} items")
    return a


def _same_length(**arrays: np.ndarray) -> int:
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"evaluation: inputs have different lengths {lengths}")
    n = next(iter(lengths.values()))
    if n == 0:
        raise ValueError(f"evaluation: inputs {sorted(lengths)} are empty")
    return n


# --------------------------------------------------------------------------------------
# per-voxel translation error
# --------------------------------------------------------------------------------------


def translation_error_table(translation, t_true, U, L) -> pd.DataFrame:
    """One row per voxel with its full and compact translation errors.

    translation: (B, 3) predicted translation, keyframe frame, m; t_true: (B, 3) truth, m;
    U: (B, 3, 3); L: (B, 3) bool. Columns: ``err_x_m, err_y_m, err_z_m`` (full error
    ``translation - t_true``), ``err_full_m`` (its norm), ``err_compact_0_m .. _2_m``
    (``L U^T e``, eigen frame, ascending eigenvalue) and ``err_compact_m`` (its norm).
    """
    pred = _array(translation, "translation", (None, 3))
    truth = _array(t_true, "t_true", (None, 3))
    U = _array(U, "U", (None, 3, 3))
    L = _array(L, "L", (None, 3), bool)
    _same_length(translation=pred, t_true=truth, U=U, L=L)
    e = pred - truth
    c = compact(e, U, L)
    return pd.DataFrame(
        {
            "err_x_m": e[:, 0],
            "err_y_m": e[:, 1],
            "err_z_m": e[:, 2],
            "err_full_m": np.linalg.norm(e, axis=1),
            "err_compact_0_m": c[:, 0],
            "err_compact_1_m": c[:, 1],
            "err_compact_2_m": c[:, 2],
            "err_compact_m": np.linalg.norm(c, axis=1),
        }
    )


def _summarise_errors(errors: pd.DataFrame) -> dict[str, float]:
    """RMS (norm, x, y, z and horizontal x-y), median and p95 of the full and compact error norms."""
    out = {
        "n": int(len(errors)),
        "rms_full_m": float(np.sqrt(np.mean(errors["err_full_m"].to_numpy() ** 2))),
        "rms_full_x_m": float(np.sqrt(np.mean(errors["err_x_m"].to_numpy() ** 2))),
        "rms_full_y_m": float(np.sqrt(np.mean(errors["err_y_m"].to_numpy() ** 2))),
        "rms_full_z_m": float(np.sqrt(np.mean(errors["err_z_m"].to_numpy() ** 2))),
        "rms_full_xy_m": float(np.sqrt(np.mean(errors["err_x_m"].to_numpy() ** 2 + errors["err_y_m"].to_numpy() ** 2))),
        "median_full_m": float(np.median(errors["err_full_m"])),
        "p95_full_m": float(np.percentile(errors["err_full_m"], 95)),
        "rms_compact_m": float(np.sqrt(np.mean(errors["err_compact_m"].to_numpy() ** 2))),
        "median_compact_m": float(np.median(errors["err_compact_m"])),
        "p95_compact_m": float(np.percentile(errors["err_compact_m"], 95)),
    }
    return out


def translation_metrics(translation, t_true, U, L) -> dict[str, float]:
    """Per-voxel translation error metrics (the paper's Table I, in metres).

    translation, t_true: (B, 3) float64, keyframe frame, m; U: (B, 3, 3); L: (B, 3) bool.
    Returns ``n``, ``rms_full_m`` = sqrt(mean |e|^2), ``rms_full_{x,y,z}_m``, ``rms_full_xy_m`` =
    sqrt(mean(e_x^2 + e_y^2)) (horizontal, keyframe frame, z up), ``median_full_m``,
    ``p95_full_m`` of ``|e|`` with ``e = translation - t_true``, and ``rms_compact_m``,
    ``median_compact_m``, ``p95_compact_m`` of ``|L U^T e|``.
    """
    return _summarise_errors(translation_error_table(translation, t_true, U, L))


@dataclass(frozen=True)
class GroupBins:
    """How :func:`group_metrics` cuts per-task metadata into groups (all thresholds in one place).

    range_bins_m: edges of the range bands of ``range_m`` (m, left-closed);
    moving_share_gt: a voxel is "moving" when ``moving_share`` exceeds it;
    overlap_lt: "low overlap" when ``overlap`` is below it;
    foliage_share_gt: "foliage" when ``foliage_share`` exceeds it.
    """

    range_bins_m: tuple[float, ...] = DEFAULT_RANGE_BINS_M
    moving_share_gt: float = 0.0
    overlap_lt: float = 0.8
    foliage_share_gt: float = 0.5


def placement_band(placement_sigma_m) -> np.ndarray:
    """(B,) object array: the :data:`PLACEMENT_BANDS_M` name of each placement sigma (m); ``""`` for NaN."""
    sigma = np.asarray(placement_sigma_m, dtype=np.float64).reshape(-1)
    out = np.full(sigma.shape, "", dtype=object)
    for name, (low, high) in PLACEMENT_BANDS_M.items():
        out[(sigma > low) & (sigma <= high)] = name
    return out


def _group_keys(meta: pd.DataFrame, bins: GroupBins) -> dict[str, pd.Series]:
    """grouping name -> per-task level (strings), for the columns ``meta`` has."""
    keys: dict[str, pd.Series] = {"all": pd.Series("all", index=meta.index)}
    if "class_name" in meta:  # the reader's DataFrame names the classes
        keys["class"] = meta["class_name"].astype(str)
    elif "class_id" in meta:
        keys["class_id"] = meta["class_id"].astype(int).astype(str)
    if "range_m" in meta:
        band = pd.cut(meta["range_m"].astype(float), bins=list(bins.range_bins_m), right=False)
        keys["range_band_m"] = band.astype(str)
    if "moving_share" in meta:
        keys[f"moving_share>{bins.moving_share_gt:g}"] = (meta["moving_share"] > bins.moving_share_gt).astype(str)
    if "overlap" in meta:
        keys[f"overlap<{bins.overlap_lt:g}"] = (meta["overlap"] < bins.overlap_lt).astype(str)
    if "foliage_share" in meta:
        keys[f"foliage_share>{bins.foliage_share_gt:g}"] = (meta["foliage_share"] > bins.foliage_share_gt).astype(str)
    if "placement_sigma_m" in meta:
        keys["placement_band"] = pd.Series(placement_band(meta["placement_sigma_m"]), index=meta.index)
    return keys


def group_metrics(
    meta: pd.DataFrame,
    translation=None,
    t_true=None,
    U=None,
    L=None,
    *,
    bias_score=None,
    bias_label=None,
    bins: GroupBins = GroupBins(),
) -> pd.DataFrame:
    """Metrics broken down by groups of voxels: a tidy table, one row per (grouping, level).

    meta: per-task metadata, B rows in task order (e.g. ``VoxelSplit.to_dataframe()``); used
    columns, where present: ``class_id``, ``range_m`` (cut into ``bins.range_bins_m``),
    ``moving_share`` (> ``bins.moving_share_gt``), ``overlap`` (< ``bins.overlap_lt``),
    ``foliage_share`` (> ``bins.foliage_share_gt``), ``placement_sigma_m`` (its
    :func:`placement_band`). A grouping ``"all"`` (level ``"all"``) is always there.
    translation, t_true: (B, 3) m, U: (B, 3, 3), L: (B, 3) bool: give all four for the
    translation metrics of :func:`translation_metrics` per group.
    bias_score: (B,) float, bias_label: (B,) bool: give both for ``n_biased``, ``auc`` and
    ``ap`` per group (NaN where a group holds only one class).
    Returns columns ``grouping, level, n`` then the metric columns.
    """
    if not isinstance(meta, pd.DataFrame):
        raise ValueError(f"group_metrics: meta must be a pandas DataFrame, got {type(meta).__name__}")
    parts = []
    translation_given = [x is not None for x in (translation, t_true, U, L)]
    if any(translation_given):
        if not all(translation_given):
            raise ValueError("group_metrics: give all of translation, t_true, U and L, or none")
        parts.append(translation_error_table(translation, t_true, U, L))
    if (bias_score is None) != (bias_label is None):
        raise ValueError("group_metrics: give both bias_score and bias_label, or neither")
    if bias_score is not None:
        score = _array(bias_score, "bias_score", (None,))
        label = _array(bias_label, "bias_label", (None,), bool)
        _same_length(bias_score=score, bias_label=label)
        parts.append(pd.DataFrame({"bias_score": score, "bias_label": label}))
    if not parts:
        raise ValueError("group_metrics: no predictions given (translation ... or bias_score ...)")
    table = pd.concat(parts, axis=1)
    if len(table) != len(meta):
        raise ValueError(f"group_metrics: meta has {len(meta)} rows, predictions have {len(table)}")
    table.index = meta.index
    rows = []
    for grouping, key in _group_keys(meta, bins).items():
        for level, sub in table.groupby(key, sort=True, observed=True):
            row = {"grouping": grouping, "level": str(level), "n": int(len(sub))}
            if "err_full_m" in sub:
                row.update({k: v for k, v in _summarise_errors(sub).items() if k != "n"})
            if "bias_score" in sub:
                labels = sub["bias_label"].to_numpy()
                row["n_biased"] = int(labels.sum())
                both = 0 < labels.sum() < len(labels)
                row["auc"] = float(roc_auc_score(labels, sub["bias_score"])) if both else np.nan
                row["ap"] = float(average_precision_score(labels, sub["bias_score"])) if both else np.nan
            rows.append(row)
    return pd.DataFrame(rows)


def _resampled_groups(caller: str, groups, n_resamples: int, confidence: float, **arrays) -> tuple[np.ndarray, int]:
    """The checks a group bootstrap shares: ``groups`` (n,) as long as each of ``arrays``, ``n_resamples`` and
    ``confidence``; returns each task's group index (0..K-1) and K, raising ValueError naming ``caller`` when fewer
    than 2 groups."""
    g = np.asarray(groups)
    if g.ndim != 1:
        raise ValueError(f"evaluation: input 'groups' has shape {g.shape}, expected (n,)")
    _same_length(**arrays, groups=g)
    if n_resamples < 1 or not 0 < confidence < 1:
        raise ValueError(f"{caller}: need n_resamples >= 1 and 0 < confidence < 1, got {n_resamples}, {confidence}")
    _, group_of = np.unique(g, return_inverse=True)
    group_of = group_of.reshape(-1)
    k = int(group_of.max()) + 1
    if k < 2:
        raise ValueError(f"{caller}: need at least 2 groups to resample, got {k}")
    return group_of, k


def _percentile_interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    """The ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles (numpy's linear interpolation)."""
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def bootstrap_rms_ratio(
    errors_a,
    errors_b,
    groups,
    rng: np.random.Generator,
    *,
    n_resamples: int = DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> dict[str, float]:
    """RMS(a) / RMS(b) over the same tasks, with a percentile bootstrap interval that resamples groups.

    errors_a, errors_b: (B,) or (B, d) float per-task errors of two estimators (m; e.g. ``e[:, :2]``
    for the horizontal error), the squared norm of each row counted; groups: (B,) int group of
    each task (``class_id`` for object datasets). The ratio is ``sqrt(sum |e_a|^2 / sum |e_b|^2)``.
    Each of ``n_resamples`` resamples draws the K groups present K times with replacement (a
    group drawn twice counts its tasks twice) and recomputes the ratio over the drawn tasks; the
    interval is the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles of those
    ratios (numpy's linear interpolation). Randomness only from ``rng``. Tasks of one group move
    together, so the interval reflects how much the ratio depends on which classes were drawn.

    Returns ``ratio``, ``low``, ``high``, ``n_groups`` (K), ``n_resamples``, ``confidence``.
    Raises ValueError when the inputs disagree in length, K < 2, or ``errors_b`` is all zero.
    """
    a = _array(errors_a, "errors_a", (None,) if np.ndim(errors_a) == 1 else (None, None))
    b = _array(errors_b, "errors_b", (None,) if np.ndim(errors_b) == 1 else (None, None))
    group_of, k = _resampled_groups("bootstrap_rms_ratio", groups, n_resamples, confidence, errors_a=a, errors_b=b)
    sq_a = (a.reshape(len(a), -1) ** 2).sum(axis=1)
    sq_b = (b.reshape(len(b), -1) ** 2).sum(axis=1)
    sum_a = np.bincount(group_of, weights=sq_a, minlength=k)  # (K,) per-group sums of squared errors
    sum_b = np.bincount(group_of, weights=sq_b, minlength=k)
    if sum_b.sum() == 0:
        raise ValueError("bootstrap_rms_ratio: errors_b are all zero; the ratio is undefined")
    draws = rng.multinomial(k, np.full(k, 1.0 / k), size=n_resamples)  # (R, K) times each group is drawn
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.sqrt((draws @ sum_a) / (draws @ sum_b))  # the task counts cancel in RMS_a / RMS_b
    low, high = _percentile_interval(ratios, confidence)
    return {
        "ratio": float(np.sqrt(sum_a.sum() / sum_b.sum())),
        "low": float(low),
        "high": float(high),
        "n_groups": k,
        "n_resamples": int(n_resamples),
        "confidence": float(confidence),
    }


def _group_pair_counts(score: np.ndarray, label: np.ndarray, group_of: np.ndarray, k: int) -> np.ndarray:
    """(K, K) ``C[g, h]``: pairs (positive of group g, negative of group h) the score orders correctly, ties
    counting one half: the AUC of any reweighting of the groups is ``w C w / ((w P)(w N))``."""
    counts = np.zeros((k, k))
    s_pos, g_pos = score[label], group_of[label]
    # the negatives sorted once by group, then by score: group h's are one contiguous, sorted run
    s_neg, g_neg = score[~label], group_of[~label]
    order = np.lexsort((s_neg, g_neg))
    s_neg, bounds = s_neg[order], np.searchsorted(g_neg[order], np.arange(k + 1))
    for h in range(k):
        negatives = s_neg[bounds[h] : bounds[h + 1]]
        if not len(negatives):
            continue
        below = np.searchsorted(negatives, s_pos, side="left")
        ties = np.searchsorted(negatives, s_pos, side="right") - below
        counts[:, h] = np.bincount(g_pos, weights=below + 0.5 * ties, minlength=k)
    return counts


def bootstrap_auc_difference(
    scores_a,
    scores_b,
    labels,
    groups,
    rng: np.random.Generator,
    *,
    n_resamples: int = DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> dict[str, float]:
    """AUC(a) - AUC(b) of two detectors on the same tasks, with a percentile bootstrap interval that resamples groups.

    scores_a, scores_b: (B,) bias scores (higher: more likely biased); labels: (B,) bool; groups: (B,) int
    (``frame`` for scene tasks: a scan pair's voxels move together). Each resample draws the K groups K times
    with replacement, the same draw for both detectors (a paired comparison), and recomputes both AUCs
    exactly over the drawn tasks (Mann-Whitney, ties one half) from per-group pair counts, so a resample
    costs O(K^2), not a sort. Randomness only from ``rng``.

    Returns ``difference``, ``auc_a``, ``auc_b``, ``low``, ``high``, ``n_groups``, ``n_resamples``,
    ``confidence``. Raises ValueError when the lengths disagree, K < 2, or the labels hold one class.
    """
    a = _array(scores_a, "scores_a", (None,))
    b = _array(scores_b, "scores_b", (None,))
    y = _array(labels, "labels", (None,), bool)
    group_of, k = _resampled_groups(
        "bootstrap_auc_difference", groups, n_resamples, confidence, scores_a=a, scores_b=b, labels=y
    )
    if y.all() or not y.any():
        raise ValueError("bootstrap_auc_difference: the labels hold one class only; the AUC is undefined")
    n_pos = np.bincount(group_of, weights=y, minlength=k)
    n_neg = np.bincount(group_of, weights=~y, minlength=k)
    c_a, c_b = (_group_pair_counts(s, y, group_of, k) for s in (a, b))
    draws = rng.multinomial(k, np.full(k, 1.0 / k), size=n_resamples).astype(np.float64)  # (R, K)
    pairs = (draws @ n_pos) * (draws @ n_neg)
    with np.errstate(divide="ignore", invalid="ignore"):
        auc_a = ((draws @ c_a) * draws).sum(axis=1) / pairs
        auc_b = ((draws @ c_b) * draws).sum(axis=1) / pairs
    low, high = _percentile_interval((auc_a - auc_b)[pairs > 0], confidence)
    full_a, full_b = c_a.sum() / (y.sum() * (~y).sum()), c_b.sum() / (y.sum() * (~y).sum())
    return {
        "difference": float(full_a - full_b),
        "auc_a": float(full_a),
        "auc_b": float(full_b),
        "low": float(low),
        "high": float(high),
        "n_groups": k,
        "n_resamples": int(n_resamples),
        "confidence": float(confidence),
    }


#: Statistics :func:`bootstrap_frames` computes over the frames of each resample, from (R, F, d) values.
FRAME_STATISTICS = {
    "rms": lambda v: np.sqrt(np.mean(np.sum(v**2, axis=2), axis=1)),  # RMS of the row norm
    "mean": lambda v: np.mean(v[:, :, 0], axis=1),
    "median": lambda v: np.median(v[:, :, 0], axis=1),
}


def bootstrap_frames(
    values,
    statistic: str,
    rng: np.random.Generator,
    *,
    n_resamples: int = DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> dict[str, float]:
    """A statistic over frames with a percentile bootstrap interval that resamples the frames.

    values: (F,) or (F, d) float, one row per frame (e.g. forward errors, m; or (F, 3) translation
    errors, whose norm the ``"rms"`` counts); statistic: ``"rms"`` (``sqrt(mean |v|^2)``),
    ``"mean"`` or ``"median"`` (of a (F,) column). Each of ``n_resamples`` resamples draws F frames
    with replacement and recomputes the statistic; the interval is the ``(1 - confidence) / 2`` and
    ``(1 + confidence) / 2`` percentiles (numpy's linear interpolation). Randomness only from
    ``rng``: two calls with generators of the same seed on equally many frames draw the same
    frames (a paired comparison of two methods on the same pairs).

    Returns ``value``, ``low``, ``high``, ``n`` (F), ``n_resamples``, ``confidence``. Raises
    ValueError for an unknown statistic, no frames, or non-finite values (drop them first).
    """
    if statistic not in FRAME_STATISTICS:
        raise ValueError(f"bootstrap_frames: statistic must be one of {sorted(FRAME_STATISTICS)}, got {statistic!r}")
    v = _array(values, "values", (None,) if np.ndim(values) == 1 else (None, None))
    v = v.reshape(len(v), -1)
    if len(v) == 0:
        raise ValueError("bootstrap_frames: no frames")
    if statistic != "rms" and v.shape[1] != 1:
        raise ValueError(f"bootstrap_frames: {statistic!r} takes one value per frame, got shape {v.shape}")
    if n_resamples < 1 or not 0 < confidence < 1:
        raise ValueError(
            f"bootstrap_frames: need n_resamples >= 1 and 0 < confidence < 1, got {n_resamples}, {confidence}"
        )
    f = FRAME_STATISTICS[statistic]
    draws = rng.integers(0, len(v), size=(n_resamples, len(v)))  # (R, F) frames drawn
    stats = f(v[draws])
    low, high = _percentile_interval(stats, confidence)
    return {
        "value": float(f(v[None])[0]),
        "low": float(low),
        "high": float(high),
        "n": len(v),
        "n_resamples": int(n_resamples),
        "confidence": float(confidence),
    }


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


# --------------------------------------------------------------------------------------
# registration (trajectory / sequence) error
# --------------------------------------------------------------------------------------


def pose_errors(T_est, T_true) -> np.ndarray:
    """6-DoF errors of estimated corrections.

    T_est, T_true: (F, 4, 4) float64 rigid transforms (keyframe frame). Returns (F, 6)
    float64 ``(e_tx, e_ty, e_tz, e_rx, e_ry, e_rz)``: ``t_est - t_true`` in m (x forward)
    and the rotation vector of ``R_est R_true^T`` in rad.
    """
    T_est = _array(T_est, "T_est", (None, 4, 4))
    T_true = _array(T_true, "T_true", (None, 4, 4))
    _same_length(T_est=T_est, T_true=T_true)
    e_t = T_est[:, :3, 3] - T_true[:, :3, 3]
    dR = T_est[:, :3, :3] @ np.transpose(T_true[:, :3, :3], (0, 2, 1))
    e_r = Rotation.from_matrix(dR).as_rotvec()
    return np.concatenate([e_t, e_r], axis=1)


def nees(errors, covariance, *, rtol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Normalised estimation error squared ``e^T P^-1 e`` per frame, and its degrees of freedom.

    errors: (F, d) float64; covariance: (F, d, d) float64, symmetric positive semi-definite.
    A covariance of rank r < d (a solver that dropped directions predicts no variance along
    them) is inverted on its range only (pseudo-inverse), and that frame has r degrees of
    freedom: eigenvalues below ``rtol`` times the largest count as zero.
    Returns ``(nees (F,), dof (F,) int)``; for a well-specified estimator mean(nees) ~ mean(dof).
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 2:
        raise ValueError(f"nees: errors has shape {e.shape}, expected (F, d)")
    P = _array(covariance, "covariance", (len(e), e.shape[1], e.shape[1]))
    w, V = np.linalg.eigh(0.5 * (P + np.transpose(P, (0, 2, 1))))
    if (w < -1e-9 * np.abs(w).max(axis=1, keepdims=True)).any():
        raise ValueError("nees: covariance is not positive semi-definite in some frames")
    keep = w > rtol * w.max(axis=1, keepdims=True)
    proj = np.einsum("fji,fj->fi", V, e)  # error in the covariance's eigen frame
    inv_w = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    return np.sum(proj**2 * inv_w, axis=1), keep.sum(axis=1)


def frame_error_table(T_est, T_true, covariance=None, *, sigma_bound: float = DEFAULT_SIGMA_BOUND) -> pd.DataFrame:
    """One row per frame (scan pair) with its pose errors and, given a covariance, its consistency.

    T_est, T_true: (F, 4, 4) estimated and true corrections (each frame is one keyframe /
    new-scan pair, so its error is that pair's relative pose error); covariance: (F, 6, 6)
    predicted covariance of ``(tx, ty, tz, rx, ry, rz)`` (m, rad) or None.
    Columns: ``err_x_m`` (= the forward error), ``err_y_m``, ``err_z_m``, ``err_rx_rad``..``err_rz_rad``,
    ``translation_err_m`` (norm), ``rotation_err_rad`` (angle); with a covariance also
    ``sigma_x_m`` (predicted forward standard deviation), ``within_bound_x`` (``|e_x| <=
    sigma_bound * sigma_x``), ``nees``/``nees_dof`` (6-DoF), ``nees_translation``/``nees_translation_dof``
    (3-DoF translation block) and ``within_bound`` (6-DoF NEES below the chi-square quantile with
    the probability of a 1-D ``sigma_bound`` interval, 95.45 % for 2 sigma).
    """
    e = pose_errors(T_est, T_true)
    table = pd.DataFrame(
        {
            "err_x_m": e[:, 0],
            "err_y_m": e[:, 1],
            "err_z_m": e[:, 2],
            "err_rx_rad": e[:, 3],
            "err_ry_rad": e[:, 4],
            "err_rz_rad": e[:, 5],
            "translation_err_m": np.linalg.norm(e[:, :3], axis=1),
            "rotation_err_rad": np.linalg.norm(e[:, 3:], axis=1),
        }
    )
    if covariance is not None:
        P = _array(covariance, "covariance", (len(e), 6, 6))
        n6, d6 = nees(e, P)
        n3, d3 = nees(e[:, :3], P[:, :3, :3])
        sigma_x = np.sqrt(np.clip(P[:, 0, 0], 0.0, None))
        prob = chi2.cdf(sigma_bound**2, df=1)  # P(|N(0,1)| <= sigma_bound)
        table["sigma_x_m"] = sigma_x
        table["within_bound_x"] = np.abs(e[:, 0]) <= sigma_bound * sigma_x
        table["nees"] = n6
        table["nees_dof"] = d6
        table["nees_translation"] = n3
        table["nees_translation_dof"] = d3
        table["within_bound"] = n6 <= chi2.ppf(prob, df=np.maximum(d6, 1))
    return table


def _summarise_frames(table: pd.DataFrame) -> dict[str, float]:
    out = {
        "n_frames": int(len(table)),
        "rms_forward_m": float(np.sqrt(np.mean(table["err_x_m"] ** 2))),
        "mean_abs_forward_m": float(np.mean(np.abs(table["err_x_m"]))),
        "rms_translation_m": float(np.sqrt(np.mean(table["translation_err_m"] ** 2))),
        "median_translation_m": float(np.median(table["translation_err_m"])),
        "rms_rotation_rad": float(np.sqrt(np.mean(table["rotation_err_rad"] ** 2))),
        "median_rotation_rad": float(np.median(table["rotation_err_rad"])),
    }
    if "nees" in table:
        out.update(
            {
                "mean_nees": float(table["nees"].mean()),
                "mean_nees_dof": float(table["nees_dof"].mean()),
                "mean_nees_translation": float(table["nees_translation"].mean()),
                "mean_nees_translation_dof": float(table["nees_translation_dof"].mean()),
                "share_within_bound_x": float(table["within_bound_x"].mean()),
                "share_within_bound": float(table["within_bound"].mean()),
            }
        )
    return out


def trajectory_metrics(T_est, T_true, covariance=None, *, sigma_bound: float = DEFAULT_SIGMA_BOUND) -> dict[str, float]:
    """Scan-registration metrics over frames (the paper's Table II is ``rms_forward_m``).

    T_est, T_true: (F, 4, 4); covariance: (F, 6, 6) or None (see :func:`frame_error_table`).
    Returns ``n_frames``, ``rms_forward_m``, ``mean_abs_forward_m``, ``rms_translation_m``,
    ``median_translation_m``, ``rms_rotation_rad``, ``median_rotation_rad``; with a covariance
    also ``mean_nees`` (~ ``mean_nees_dof`` = 6 when consistent), ``mean_nees_translation``
    (~ 3), ``share_within_bound_x`` and ``share_within_bound`` (~ 0.9545 for 2 sigma).
    """
    return _summarise_frames(frame_error_table(T_est, T_true, covariance, sigma_bound=sigma_bound))


def sequence_metrics(
    T_est, T_true, sequence, covariance=None, *, sigma_bound: float = DEFAULT_SIGMA_BOUND
) -> pd.DataFrame:
    """:func:`trajectory_metrics` per sequence and over all frames: one row per sequence, then ``"all"``.

    sequence: (F,) int, the frames table's ``sequence`` field. Columns ``sequence`` then the metrics.
    """
    table = frame_error_table(T_est, T_true, covariance, sigma_bound=sigma_bound)
    seq = np.asarray(sequence)
    if seq.shape != (len(table),):
        raise ValueError(f"sequence_metrics: sequence has shape {seq.shape}, expected ({len(table)},)")
    rows = [{"sequence": str(s), **_summarise_frames(sub)} for s, sub in table.groupby(seq, sort=True)]
    rows.append({"sequence": "all", **_summarise_frames(table)})
    return pd.DataFrame(rows)


#: The KITTI odometry devkit's segment lengths (m) and the frames between the segments' first frames.
KITTI_SEGMENT_LENGTHS_M: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
KITTI_SEGMENT_STEP = 10


def odometry_errors(poses_est, poses_true) -> dict:
    """Whole-trajectory errors of an odometry, by the definitions of the published tables.

    poses_est, poses_true: (K, 4, 4) float, each scan's pose in the first scan's frame (the first is the identity
    or is made so: both are re-expressed from their own first pose). Returns:

    - ``ape_rms_m``: evo's APE, translation part, without alignment: RMS over scans of ``|t_est - t_true|``;
    - ``rpe_rms_m``: evo's RPE, translation part, over one-scan steps: RMS of the translation of
      ``inv(inv(T_true_k) T_true_k+1) inv(T_est_k) T_est_k+1``;
    - ``rte_percent``, ``rte_segments``: the KITTI devkit's translation error, the mean over every segment (a first
      frame every :data:`KITTI_SEGMENT_STEP` scans, each length of :data:`KITTI_SEGMENT_LENGTHS_M` of true path) of
      ``|t(inv(inv(E_a) E_b) inv(T_a) T_b)| / length``, in percent; NaN and 0 when the path is shorter than 100 m;
      ``rte_error_sum`` (the sum of the segments' errors / length, so sequences pool as the devkit does);
    - ``path_m``: the true path length, ``scans``.
    """
    E = _array(poses_est, "poses_est", (None, 4, 4))
    T = _array(poses_true, "poses_true", (len(E), 4, 4))
    E = np.linalg.inv(E[0]) @ E
    T = np.linalg.inv(T[0]) @ T
    ape = np.linalg.norm(E[:, :3, 3] - T[:, :3, 3], axis=1)
    step_true = np.linalg.inv(T[:-1]) @ T[1:]
    step_est = np.linalg.inv(E[:-1]) @ E[1:]
    rpe = np.linalg.norm((np.linalg.inv(step_true) @ step_est)[:, :3, 3], axis=1)
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1))])
    errors = []
    for a in range(0, len(T), KITTI_SEGMENT_STEP):
        for length in KITTI_SEGMENT_LENGTHS_M:
            beyond = np.flatnonzero(dist > dist[a] + length)
            if len(beyond) == 0:
                continue
            b = beyond[0]
            error = np.linalg.inv(np.linalg.inv(E[a]) @ E[b]) @ (np.linalg.inv(T[a]) @ T[b])
            errors.append(np.linalg.norm(error[:3, 3]) / length)
    return {
        "scans": len(T),
        "path_m": float(dist[-1]),
        "ape_rms_m": float(np.sqrt(np.mean(ape**2))),
        "rpe_rms_m": float(np.sqrt(np.mean(rpe**2))) if len(rpe) else np.nan,
        "rte_percent": float(100 * np.mean(errors)) if errors else np.nan,
        "rte_segments": len(errors),
        "rte_error_sum": float(np.sum(errors)),
    }


# --------------------------------------------------------------------------------------
# the Evaluator
# --------------------------------------------------------------------------------------

_EXPECTED_INPUT = {
    "translation": (
        "dict with 'translation': (B, 3) float predicted per-voxel translation, keyframe frame, m; "
        "'t_true': (B, 3) float; 'U': (B, 3, 3) float; 'L': (B, 3) bool"
    ),
    "detection": "dict with 'bias_score': (B,) float, higher = more likely biased; 'bias_label': (B,) bool, both classes present",
    "registration": (
        "dict with 'T_est': (F, 4, 4) float estimated corrections; 'T_true': (F, 4, 4) float true corrections "
        "(frames field T_correction); optional 'covariance': (F, 6, 6) float predicted covariance of "
        "(tx, ty, tz, rx, ry, rz), m and rad"
    ),
}


class Evaluator:
    """Scores one task from a dict of arrays and returns a dict of named scalar metrics.

    task: ``"translation"`` (:func:`translation_metrics`), ``"detection"``
    (:func:`detection_metrics`) or ``"registration"`` (:func:`trajectory_metrics`).
    See :attr:`expected_input_format` for the keys each expects::

        ev = Evaluator("detection")
        ev.eval({"bias_score": score, "bias_label": label})["auc"]
    """

    TASKS = tuple(_EXPECTED_INPUT)

    def __init__(
        self,
        task: str,
        *,
        fpr_targets: tuple[float, ...] = DEFAULT_FPR_TARGETS,
        false_alarm_rate: float = DEFAULT_FALSE_ALARM_RATE,
        sigma_bound: float = DEFAULT_SIGMA_BOUND,
    ):
        if task not in _EXPECTED_INPUT:
            raise ValueError(f"Evaluator: unknown task {task!r}, expected one of {self.TASKS}")
        self.task = task
        self.fpr_targets = tuple(fpr_targets)
        self.false_alarm_rate = float(false_alarm_rate)
        self.sigma_bound = float(sigma_bound)

    def __repr__(self) -> str:
        return f"Evaluator({self.task!r})"

    @property
    def expected_input_format(self) -> str:
        """What :meth:`eval` takes, in words."""
        return f"==== Expected input format of Evaluator({self.task!r})\n{_EXPECTED_INPUT[self.task]}"

    def eval(self, input_dict: Mapping[str, object]) -> dict[str, float]:
        """The task's metrics from ``input_dict`` (see :attr:`expected_input_format`)."""
        if not isinstance(input_dict, Mapping):
            raise ValueError(f"Evaluator({self.task!r}).eval: input must be a dict, got {type(input_dict).__name__}")
        d = input_dict
        missing = [k for k in self._required() if k not in d]
        if missing:
            raise ValueError(f"Evaluator({self.task!r}).eval: missing keys {missing}; {self.expected_input_format}")
        if self.task == "translation":
            return translation_metrics(d["translation"], d["t_true"], d["U"], d["L"])
        if self.task == "detection":
            return detection_metrics(
                d["bias_score"], d["bias_label"], fpr_targets=self.fpr_targets, false_alarm_rate=self.false_alarm_rate
            )
        return trajectory_metrics(d["T_est"], d["T_true"], d.get("covariance"), sigma_bound=self.sigma_bound)

    def _required(self) -> tuple[str, ...]:
        return {
            "translation": ("translation", "t_true", "U", "L"),
            "detection": ("bias_score", "bias_label"),
            "registration": ("T_est", "T_true"),
        }[self.task]


def evaluate_prediction(prediction, truth: Mapping[str, np.ndarray], **evaluator_options) -> dict[str, float]:
    """Translation and detection metrics of one estimator's :class:`~voxbench.estimators.Prediction`.

    prediction: has ``translation`` (B, 3) or None and ``bias_score`` (B,) or None;
    truth: arrays of the split with ``t_true``, ``U``, ``L`` and ``bias_label``
    (e.g. ``split.arrays(["t_true", "U", "L", "bias_label"])``). Runs the translation
    metrics when a translation is predicted and the detection metrics when a score is;
    the names do not clash (see :func:`translation_metrics`, :func:`detection_metrics`).
    """
    out: dict[str, float] = {}
    translation = getattr(prediction, "translation", None)
    score = getattr(prediction, "bias_score", None)
    if translation is None and score is None:
        raise ValueError("evaluate_prediction: the prediction has neither translation nor bias_score")
    if translation is not None:
        out.update(Evaluator("translation", **evaluator_options).eval({"translation": translation, **truth}))
    if score is not None:
        out.update(
            Evaluator("detection", **evaluator_options).eval(
                {"bias_score": score, "bias_label": truth.get("bias_label")}
            )
        )
    return out
