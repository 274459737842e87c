"""Moving-actor voxels found without trusting the current solution: a consensus of the voxels' own translations.

ICET's moving-object test (:func:`voxbench.scan.filters.moving_voxels`) judges a voxel by its residual at the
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
from types import SimpleNamespace

import numpy as np

from voxbench import evaluation as ev
from voxbench.d2d import compact
from voxbench.pose import skew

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


#: The consensus filter's threshold where none is chosen on validation (m): a car between two scans moves tens of
#: centimetres, the static votes agree to a few.
DEFAULT_CONSENSUS_THRESHOLD_M = 0.1


@dataclass(frozen=True)
class ConsensusFilter:
    """A voxel filter (``f(voxels, preliminary) -> keep``, :func:`voxbench.scan.icet.solve_scan_points`) that
    rejects the voxels whose :func:`consensus_scores` exceed ``threshold_m`` (m). Run it as the solver's
    ``pre_filter`` (or at ``filter_iteration=0``): the voxels are then placed by ``T_init``, and the consensus does
    not depend on any step of the solve. Equal thresholds make equal filters, so runs that share one share their
    steps (:func:`voxbench.scan.icet.solve_scan_variants`)."""

    threshold_m: float = DEFAULT_CONSENSUS_THRESHOLD_M

    def __post_init__(self):
        t = self.threshold_m
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating)) or not np.isfinite(t) or t <= 0:
            raise ValueError(f"ConsensusFilter: threshold_m must be a positive length in m, got {t!r}")

    def __call__(self, voxels, preliminary) -> np.ndarray:
        return consensus_scores(voxels.mean_ref, voxels.mean_new, voxels.U, voxels.L) <= self.threshold_m


# --------------------------------------------------------------------------------------
# the detection task, with intervals over scan pairs
# --------------------------------------------------------------------------------------

#: The detection table's scores: the consensus, and its floor, ICET's test as a score (the largest compact residual
#: at the placement, no fit: what :func:`voxbench.scan.filters.moving_voxels` thresholds at ``T_init``).
CONSENSUS_SCORE = "consensus at T_init"
PLACEMENT_SCORE = "compact residual at T_init (ICET's test, the floor)"
#: Resamples of the frame bootstrap of :func:`detection_rows` (each recomputes the ROC of every score).
DETECTION_RESAMPLES = 500


def placement_scores(mean_ref, mean_new, U, L) -> np.ndarray:
    """(V,) the largest compact residual ``max |L U^T (mean_ref - mean_new)|`` (m) of each voxel at its placement: ICET's
    moving-object test as a score, the floor of the detection task (it uses no fit)."""
    d = np.asarray(mean_ref, dtype=np.float64) - np.asarray(mean_new, dtype=np.float64)
    return np.abs(compact(d, U, L)).max(axis=1)


class _WeightedROC:
    """The ROC of one score over the voxels of some scan pairs, each pair counted ``w`` times (a frame-bootstrap
    resample): the voxels sorted once, each resample a few cumulative sums (exact, as if the drawn voxels were
    repeated; ties kept together as :func:`sklearn.metrics.roc_curve` keeps them)."""

    def __init__(self, score, label, share, n_returns):
        order = np.argsort(-np.asarray(score, dtype=np.float64), kind="stable")
        s = np.asarray(score, dtype=np.float64)[order]
        self.ends = np.r_[np.flatnonzero(np.diff(s) != 0), len(s) - 1]  # last voxel of each tie group
        self.order, self.label = order, np.asarray(label, dtype=bool)[order]
        share, n = np.asarray(share, dtype=np.float64)[order], np.asarray(n_returns, dtype=np.float64)[order]
        self.moving_returns, self.static_returns = share * n, (1 - share) * n

    def metrics(self, w) -> dict:
        """AUC, TPR at 1 % and 5 % false alarms, and the point IoU at the 5 % false-alarm threshold, with the voxels
        weighted by ``w`` (in the caller's order)."""
        w = np.asarray(w, dtype=np.float64)[self.order]
        pos = np.r_[0.0, np.cumsum(w * self.label)[self.ends]]
        neg = np.r_[0.0, np.cumsum(w * ~self.label)[self.ends]]
        tpr, fpr = pos / pos[-1], neg / neg[-1]
        i = int(np.searchsorted(fpr, ev.DEFAULT_FALSE_ALARM_RATE, side="right") - 1)  # as false_alarm_tradeoff
        tp = np.r_[0.0, np.cumsum(w * self.moving_returns)[self.ends]]
        fp = np.r_[0.0, np.cumsum(w * self.static_returns)[self.ends]]
        denominator = fp[i] + tp[-1]  # TP + FP + FN, FN = all moving returns - TP
        return {
            "auc": float(np.trapezoid(tpr, fpr)),
            "tpr_at_fpr_0.01": ev.tpr_at_fpr(fpr, tpr, 0.01),
            "tpr_at_fpr_0.05": ev.tpr_at_fpr(fpr, tpr, 0.05),
            "iou_at_fa_0.05": float(tp[i] / denominator) if denominator > 0 else float("nan"),
        }


def detection_rows(
    tasks,
    *,
    seed: int = 0,
    n_resamples: int = DETECTION_RESAMPLES,
    confidence: float = 0.95,
    extra_scores: dict | None = None,
) -> list:
    """The moving-voxel detection table of one split: one row per score (:data:`CONSENSUS_SCORE`, its floor
    :data:`PLACEMENT_SCORE`), each metric of :func:`moving_detection_metrics` (``auc``, ``tpr_at_fpr_0.01``,
    ``tpr_at_fpr_0.05``, ``iou_at_fa_0.05``) with a percentile bootstrap interval that resamples the scan pairs
    (``frame``: a pair's voxels move together; the same draws for both scores), and the consensus row's paired AUC
    difference from the floor with its interval (:func:`voxbench.evaluation.bootstrap_auc_difference`).

    tasks: a mapping (or TaskBatch-like object) with ``mean_ref``, ``mean_new``, ``U``, ``L``, ``frame``,
    ``moving_share``, ``count_ref``, ``count_new`` per voxel (a returns' count is ``count_ref + count_new``).
    extra_scores: {name: (V,) score} of other detectors of the same voxels (higher = more likely moving; e.g. the
    scan track's bias scores), each a row of its own after the consensus, with its AUC gain over the floor.
    With one scan pair the intervals are NaN (nothing to resample). Raises ValueError when no voxel, or every voxel,
    is moving (the task is then undefined).
    """
    get = tasks.get if hasattr(tasks, "get") else lambda k: getattr(tasks, k)
    arrays = [np.asarray(get(k)) for k in ("mean_ref", "mean_new", "U", "L")]
    batch = dict(zip(("mean_ref", "mean_new", "U", "L"), arrays))
    frame = np.asarray(get("frame"))
    share = np.asarray(get("moving_share"), dtype=np.float64)
    n = np.asarray(get("count_ref"), dtype=np.float64) + np.asarray(get("count_new"), dtype=np.float64)
    label = share >= MOVING_SHARE_LABEL
    if label.all() or not label.any():
        raise ValueError(f"detection_rows: {int(label.sum())} of {len(label)} voxels are moving; need both classes")
    scores = {
        CONSENSUS_SCORE: frame_consensus_scores(SimpleNamespace(**batch), frame),
        PLACEMENT_SCORE: placement_scores(*arrays),
    }
    for name, score in (extra_scores or {}).items():
        score = np.asarray(score, dtype=np.float64)
        if score.shape != label.shape or not np.isfinite(score).all():
            raise ValueError(f"detection_rows: score {name!r} is not {label.shape} finite values")
        scores[name] = score
    metrics = ("auc", "tpr_at_fpr_0.01", "tpr_at_fpr_0.05", "iou_at_fa_0.05")
    frames, rows_of = np.unique(frame, return_inverse=True)
    rows_of = rows_of.reshape(-1)
    rocs = {name: _WeightedROC(score, label, share, n) for name, score in scores.items()}
    rng = np.random.default_rng(seed)
    # one pair has no spread to resample: its figures come without intervals
    draws = rng.multinomial(
        len(frames), np.full(len(frames), 1.0 / len(frames)), size=n_resamples if len(frames) > 1 else 0
    )
    resampled = {name: {m: [] for m in metrics} for name in scores}
    for times in draws:
        w = times[rows_of]
        if not (w * label).any() or not (w * ~label).any():
            continue
        for name, roc in rocs.items():
            r = roc.metrics(w)
            for m in metrics:
                resampled[name][m].append(r[m])
    tail = 100 * (1 - confidence) / 2
    out = []
    for name, score in scores.items():
        full = rocs[name].metrics(np.ones(len(label)))
        row = {"score": name, "voxels": len(label), "moving": int(label.sum()), "frames": len(frames)}
        for m in metrics:
            low, high = (
                np.percentile(resampled[name][m], [tail, 100 - tail]) if resampled[name][m] else (np.nan, np.nan)
            )
            row.update({m: float(full[m]), f"{m}_low": float(low), f"{m}_high": float(high)})
        out.append(row)
    for row in out:  # every score but the floor: its paired AUC gain over the floor
        if row["score"] == PLACEMENT_SCORE:
            continue
        if len(frames) > 1:
            diff = ev.bootstrap_auc_difference(
                scores[row["score"]],
                scores[PLACEMENT_SCORE],
                label,
                frame,
                np.random.default_rng(seed),
                n_resamples=ev.DEFAULT_BOOTSTRAP_RESAMPLES,
                confidence=confidence,
            )
        else:
            floor_auc = next(r["auc"] for r in out if r["score"] == PLACEMENT_SCORE)
            diff = {"difference": row["auc"] - floor_auc, "low": np.nan, "high": np.nan}
        row.update(
            {
                "auc_minus_floor": diff["difference"],
                "auc_minus_floor_low": diff["low"],
                "auc_minus_floor_high": diff["high"],
            }
        )
    return out
