"""Scan-registration error: per-frame pose errors, NEES against a covariance, the frame table and its
summaries per trajectory and sequence, and KITTI's odometry errors over segment lengths.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from .inputs import _array, _same_length


DEFAULT_SIGMA_BOUND = 2.0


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
