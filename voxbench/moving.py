"""Moving-actor voxels found without trusting the current solution: a consensus of the voxels' own translations.

ICET's moving-object test (:func:`voxbench.registration.moving_voxels`) judges a voxel by its residual at the
*current* pose. When a car's dense planar voxels carry much of the solve's information, the pose has already
followed the car by the time the test runs, and the test then flags the static scene. The consensus here asks
the voxels instead, at the initial placement ``T_init``, before any step: each voxel's D2D translation
``mean_ref - mean_new`` (its compact axes only) is a vote for the rigid correction, **one vote per voxel**
(not the precision of its mean, so a few precise voxels cannot outvote the scene), and a robust rigid fit to
the votes (:func:`consensus_fit`: iteratively reweighted least squares, Cauchy weights on a scale from the
votes' own median) finds the motion most voxels agree on. A voxel's score is its compact residual from that
fit (:func:`consensus_scores`); a moving actor's voxels disagree by about the actor's motion between scans.

:func:`moving_detection_metrics` scores any such per-voxel score as a detection task of its own against the
voxels' moving share (the share of their returns on a moving actor): ROC AUC, TPR at 1 % and 5 % false alarms,
and the point-level IoU of the moving class (SemanticKITTI's moving-object convention: a flagged voxel marks all
its returns moving; IoU = TP / (TP + FP + FN) over the returns of both scans).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voxbench import evaluation as ev
from voxbench.registration import skew

#: Cauchy's tuning constant (95 % efficiency under Gaussian noise), in units of the votes' robust scale.
CAUCHY_C = 2.3849
#: The scale never drops below this (m): votes that agree to the millimetre would otherwise make every voxel
#: an outlier of a few centimetres.
MIN_SCALE_M = 0.02
#: IRLS iterations of :func:`consensus_fit` (the weights settle within a few; the fit is linear in the motion).
CONSENSUS_ITERATIONS = 10
#: A voxel is moving in the detection task when at least this share of its returns (both scans) are on a moving
#: actor.
MOVING_SHARE_LABEL = 0.5


@dataclass(frozen=True)
class ConsensusFit:
    """A robust rigid fit to the voxels' votes: ``rotvec`` (3,) rad and ``translation`` (3,) m of the small correction
    ``x -> x + rotvec x x + translation`` that the voxels agree on; ``scale_m`` the votes' robust scale at the end;
    ``residual_m`` (V,) each voxel's compact residual norm from the fit; ``weight`` (V,) its final Cauchy weight."""

    rotvec: np.ndarray
    translation: np.ndarray
    scale_m: float
    residual_m: np.ndarray
    weight: np.ndarray


def consensus_fit(
    mean_ref,
    mean_new,
    U,
    L,
    *,
    iterations: int = CONSENSUS_ITERATIONS,
    min_scale_m: float = MIN_SCALE_M,
) -> ConsensusFit:
    """The rigid correction most voxels of one frame agree on, one vote per voxel.

    mean_ref, mean_new: (V, 3) float, the keyframe's and the placed new scan's voxel means (keyframe frame, m);
    U: (V, 3, 3) eigenvectors of the keyframe voxels (columns); L: (V, 3) bool compact axes. Voxel j votes
    ``d_j = mean_ref_j - mean_new_j`` on its compact axes ``P_j = L_j U_j^T``; the fit minimises
    ``sum_j w_j |P_j (d_j - t - w x mean_new_j)|^2`` (the motion linearised: the initial placement is close), with
    Cauchy weights ``w_j = 1 / (1 + (r_j / (c s))^2)`` of the residual norms ``r_j``, ``s = max(1.4826 median r,
    min_scale_m)``, from the zero motion (the initial placement). A voxel without a compact axis votes nothing
    (weight 0, residual 0).
    """
    mean_ref = np.asarray(mean_ref, dtype=np.float64)
    mean_new = np.asarray(mean_new, dtype=np.float64)
    U = np.asarray(U, dtype=np.float64)
    L = np.asarray(L, dtype=bool)
    V = len(mean_ref)
    for name, arr, shape in (("mean_new", mean_new, (V, 3)), ("U", U, (V, 3, 3)), ("L", L, (V, 3))):
        if arr.shape != shape:
            raise ValueError(f"consensus_fit: {name} has shape {arr.shape}, expected {shape} for {V} voxels")
    if iterations < 1:
        raise ValueError(f"consensus_fit: iterations must be >= 1, got {iterations}")
    P = np.swapaxes(U, 1, 2) * L[:, :, None]  # (V, 3, 3): rows = compact axes, zero rows elsewhere
    y = np.einsum("vij,vj->vi", P, mean_ref - mean_new)  # the votes
    # model: P (t + w x m) = P (t - [m]x w); parameters x = (w, t)
    A = np.concatenate([-np.einsum("vij,vjk->vik", P, skew(mean_new)), P], axis=2)  # (V, 3, 6)
    voting = L.any(axis=1)
    weight = voting.astype(np.float64)
    x = np.zeros(6)
    scale = min_scale_m
    for _ in range(iterations):
        r = np.linalg.norm(y - A @ x, axis=1)
        scale = max(1.4826 * float(np.median(r[voting])) if voting.any() else 0.0, min_scale_m)
        weight = np.where(voting, 1.0 / (1.0 + (r / (CAUCHY_C * scale)) ** 2), 0.0)
        H = np.einsum("v,vij,vik->jk", weight, A, A)
        g = np.einsum("v,vij,vi->j", weight, A, y)
        x = np.linalg.lstsq(H, g, rcond=None)[0]  # lstsq: a frame whose votes leave a direction free
    r = np.where(voting, np.linalg.norm(y - A @ x, axis=1), 0.0)
    return ConsensusFit(x[:3].copy(), x[3:].copy(), float(scale), r, weight)


def consensus_scores(mean_ref, mean_new, U, L, **options) -> np.ndarray:
    """(V,) float: each voxel's compact residual (m) from :func:`consensus_fit` of its frame: the moving score."""
    return consensus_fit(mean_ref, mean_new, U, L, **options).residual_m


def frame_consensus_scores(batch, frame, **options) -> np.ndarray:
    """:func:`consensus_scores` of the tasks of each frame of ``batch`` (a TaskBatch-like object with ``mean_ref``,
    ``mean_new``, ``U``, ``L``), fitted frame by frame (``frame``: (B,) int, the tasks' frame) -> (B,) float."""
    frame = np.asarray(frame)
    arrays = [np.asarray(getattr(batch, name)) for name in ("mean_ref", "mean_new", "U", "L")]
    out = np.zeros(len(frame))
    if len(frame) == 0:
        return out
    order = np.argsort(frame, kind="stable")  # the tasks grouped by frame once, not a mask per frame
    starts = np.flatnonzero(np.r_[True, np.diff(frame[order]) != 0])
    for rows in np.split(order, starts[1:]):
        out[rows] = consensus_scores(*(a[rows] for a in arrays), **options)
    return out


def moving_point_iou(flagged, moving_share, n_returns) -> float:
    """Point-level IoU of the moving class for voxel-wise flags: a flagged voxel marks all its ``n_returns`` returns
    moving, of which ``moving_share`` are (TP) and the rest are not (FP); the moving returns of unflagged voxels are
    missed (FN). NaN when no return is moving and none is flagged."""
    flagged = np.asarray(flagged, dtype=bool)
    share = np.asarray(moving_share, dtype=np.float64)
    n = np.asarray(n_returns, dtype=np.float64)
    tp = float(np.sum(share * n * flagged))
    fp = float(np.sum((1 - share) * n * flagged))
    fn = float(np.sum(share * n * ~flagged))
    return tp / (tp + fp + fn) if tp + fp + fn > 0 else float("nan")


def moving_detection_metrics(score, moving_share, n_returns, *, threshold_m: float | None = None) -> dict:
    """A moving score scored as a detection task: the label is ``moving_share >= MOVING_SHARE_LABEL``.

    score, moving_share, n_returns: (B,) per voxel (higher score = more likely moving; the share of its returns on a
    moving actor; its returns in both scans). Returns :func:`voxbench.evaluation.detection_metrics` (``auc``,
    ``tpr_at_fpr_0.01``, ``tpr_at_fpr_0.05``, ...) and ``iou_at_fa_0.05`` (:func:`moving_point_iou` flagging at the
    5 % false-alarm threshold); with ``threshold_m``, also ``iou_at_threshold`` and the false-alarm and detection
    rates there.
    """
    score = np.asarray(score, dtype=np.float64)
    share = np.asarray(moving_share, dtype=np.float64)
    label = share >= MOVING_SHARE_LABEL
    out = ev.detection_metrics(score, label)
    thr = out[f"threshold_at_fa_{ev.DEFAULT_FALSE_ALARM_RATE:g}"]
    out[f"iou_at_fa_{ev.DEFAULT_FALSE_ALARM_RATE:g}"] = moving_point_iou(score >= thr, share, n_returns)
    if threshold_m is not None:
        flagged = score > threshold_m
        out["iou_at_threshold"] = moving_point_iou(flagged, share, n_returns)
        out["false_alarm_rate_at_threshold"] = float(flagged[~label].mean()) if (~label).any() else float("nan")
        out["detection_rate_at_threshold"] = float(flagged[label].mean()) if label.any() else float("nan")
    return out


def consensus_filter(threshold_m: float):
    """A voxel filter (``f(voxels, preliminary) -> keep``, :func:`voxbench.registration.solve_scan_points`) that
    rejects the voxels whose :func:`consensus_scores` exceed ``threshold_m``. Run it at ``filter_iteration=0``: the
    voxels are then placed by ``T_init`` and the consensus does not depend on any step of the solve."""
    if not threshold_m > 0:
        raise ValueError(f"consensus_filter: threshold_m must be > 0, got {threshold_m!r}")

    def consensus(voxels, preliminary) -> np.ndarray:
        return consensus_scores(voxels.mean_ref, voxels.mean_new, voxels.U, voxels.L) <= threshold_m

    return consensus
