"""Per-voxel translation error: the error table (full and compact), its RMS summary, and the metrics
grouped by class, range band, placement band and cause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.metrics import average_precision_score, roc_auc_score

from voxbench.d2d import compact

from .inputs import _array, _same_length


DEFAULT_RANGE_BINS_M: tuple[float, ...] = (0.0, 10.0, 20.0, 40.0, np.inf)

#: Bands of a scene task's placement (the frames table's ``placement_sigma_m``, the horizontal sigma of the
#: error its new scan was placed with): name -> (low, high] in metres. ``converged`` is where the paper's
#: filter runs (a re-binned D2D solve's residual), ``far`` where a solve starts (the scan-level error, 20 cm).
PLACEMENT_BANDS_M: dict[str, tuple[float, float]] = {
    "converged": (0.0, 0.02),
    "middle": (0.02, 0.07),
    "far": (0.07, np.inf),
}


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
