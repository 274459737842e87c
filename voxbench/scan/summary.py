"""The summaries of Table II: per method the RMS errors, the median time and the mean NEES with their bootstrap
intervals (:func:`summarize`), the odometry runs' (:func:`odometry_summary`) and the peers left out."""

from __future__ import annotations


import numpy as np
import pandas as pd

from voxbench import evaluation as ev
from voxbench.evaluation import BOOTSTRAP_SEED
from voxbench.scan.names import ODOMETRY_METHODS

# --------------------------------------------------------------------------------------
# the summary
# --------------------------------------------------------------------------------------

#: The summary's statistics: (name, statistic of :func:`voxbench.evaluation.bootstrap_frames`, columns).
SUMMARY_STATISTICS = (
    ("rms_forward_m", "rms", ["forward_m"]),
    ("rms_translation_m", "rms", ["forward_m", "lateral_m", "vertical_m"]),
    ("rms_rotation_rad", "rms", ["rotation_rad"]),
    ("median_ms", "median", ["ms"]),
    ("mean_nees_icet", "mean", ["nees_icet"]),
    ("mean_nees_sandwich", "mean", ["nees_sandwich"]),
)


def odometry_summary(trajectories: list[dict]) -> pd.DataFrame:
    """Per (dataset, method) of a table's odometry runs (``df.attrs["trajectories"]``, one
    :func:`voxbench.evaluation.odometry_errors` record per sequence): ``sequences``, ``scans``, ``path_m``, and the
    errors pooled over the sequences as their definitions pool them: ``ape_rms_m`` and ``rpe_rms_m`` (RMS over all
    scans / steps), ``rte_percent`` (the mean over all KITTI segments; NaN when no sequence is 100 m long),
    ``rte_segments``."""
    columns = [
        "dataset",
        "method",
        "sequences",
        "scans",
        "path_m",
        "ape_rms_m",
        "rpe_rms_m",
        "rte_percent",
        "rte_segments",
    ]
    if not trajectories:
        return pd.DataFrame(columns=columns)
    t = pd.DataFrame(trajectories)
    out = []
    for (dataset, method), g in t.groupby(["dataset", "method"], sort=False):
        steps = (g["scans"] - 1).clip(lower=0)
        segments = int(g["rte_segments"].sum())
        out.append(
            {
                "dataset": dataset,
                "method": method,
                "sequences": len(g),
                "scans": int(g["scans"].sum()),
                "path_m": float(g["path_m"].sum()),
                "ape_rms_m": float(np.sqrt((g["ape_rms_m"] ** 2 * g["scans"]).sum() / g["scans"].sum())),
                "rpe_rms_m": float(np.sqrt((g["rpe_rms_m"].fillna(0) ** 2 * steps).sum() / max(steps.sum(), 1))),
                "rte_percent": float(100 * g["rte_error_sum"].sum() / segments) if segments else np.nan,
                "rte_segments": segments,
            }
        )
    return pd.DataFrame(out).reindex(columns=columns)


def missing_peers(df: pd.DataFrame) -> dict[str, str]:
    """The peers :func:`run_scan_table` left out (not installed): {method: install message}."""
    return dict(df.attrs.get("missing_peers", {}))


def summarize(
    df: pd.DataFrame,
    *,
    seed: int = BOOTSTRAP_SEED,
    n_resamples: int = ev.DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """Per (dataset, method) of a :func:`run_scan_table` frame: the Table II figures with bootstrap intervals.

    Columns: ``dataset``, ``compensation``, ``method``, ``kind``, ``frames``, ``failures``;
    for each of :data:`SUMMARY_STATISTICS` the value and its ``_low`` / ``_high`` interval
    (:func:`voxbench.evaluation.bootstrap_frames` over the frames, ``n_resamples`` resamples,
    ``confidence``): ``rms_forward_m``, ``rms_translation_m`` (of the 3-d error's norm),
    ``rms_rotation_rad``, ``median_ms``, ``mean_nees_icet``, ``mean_nees_sandwich`` (over the frames
    with a finite NEES: not the failures, NaN for the peers), ``nees_frames`` (how many), ``mean_dof``
    (the covariances' mean rank, the NEES an honest covariance gives on average), ``mean_voxels``
    and ``mean_rejected``; ``note`` (a peer not installed: its install message, the figures NaN).
    Every statistic's resamples come from a generator seeded with ``seed``, so methods with the
    same frames are resampled on the same frames (paired).
    """
    out = []
    keys = list(dict.fromkeys(zip(df["dataset"], df["method"]))) if len(df) else []
    for dataset, method in keys:
        g = df[(df["dataset"] == dataset) & (df["method"] == method)]
        row = {
            "dataset": dataset,
            "compensation": g["compensation"].iloc[0],
            "method": method,
            "kind": g["kind"].iloc[0],
            "frames": len(g),
            "failures": int(g["failure"].astype(bool).sum()),
        }
        for name, statistic, cols in SUMMARY_STATISTICS:
            v = g[cols].to_numpy(dtype=np.float64)
            v = v[np.isfinite(v).all(axis=1)]
            if len(v) == 0:
                row.update({name: np.nan, f"{name}_low": np.nan, f"{name}_high": np.nan})
                continue
            b = ev.bootstrap_frames(
                v if len(cols) > 1 else v[:, 0],
                statistic,
                np.random.default_rng(seed),
                n_resamples=n_resamples,
                confidence=confidence,
            )
            row.update({name: b["value"], f"{name}_low": b["low"], f"{name}_high": b["high"]})
        nees = g["nees_sandwich"].to_numpy(dtype=np.float64)
        row["nees_frames"] = int(np.isfinite(nees).sum())
        row["mean_dof"] = float(g["dof_sandwich"].mean()) if g["dof_sandwich"].notna().any() else np.nan
        row["mean_voxels"] = float(g["n_voxels"].mean()) if g["n_voxels"].notna().any() else np.nan
        row["mean_rejected"] = float(g["n_rejected"].mean()) if g["n_rejected"].notna().any() else np.nan
        row["note"] = ""
        out.append(row)
    datasets = list(dict.fromkeys(df["dataset"])) if len(df) else [""]
    for method, message in missing_peers(df).items():
        for dataset in datasets:
            out.append(
                {
                    "dataset": dataset,
                    "method": method,
                    # a row's name starts with its method's ("kiss-icp-odometry (defaults)")
                    "kind": "odometry" if method.split(" ")[0] in ODOMETRY_METHODS else "peer",
                    "frames": 0,
                    "note": message,
                }
            )
    columns = ["dataset", "compensation", "method", "kind", "frames", "failures"]
    columns += [f"{n}{s}" for n, _, _ in SUMMARY_STATISTICS for s in ("", "_low", "_high")]
    columns += ["nees_frames", "mean_dof", "mean_voxels", "mean_rejected", "note"]
    return pd.DataFrame(out).reindex(columns=columns)
