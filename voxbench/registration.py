"""Scan-level D2D registration (ICET's Gauss-Newton on voxel distributions) with a voxel-filter hook.

Two solvers share one model. :func:`solve_scan_points` is ICET's: it takes the two scans and
the keyframe's voxelisation and, at every step, moves the new scan by the current pose and
re-assigns its points to the keyframe's voxels (what the scene benchmark and Table II use);
the voxel filter runs once, at a stated iteration (ICET's 7), on the voxels as re-binned
there. :func:`solve_scan` keeps the correspondences of a frame already cut into voxels at the
initial estimate (:class:`ScanVoxels`; the Gymnasium environment's solver) and finds the rigid
correction ``T`` (4x4, keyframe frame) that aligns the new scan as placed; its filter runs
after a preliminary convergence, as in the paper's Experiment II:

    solution = solve_scan_points(points_ref, points_new, voxelization, T_init)                   # ICET, no rejection
    solution = solve_scan_points(points_ref, points_new, voxelization, T_init, voxel_filter=sigma2_filter)
    solution, errors = register_scan_pair(pair, voxel_filter=combine_filters(sigma2_filter, dnn_filter))
    solution = solve_scan(voxels, voxel_filter=sigma2_filter)                                  # fixed correspondences
    rows = solve_scan_variants(points_ref, points_new, voxelization, T_init, {"2-sigma": dict(voxel_filter=sigma2_filter)})

:func:`solve_scan_variants` gives several :func:`solve_scan_points` of one pair (one per filter, as
Table II's rows), each equal to its solve alone, their common steps taken once.

Both report ICET's predicted covariance ``(H^T W H)^-1`` and a robust (sandwich) covariance
from the residuals at convergence; :func:`solution_nees` scores an error against either.

The model, per voxel ``j`` (ICET, McDermott & Rife): the new scan is moved by
``x -> R x + t`` and the residual is ``y_j = L_j U_j^T (mean_ref_j - (R mean_new_j + t))``
on the compact axes only (rows masked by ``L`` dropped), weighted by the inverse of the
projected covariance of the *means*,
``L U^T (cov_ref / count_ref + R cov_new R^T / count_new) U L^T``.
ICET weights each voxel by the covariance of its mean, so the point counts divide the
point covariances when they are given; without counts the covariances are used as they
are (then the predicted covariance is that of a one-point-per-voxel scan: too large by the
typical count, but the estimate is the same when all voxels hold alike counts).

The parameters are ``(tx, ty, tz, rx, ry, rz)``: a Gauss-Newton step ``(dt, dr)`` updates
``R <- Exp(dr) R`` (a small rotation about the keyframe origin, composed with scipy's
``Rotation``) and ``t <- t + dt``; the predicted covariance is the inverse of ``H^T W H``
over the kept voxels in that order (m, rad). The condition check eigen-decomposes
``H^T W H`` with the rotation part scaled by the RMS distance of the voxels from the origin
(so that both parts are in metres of displacement) and drops the directions whose
eigenvalue ratio to the largest is below ``condition_threshold``: no update is made along
them, the covariance is 0 along them (it is the pseudo-inverse on the kept directions;
their variance is unbounded) and they are reported in ``dropped_directions``.

Where :func:`solve_scan_points` differs from ICET's code (``python/ICET_spherical.py``,
``main_2``): the covariances of the means divide by the counts ``n`` (ICET: ``n - 1``); the
filter runs once and its rejections hold (ICET re-runs its DNN test at every step from 7 on, on
voxels it then re-admits); the steps run to convergence, not a fixed ``niter``; the moving-object
test keeps ICET's residual threshold and leaves out its yaw comparison (see :func:`moving_voxels`).

A voxel filter is any callable ``voxel_filter(voxels: ScanVoxels, preliminary: ScanSolution)
-> keep (V,) bool``; :func:`sigma2_filter` (Magnusson's residual test), :func:`monitor_filter`
(the paper's DNN monitor statistic around any translation estimator) and
:func:`combine_filters` (logical AND) build them.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import numbers
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench.pose import matmul_small, skew
from voxbench.d2d import monitor_statistic  # |L U^T (x_dnn - d2d_full)|, the one definition
from voxbench.sampling import draw_key, sample_per_voxel

DEFAULT_MAX_ITERATIONS = 30
DEFAULT_TOL_M = 1e-7
DEFAULT_CONDITION_THRESHOLD = 1e-5
DEFAULT_SIGMA2_K = 2.0
VARIANCE_FLOOR_M2 = 1e-12  # added to the combined covariance of the means, m^2 (1 micrometre std), keeps W finite

VoxelFilter = Callable[["ScanVoxels", "ScanSolution"], np.ndarray]


def _as(value, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
    a = np.asarray(value)
    if a.shape != shape:
        raise ValueError(f"ScanVoxels: field {name!r} has shape {a.shape}, expected {shape}")
    if dtype is bool:
        if a.dtype != bool and not np.isin(a, (0, 1)).all():
            raise ValueError(f"ScanVoxels: field {name!r} must be boolean, got dtype {a.dtype}")
        return a.astype(bool)
    a = a.astype(dtype)
    if not np.isfinite(a).all():
        raise ValueError(f"ScanVoxels: field {name!r} has non-finite values")
    return a


@dataclass(frozen=True)
class ScanVoxels:
    """The voxels of one frame, with fixed correspondences between the keyframe and the new scan.

    mean_ref: (V, 3) float64, keyframe points' mean per voxel, keyframe frame, m;
    cov_ref: (V, 3, 3) float64, their covariance, m^2;
    mean_new, cov_new: the same for the new scan as placed by the initial estimate (keyframe frame);
    U: (V, 3, 3) eigenvectors (columns) of cov_ref, eigenvalues ascending; L: (V, 3) bool compact axes;
    count_ref, count_new: (V,) int points per voxel, or None (then the covariances are not divided);
    batch: the voxels' TaskBatch (or any object with the schema's visible fields, V rows), for filters.
    """

    mean_ref: np.ndarray
    cov_ref: np.ndarray
    mean_new: np.ndarray
    cov_new: np.ndarray
    U: np.ndarray
    L: np.ndarray
    count_ref: np.ndarray | None = None
    count_new: np.ndarray | None = None
    batch: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        V = np.asarray(self.mean_ref).shape[0] if np.ndim(self.mean_ref) == 2 else -1
        if V < 0:
            raise ValueError(f"ScanVoxels: field 'mean_ref' has shape {np.shape(self.mean_ref)}, expected (V, 3)")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("mean_ref", _as(self.mean_ref, "mean_ref", (V, 3)))
        set_("cov_ref", _as(self.cov_ref, "cov_ref", (V, 3, 3)))
        set_("mean_new", _as(self.mean_new, "mean_new", (V, 3)))
        set_("cov_new", _as(self.cov_new, "cov_new", (V, 3, 3)))
        set_("U", _as(self.U, "U", (V, 3, 3)))
        set_("L", _as(self.L, "L", (V, 3), bool))
        if (self.count_ref is None) != (self.count_new is None):
            raise ValueError("ScanVoxels: give both count_ref and count_new, or neither")
        if self.count_ref is not None:
            for name in ("count_ref", "count_new"):
                c = _as(getattr(self, name), name, (V,))
                if (c < 1).any():
                    raise ValueError(
                        f"ScanVoxels: field {name!r} has {int((c < 1).sum())} voxels with fewer than 1 point"
                    )
                set_(name, c)
        if self.batch is not None:
            rows = len(self.batch) if hasattr(self.batch, "__len__") else len(np.asarray(self.batch.mean_ref))
            if rows != V:
                raise ValueError(f"ScanVoxels: batch has {rows} rows, the voxels {V}")

    def __len__(self) -> int:
        return len(self.mean_ref)

    @classmethod
    def from_batch(cls, batch, *, use_counts: bool = True) -> "ScanVoxels":
        """The voxels of a TaskBatch-like object (attributes ``mean_ref, cov_ref, mean_new, cov_new, U, L``
        and, with ``use_counts``, ``count_ref, count_new``), all rows of one frame; keeps ``batch``."""
        counts = {}
        if use_counts:
            counts = {"count_ref": batch.count_ref, "count_new": batch.count_new}
        return cls(
            batch.mean_ref, batch.cov_ref, batch.mean_new, batch.cov_new, batch.U, batch.L, **counts, batch=batch
        )

    def take(self, index) -> "ScanVoxels":
        """The voxels at ``index`` (int array or (V,) bool mask), the batch too (via its ``take``)."""
        idx = np.arange(len(self))[np.asarray(index)]
        kw = {k: getattr(self, k)[idx] for k in ("mean_ref", "cov_ref", "mean_new", "cov_new", "U", "L")}
        if self.count_ref is not None:
            kw.update(count_ref=self.count_ref[idx], count_new=self.count_new[idx])
        return ScanVoxels(**kw, batch=None if self.batch is None else _take_batch(self.batch, idx))


@dataclass(frozen=True)
class ScanSolution:
    """A solved frame.

    T: (4, 4) float64. From :func:`solve_scan`: the correction, keyframe frame, ``R x + t`` moves the
    new scan as placed onto the keyframe. From :func:`solve_scan_points` and
    :func:`register_scan_pair`: the pose of the new sensor in the keyframe frame (maps new-sensor
    points to the keyframe; compare with ``T_key_new``).
    covariance: (6, 6) float64 predicted (ICET) covariance ``(H^T W H)^-1`` of ``(tx, ty, tz, rx, ry, rz)``,
    m and rad: ``t`` of ``T`` and a rotation ``Exp(r) R`` in the keyframe frame (the errors of
    :func:`voxbench.evaluation.pose_errors`); 0 along ``dropped_directions``; NaN when ``failure``.
    kept: (V,) bool voxels used in the final solve (:func:`solve_scan_points`: V keyframe voxels);
    iterations: Gauss-Newton steps of the final solve (:func:`solve_scan_points`: of the whole solve);
    dropped_directions: (6, k) float64 unit columns, parameter directions left unconstrained by the
    condition check (k = 0..6); preliminary_T: (4, 4) the solution when the voxel filter ran (= T
    without a filter); converged: whether the last update fell below ``tol`` (False on failure).
    covariance_sandwich: (6, 6) float64 robust covariance from the residuals at convergence,
    ``(H^T W H)^-1 (sum_j H_j^T W_j r_j r_j^T W_j H_j) (H^T W H)^-1`` (see :func:`solve_scan_points`), or None.
    rejected: (V,) bool voxels the filter rejected (:func:`solve_scan_points`), or None.
    moving: (V,) bool voxels the moving-object test excluded at the last step, or None.
    filter_iteration: Gauss-Newton steps done when the filter ran, or None (no filter).
    failure: None, or why the solve failed (e.g. no voxel left with a compact axis): then ``T`` is
    the last estimate, the covariances are NaN and ``converged`` is False.
    T_placement: (4, 4) or None; set on the preliminary solution a filter of :func:`solve_scan_points`
    receives: the pose the filter's voxels were placed by (its ``T`` is then the identity correction).
    weights: (V,) float64 weights of the last step, the robust kernel's times the information cap's (0 for voxels
    it did not use), or None (neither): see :func:`geman_mcclure_weights`, :func:`information_cap_weights`.
    pre_rejected: (V,) bool voxels the pre-filter rejected before the first step (:func:`solve_scan_points`'s
    ``pre_filter``; also counted in ``rejected``), or None (no pre-filter).
    """

    T: np.ndarray
    covariance: np.ndarray
    kept: np.ndarray
    iterations: int
    dropped_directions: np.ndarray
    preliminary_T: np.ndarray
    converged: bool = True
    covariance_sandwich: np.ndarray | None = None
    rejected: np.ndarray | None = None
    moving: np.ndarray | None = None
    filter_iteration: int | None = None
    failure: str | None = None
    T_placement: np.ndarray | None = None
    weights: np.ndarray | None = None
    pre_rejected: np.ndarray | None = None

    @property
    def translation(self) -> np.ndarray:
        """(3,) t, m."""
        return self.T[:3, 3]

    @property
    def rotvec(self) -> np.ndarray:
        """(3,) rotation vector of R, rad."""
        return Rotation.from_matrix(self.T[:3, :3]).as_rotvec()


# --------------------------------------------------------------------------------------
# residuals and the linear system
# --------------------------------------------------------------------------------------


def voxel_residuals(voxels: ScanVoxels, T: np.ndarray) -> np.ndarray:
    """Compact residuals ``y_j = L U^T (mean_ref - (R mean_new + t))`` of every voxel at ``T``.

    T: (4, 4) correction. Returns (V, 3) float64, eigen frame of each keyframe voxel, m,
    masked (ambiguous) axes 0.
    """
    r = voxels.mean_ref - (voxels.mean_new @ T[:3, :3].T + T[:3, 3])
    return np.einsum("vji,vj->vi", voxels.U, r) * voxels.L


def geman_mcclure_weights(residuals: np.ndarray, scale_m: float) -> np.ndarray:
    """Geman-McClure IRLS weights ``(k^2 / (k^2 + |y|^2))^2`` of compact residuals ``y`` (n, 3), m; scale ``k`` m.

    1 for a voxel that agrees with the current pose, falling as ``(k / |y|)^4`` beyond ``k``: a voxel
    whose compact residual is 4k counts 1/289 as much as one at the pose. The same kernel as
    KISS-ICP's (on point distances); here on each voxel's compact residual, the quantity D2D minimises.
    """
    d2 = np.sum(np.asarray(residuals, dtype=np.float64) ** 2, axis=1)
    k2 = float(scale_m) ** 2
    return (k2 / (k2 + d2)) ** 2


def information_cap_weights(W: np.ndarray, cap: float) -> np.ndarray:
    """(n,) weights that cap each voxel's information at ``cap`` times the median voxel's: ``min(1, cap m / i_j)``
    with ``i_j = trace(W_j)`` (the precision of the voxel's mean along its compact axes, 1/m^2: its translation
    information) and ``m`` the median of the positive ``i_j``; 1 for a voxel with no information."""
    info = np.trace(np.asarray(W, dtype=np.float64), axis1=1, axis2=2)
    positive = info > 0
    if not positive.any():
        return np.ones(len(info))
    limit = float(cap) * float(np.median(info[positive]))
    return np.where(info > limit, limit / np.where(positive, info, 1.0), 1.0)


def _linear_system(
    voxels: ScanVoxels,
    active: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    kernel_scale_m: float | None = None,
    information_cap: float | None = None,
):
    """``A = sum H_j^T W_j H_j`` (6, 6) and the per-voxel gradients ``g_j = H_j^T W_j y_j`` (n, 6) over the active
    voxels at (R, t), and the weights (n,) folded into ``W_j``: the information cap's
    (:func:`information_cap_weights`) times the robust kernel's (ones without either)."""
    v = voxels
    p = v.mean_new[active] @ R.T  # new means rotated, keyframe frame
    r = v.mean_ref[active] - p - t
    cov_new = R @ v.cov_new[active] @ R.T
    cov_ref = v.cov_ref[active]
    if v.count_ref is not None:  # covariance of the means (ICET)
        cov_ref = cov_ref / v.count_ref[active, None, None]
        cov_new = cov_new / v.count_new[active, None, None]
    Ut = np.transpose(v.U[active], (0, 2, 1))
    L = v.L[active]
    S = Ut @ (cov_ref + cov_new + VARIANCE_FLOOR_M2 * np.eye(3)) @ v.U[active]  # eigen frame
    LL = L[:, :, None] & L[:, None, :]
    W = np.linalg.inv(np.where(LL, S, np.eye(3))) * LL  # inverse of the compact block, 0 elsewhere
    y = np.einsum("vij,vj->vi", Ut, r) * L
    weights = np.ones(len(p))
    if information_cap is not None:
        weights = information_cap_weights(W, information_cap)
    if kernel_scale_m is not None:
        weights = weights * geman_mcclure_weights(y, kernel_scale_m)
    if information_cap is not None or kernel_scale_m is not None:
        W = W * weights[:, None, None]
    J = np.concatenate([np.broadcast_to(-np.eye(3), (len(p), 3, 3)), skew(p)], axis=2)  # dr/d(dt, dr)
    H = Ut @ J * L[:, :, None]
    HtW = np.transpose(H, (0, 2, 1)) @ W
    return np.einsum("vij,vjk->ik", HtW, H), np.einsum("vij,vj->vi", HtW, y), weights


def _conditioned_inverse(A: np.ndarray, scale_m: float, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Pseudo-inverse of A (6, 6) on its well-conditioned directions, and the dropped directions (6, k)."""
    D = np.r_[np.ones(3), np.full(3, 1.0 / scale_m)]  # z = (t, scale * r) -> delta = D z
    A_s = D[:, None] * A * D[None, :]
    w, Vec = np.linalg.eigh(0.5 * (A_s + A_s.T))
    w_max = w.max()
    keep = w > threshold * w_max if w_max > 0 else np.zeros(6, dtype=bool)
    A_s_pinv = (Vec[:, keep] / w[keep]) @ Vec[:, keep].T
    A_pinv = D[:, None] * A_s_pinv * D[None, :]
    dropped = D[:, None] * Vec[:, ~keep]
    norms = np.linalg.norm(dropped, axis=0)
    return 0.5 * (A_pinv + A_pinv.T), dropped / np.where(norms > 0, norms, 1.0)


def _range_scale(mean_ref: np.ndarray) -> float:
    """RMS distance (m) of the informative keyframe means (V, 3) from the origin, 1 when there are none."""
    scale = float(np.sqrt(np.mean(np.sum(mean_ref**2, axis=1)))) if len(mean_ref) else 1.0
    return scale if scale > 0 else 1.0


@dataclass(frozen=True)
class _Step:
    """One Gauss-Newton step from (R, t): the new (R, t), the step length (m), the system's pseudo-inverse,
    dropped directions, the per-voxel gradients ``g_j`` (n, 6) and the compact residual rows used."""

    R: np.ndarray
    t: np.ndarray
    length_m: float
    A_pinv: np.ndarray
    dropped: np.ndarray
    g: np.ndarray
    n_rows: int
    weights: np.ndarray


def _gauss_newton_step(
    voxels, informative, R, t, scale, condition_threshold, kernel_scale_m=None, information_cap=None
) -> _Step:
    A, g, weights = _linear_system(voxels, informative, R, t, kernel_scale_m, information_cap)
    A_pinv, dropped = _conditioned_inverse(A, scale, condition_threshold)
    delta = -A_pinv @ g.sum(axis=0)
    R = (Rotation.from_rotvec(delta[3:]) * Rotation.from_matrix(R)).as_matrix()
    length = float(np.sqrt(np.sum(delta[:3] ** 2) + scale**2 * np.sum(delta[3:] ** 2)))
    return _Step(R, t + delta[:3], length, A_pinv, dropped, g, int(voxels.L[informative].sum()), weights)


def _sandwich(step: _Step) -> np.ndarray:
    """The robust covariance ``A^+ (sum_j g_j g_j^T) A^+`` of a step, times ``m / (m - k)`` (m residual rows, k
    constrained directions: the small-sample correction of the residuals' fit, HC1)."""
    meat = step.g.T @ step.g
    cov = step.A_pinv @ meat @ step.A_pinv
    k = 6 - step.dropped.shape[1]
    if step.n_rows > k:
        cov = cov * (step.n_rows / (step.n_rows - k))
    return 0.5 * (cov + cov.T)


def _gauss_newton(voxels, active, T0, max_iterations, tol, condition_threshold):
    informative = active & voxels.L.any(axis=1)
    scale = _range_scale(voxels.mean_ref[informative])
    R, t = T0[:3, :3].copy(), T0[:3, 3].copy()
    step, converged, iterations = None, False, 0
    for iterations in range(1, max_iterations + 1):
        step = _gauss_newton_step(voxels, informative, R, t, scale, condition_threshold)
        R, t = step.R, step.t
        if step.length_m < tol:
            converged = True
            break
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T, step.A_pinv, iterations, step.dropped, converged, _sandwich(step)


def _check_mask(mask, n: int, where: str) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != (n,):
        raise ValueError(f"{where}: keep mask has shape {m.shape}, expected ({n},)")
    if m.dtype != bool:
        raise ValueError(f"{where}: keep mask must be boolean, got dtype {m.dtype}")
    return m


def solve_scan(
    voxels: ScanVoxels,
    *,
    voxel_filter: VoxelFilter | None = None,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    tol: float = DEFAULT_TOL_M,
    condition_threshold: float = DEFAULT_CONDITION_THRESHOLD,
    initial_T: np.ndarray | None = None,
) -> ScanSolution:
    """Solve one frame by ICET-style D2D Gauss-Newton over 6 DoF (see the module docstring).

    voxels: the frame's V voxels; voxel_filter: ``f(voxels, preliminary) -> keep (V,) bool``
    called after the preliminary convergence on all voxels, then the kept voxels are
    re-solved from the preliminary solution; max_iterations: Gauss-Newton iterations per solve;
    tol: convergence on the update, m (rotation counted as displacement at the voxels'
    RMS range); condition_threshold: eigenvalue ratio (to the largest, of the range-scaled
    ``H^T W H``) below which a direction is dropped; initial_T: (4, 4) start, default identity
    (the new scan is already placed by the initial estimate).
    Returns a :class:`ScanSolution` (T, covariance (6, 6), kept (V,), iterations,
    dropped_directions (6, k), preliminary_T, covariance_sandwich (6, 6) from the final solve's
    residuals, as in :func:`solve_scan_points`). A filter that keeps no voxel with a compact axis
    fails the solve: ``converged`` False, ``failure`` says so, ``T`` is the preliminary solution,
    all six directions are dropped and the covariances are NaN (nothing was measured), as in
    :func:`solve_scan_points`.
    """
    if len(voxels) == 0:
        raise ValueError("solve_scan: the frame has no voxels")
    if max_iterations < 1:
        raise ValueError(f"solve_scan: max_iterations must be >= 1, got {max_iterations}")
    T0 = np.eye(4) if initial_T is None else np.asarray(initial_T, dtype=np.float64)
    if T0.shape != (4, 4):
        raise ValueError(f"solve_scan: initial_T has shape {T0.shape}, expected (4, 4)")
    all_voxels = np.ones(len(voxels), dtype=bool)
    T, cov, it, dropped, conv, sandwich = _gauss_newton(
        voxels, all_voxels, T0, max_iterations, tol, condition_threshold
    )
    preliminary = ScanSolution(T, cov, all_voxels, it, dropped, T, conv, covariance_sandwich=sandwich)
    if voxel_filter is None:
        return preliminary
    keep = _check_mask(voxel_filter(voxels, preliminary), len(voxels), f"solve_scan: voxel_filter {voxel_filter!r}")
    T, cov, it, dropped, conv, sandwich = _gauss_newton(
        voxels, keep, preliminary.T, max_iterations, tol, condition_threshold
    )
    failure = None
    if not (keep & voxels.L.any(axis=1)).any():  # nothing was left to solve with: a failure, not a convergence
        failure, conv = (
            f"the voxel filter kept {int(keep.sum())} of {len(voxels)} voxels, none with a compact axis",
            False,
        )
        cov, sandwich = np.full((6, 6), np.nan), np.full((6, 6), np.nan)
    return ScanSolution(
        T, cov, keep.copy(), it, dropped, preliminary.T, conv, covariance_sandwich=sandwich, failure=failure
    )


# --------------------------------------------------------------------------------------
# ICET: the new scan re-binned into the keyframe's voxels at every iteration
# --------------------------------------------------------------------------------------

DEFAULT_FILTER_ITERATION = 7  # ICET's start_filter_iter: the voxel filter runs after 7 Gauss-Newton steps
DEFAULT_REBIN_MAX_ITERATIONS = 30
DEFAULT_REBIN_TOL_M = 1e-6  # a point crossing a voxel bound moves a mean by ~1e-4 m: 1e-7 would never settle
DEFAULT_MOVING_THRESHOLD_M = 0.3  # ICET's RM_thresh, m
DEFAULT_MOVING_START_ITERATION = 4  # ICET's start_RM_iter
ROBUST_KERNELS = ("geman-mcclure",)
CYCLE_STEPS = 4  # a pose that comes back within tol of one of the last 4 steps' ends the solve (a limit cycle)


@dataclass(frozen=True, eq=False)
class KeyframeVoxels:
    """The keyframe side of a scan pair: fixed while the new scan is re-binned.

    voxelization: the keyframe :class:`~voxbench.voxels.Voxelization` (V voxels); points: (P, 3)
    float64 keyframe points, keyframe frame, m; count (V,) int64, mean (V, 3) m, cov (V, 3, 3) m^2:
    the keyframe statistics; eigvals (V, 3) ascending m^2, U (V, 3, 3) eigenvector columns, L (V, 3)
    bool compact axes (NaN / False where unusable); usable: (V,) bool voxels with at least
    ``min_points`` keyframe points; min_points: the least points a voxel needs in either scan;
    scale_m: RMS range of the usable voxels with a compact axis (the rotation's weight in the
    convergence test and the condition check).
    """

    voxelization: Any
    points: np.ndarray
    count: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    eigvals: np.ndarray
    U: np.ndarray
    L: np.ndarray
    usable: np.ndarray
    min_points: int
    scale_m: float

    @property
    def n_voxels(self) -> int:
        """V, the keyframe voxels."""
        return len(self.count)

    def shared(self, count_new: np.ndarray) -> np.ndarray:
        """(V,) bool: the voxels with at least ``min_points`` points in both scans (``count_new``: (V,) the new scan's)."""
        return self.usable & (count_new >= self.min_points)


def keyframe_voxels(points_ref, voxelization, *, min_points: int | None = None) -> KeyframeVoxels:
    """Statistics, ``U`` and ``L`` of the keyframe's voxels, computed once per pair (see :class:`KeyframeVoxels`).

    points_ref: (P, 3) float keyframe points, keyframe frame, m; voxelization: ``grid.fit(points_ref)``;
    min_points: least points per voxel in either scan (default: the grid's ``min_points``; at least 2,
    so that covariances exist).
    """
    from voxbench.voxels import compact_mask, eigen_axes, voxel_statistics

    points = np.asarray(points_ref, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"solve_scan_points: points_ref has shape {points.shape}, expected (P, 3)")
    voxel_of = np.asarray(voxelization.voxel_of)
    if voxel_of.shape != (len(points),):
        raise ValueError(
            f"solve_scan_points: the voxelization was fitted to {len(voxel_of)} points, points_ref has "
            f"{len(points)}; pass grid.fit(points_ref)"
        )
    if min_points is None:
        min_points = int(voxelization.grid.min_points)
    if int(min_points) != min_points or min_points < 1:
        raise ValueError(f"solve_scan_points: min_points must be an integer >= 1, got {min_points!r}")
    min_points = max(int(min_points), 2)
    V = voxelization.n_voxels
    s = voxel_statistics(points, voxel_of, V)
    usable = s.count >= min_points
    eigvals, U = eigen_axes(np.where(usable[:, None, None], s.cov, np.nan))
    L = compact_mask(voxelization, np.where(usable[:, None], s.mean, np.nan), eigvals, U)
    return KeyframeVoxels(
        voxelization,
        points,
        s.count,
        s.mean,
        s.cov,
        eigvals,
        U,
        L,
        usable,
        min_points,
        _range_scale(s.mean[usable & L.any(axis=1)]),
    )


def _strided_sample(voxel_of: np.ndarray, voxels: np.ndarray, n: int) -> np.ndarray:
    """(V', n) indices of n points per voxel of ``voxels``, evenly spaced in scan order (no randomness)."""
    pos = np.full(int(max(voxel_of.max(initial=-1), voxels.max(initial=-1))) + 2, -1, dtype=np.int64)
    pos[voxels] = np.arange(len(voxels))
    slot = np.where(voxel_of >= 0, pos[np.maximum(voxel_of, 0)], -1)
    member = np.flatnonzero(slot >= 0)
    order = member[np.argsort(slot[member], kind="stable")]
    counts = np.bincount(slot[member], minlength=len(voxels))
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    return order[starts[:, None] + (np.arange(n)[None, :] * counts[:, None]) // n]


def _filter_batch(kf: KeyframeVoxels, idx, mean_new, cov_new, count_new, placed, voxel_new, rng, n_points, frame):
    """The TaskBatch of keyframe voxels ``idx`` with the new scan placed (``placed`` (Q, 3), keyframe frame)."""
    from voxbench.data.batch import TaskBatch

    if rng is not None:
        cells = kf.voxelization.cell[idx]
        i_ref = sample_per_voxel(kf.voxelization.voxel_of, idx, n_points, draw_key(rng), ids=cells)
        i_new = sample_per_voxel(voxel_new, idx, n_points, draw_key(rng), ids=cells)
    else:
        i_ref = _strided_sample(kf.voxelization.voxel_of, idx, n_points)
        i_new = _strided_sample(voxel_new, idx, n_points)
    mean_ref = kf.mean[idx]
    p_ref = kf.points[i_ref] - mean_ref[:, None, :]
    p_new = placed[i_new] - mean_ref[:, None, :]
    vox = kf.voxelization
    return TaskBatch(
        points_ref=p_ref.astype(np.float32),
        points_new=p_new.astype(np.float32),
        U=kf.U[idx],
        eigvals=kf.eigvals[idx],
        L=kf.L[idx],
        mean_ref=mean_ref,
        mean_new=mean_new,
        cov_ref=kf.cov[idx],
        cov_new=cov_new,
        bounds_lo=vox.bounds_lo[idx],
        bounds_hi=vox.bounds_hi[idx],
        center=vox.centers[idx],
        d2d_full=mean_ref - mean_new,
        d2d_sampled=p_ref.mean(axis=1) - p_new.mean(axis=1),
        count_ref=kf.count[idx].astype(np.int32),
        count_new=np.asarray(count_new, dtype=np.int32),
        frame=np.full(len(idx), frame, dtype=np.int32),
        voxel=np.asarray(idx, dtype=np.int32),
    )


#: Share of the new scan's points that may have changed voxel above which a step re-bins every point.
FULL_REBIN_SHARE = 0.25
#: A partial re-bin is tried only when the points at the median range moved less than this since the last full one, m
#: (farther, most points may have changed voxel and the margins would be computed for nothing).
PARTIAL_REBIN_MOVE_M = 0.02
_MARGIN_EPS_M = 1e-9  # rounding allowance on the distance to a voxel bound, m


def assignment_margin(voxelization, points) -> np.ndarray:
    """Distance (m) each point may move without changing its voxel in ``voxelization.assign`` (a lower bound).

    points: (Q, 3) float, keyframe frame, m. Returns (Q,) float64 >= 0: the distance to the nearest
    bound that decides the point's voxel: cartesian, the faces of its cell; spherical, the azimuth
    half-planes and elevation cones of its spike (``r_xy sin(d_az)``, ``r sin(d_el)``), the range
    bounds of the spike's voxel and ``min_range_m`` (a point outside the elevation span: the span's
    cones). A point moved by less keeps its voxel (or its absence of one). 0 for other grids.
    """
    p = np.asarray(points, dtype=np.float64)
    grid = voxelization.grid
    with np.errstate(invalid="ignore"):
        if voxelization.kind == "cartesian":
            e = float(grid.edge_m)
            f = p / e - np.floor(p / e)
            margin = e * np.minimum(f, 1.0 - f).min(axis=1)
        elif voxelization.kind == "spherical":
            c = grid.to_grid_coords(p)
            r, az, el = c[:, 0], c[:, 1], c[:, 2]
            daz = 2 * np.pi / grid.n_azimuth
            f = (az + np.pi) / daz - np.floor((az + np.pi) / daz)
            d_az = np.minimum(np.minimum(f, 1.0 - f) * daz, np.pi / 2)
            lo, hi = grid.elevation_span_rad
            dele = (hi - lo) / grid.n_elevation
            e_bin = np.clip(np.floor((el - lo) / dele), 0, grid.n_elevation - 1)
            e_lo = lo + e_bin * dele
            d_el = np.minimum(np.minimum(np.abs(el - e_lo), np.abs(e_lo + dele - el)), np.pi / 2)
            margin = np.minimum(np.hypot(p[:, 0], p[:, 1]) * np.sin(d_az), r * np.sin(d_el))
            margin = np.minimum(margin, np.abs(r - grid.min_range_m))
            spike, _ = grid._spikes(c)
            lookup = np.full(grid.n_spikes, -1, dtype=np.int64)
            lookup[voxelization.cell] = np.arange(voxelization.n_voxels)
            v = lookup[spike]
            has = v >= 0
            vv = np.where(has, v, 0)
            if voxelization.n_voxels:
                d_r = np.minimum(np.abs(r - voxelization.bounds_lo[vv, 0]), np.abs(r - voxelization.bounds_hi[vv, 0]))
                margin = np.where(has, np.minimum(margin, d_r), margin)
        else:
            return np.zeros(len(p))
    return np.where(np.isfinite(margin), np.maximum(margin, 0.0), 0.0)


def _moments(points: np.ndarray, voxel: np.ndarray, anchor: np.ndarray, n_voxels: int):
    """Per-voxel count (V,), sum of ``p - anchor`` (V, 3) and of its products (V, 6: xx yy zz xy xz yz); voxel -1 ignored."""
    ok = voxel >= 0
    v = voxel[ok]
    d = points[ok] - anchor[v]
    count = np.bincount(v, minlength=n_voxels).astype(np.float64)
    s1 = np.stack([np.bincount(v, weights=d[:, k], minlength=n_voxels) for k in range(3)], axis=1)
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    s2 = np.stack([np.bincount(v, weights=d[:, a] * d[:, b], minlength=n_voxels) for a, b in pairs], axis=1)
    return count, s1, s2


class _Rebinner:
    """The new scan's voxels and per-voxel statistics at successive poses, equal to a full re-bin at each.

    A full re-bin places every point, assigns it (``voxelization.assign``) and records its
    :func:`assignment_margin`. At a later pose a point has moved by at most ``theta |p| + |dt|``
    (``theta`` the rotation angle between the two poses, ``p`` the point in the new sensor frame);
    only the points that moved at least their margin are re-assigned and their share of the sums
    updated. When more than :data:`FULL_REBIN_SHARE` of the points may have moved, the step
    re-bins all of them. Statistics are in the NEW sensor frame, summed about an anchor per voxel
    (the keyframe mean at the initial pose), so that far voxels keep their precision.
    """

    def __init__(self, kf: KeyframeVoxels, points_new: np.ndarray, T_init: np.ndarray):
        self.kf, self.points = kf, points_new
        self.norm = np.linalg.norm(points_new, axis=1)
        self.median_norm = float(np.median(self.norm)) if len(self.norm) else 0.0
        R0, t0 = T_init[:3, :3], T_init[:3, 3]
        self.anchor = np.where(kf.usable[:, None], (np.nan_to_num(kf.mean) - t0) @ R0, 0.0)
        self.ref = None  # the last full re-bin: R, t, voxel, placed, margin (computed when first needed), count, s1, s2
        self.voxel = None
        self.full_rebins = 0

    def copy(self) -> "_Rebinner":
        """A re-binner that goes on apart from this one (the last full re-bin's record copied: its margin is
        filled in place when first needed; the arrays are replaced, never changed, and stay shared)."""
        c = copy.copy(self)
        c.ref = None if self.ref is None else dict(self.ref)
        return c

    def _place(self, R, t, rows=None):

        pts = self.points if rows is None else self.points[rows]
        placed = matmul_small(pts, R.T)
        placed += t
        return placed

    def at(self, R: np.ndarray, t: np.ndarray):
        """VoxelStats (count (V,) int64, mean (V, 3), cov (V, 3, 3); new sensor frame) of the new scan at (R, t)."""
        V, kf, ref = self.kf.n_voxels, self.kf, self.ref
        if ref is not None:
            theta = float(np.linalg.norm(Rotation.from_matrix(R @ ref["R"].T).as_rotvec()))
            shift = float(np.linalg.norm(t - ref["t"]))
            if ref["margin"] is not None or theta * self.median_norm + shift < PARTIAL_REBIN_MOVE_M:
                if ref["margin"] is None:
                    ref["margin"] = assignment_margin(kf.voxelization, ref["placed"])
                rows = np.flatnonzero(self.norm * theta + shift + _MARGIN_EPS_M >= ref["margin"])
                if len(rows) <= FULL_REBIN_SHARE * len(self.points):
                    return self._partial(R, t, rows)
        placed = self._place(R, t)
        self.voxel = kf.voxelization.assign(placed)
        count, s1, s2 = _moments(self.points, self.voxel, self.anchor, V)
        self.ref = {
            "R": R.copy(),
            "t": t.copy(),
            "voxel": self.voxel,
            "placed": placed,
            "margin": None,
            "count": count,
            "s1": s1,
            "s2": s2,
        }
        self.full_rebins += 1
        return self._stats(count, s1, s2)

    def _partial(self, R, t, rows):
        """Re-assign only ``rows`` (the points that may have changed voxel since the last full re-bin)."""
        ref = self.ref
        voxel_a = ref["voxel"]
        new = self.kf.voxelization.assign(self._place(R, t, rows))
        self.voxel = voxel_a.copy()
        self.voxel[rows] = new
        changed = rows[new != voxel_a[rows]]
        count, s1, s2 = ref["count"], ref["s1"], ref["s2"]
        if len(changed):
            pts, V = self.points[changed], self.kf.n_voxels
            c_out, s1_out, s2_out = _moments(pts, voxel_a[changed], self.anchor, V)
            c_in, s1_in, s2_in = _moments(pts, self.voxel[changed], self.anchor, V)
            count, s1, s2 = count - c_out + c_in, s1 - s1_out + s1_in, s2 - s2_out + s2_in
        return self._stats(count, s1, s2)

    def _stats(self, count, s1, s2):
        from voxbench.voxels import VoxelStats

        n = np.rint(count).astype(np.int64)
        with np.errstate(invalid="ignore", divide="ignore"):
            m = s1 / count[:, None]
            mean = self.anchor + m
            c = (s2 - s1[:, [0, 1, 2, 0, 0, 1]] * m[:, [0, 1, 2, 1, 2, 2]]) / (count - 1)[:, None]
        c[n < 2] = np.nan
        mean[n < 1] = np.nan
        cov = c[:, [[0, 3, 4], [3, 1, 5], [4, 5, 2]]]
        return VoxelStats(count=n, mean=mean, cov=cov)

    def placement(self, R, t):
        """(placed (Q, 3) keyframe frame, voxel (Q,) int64) of the last :meth:`at` call's pose (R, t)."""
        return self._place(R, t), self.voxel


def _placed_voxels(
    kf: KeyframeVoxels,
    idx,
    s_new,
    R,
    t,
    placed=None,
    voxel_new=None,
    *,
    rng=None,
    points_per_voxel: int = 0,
    frame: int = 0,
) -> ScanVoxels:
    """ScanVoxels of keyframe voxels ``idx``, the new scan's statistics (new sensor frame) moved by (R, t) into the
    keyframe frame; with ``points_per_voxel`` > 0 also their TaskBatch (for filters)."""
    mean_new = s_new.mean[idx] @ R.T + t
    cov_new = R @ s_new.cov[idx] @ R.T
    batch = None
    if points_per_voxel > 0:
        batch = _filter_batch(
            kf, idx, mean_new, cov_new, s_new.count[idx], placed, voxel_new, rng, points_per_voxel, frame
        )
    return ScanVoxels(
        kf.mean[idx], kf.cov[idx], mean_new, cov_new, kf.U[idx], kf.L[idx], kf.count[idx], s_new.count[idx], batch=batch
    )


def moving_voxels(voxels: ScanVoxels, T: np.ndarray, threshold_m: float = DEFAULT_MOVING_THRESHOLD_M) -> np.ndarray:
    """ICET's moving-object test (``remove_moving``): voxels whose compact residual exceeds ``threshold_m`` on any axis.

    voxels: the frame's voxels; T: (4, 4) correction at which the residuals are taken
    (:func:`voxel_residuals`: ``|L U^T (mean_ref - (R mean_new + t))|``, m). Returns (V,) bool, True = moving.
    ICET also compares a yaw angle of the two voxel covariances (``R2Euler`` of ``sigma``, cutoff 0.1 rad);
    its code applies that to a transposed (3, 3, n) array, so it tests only the first three voxels'
    entries; it is left out here.
    """
    return (np.abs(voxel_residuals(voxels, T)) > threshold_m).any(axis=1)


def _failed(kf: KeyframeVoxels, R, t, steps, why: str, **fields) -> ScanSolution:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    nan = np.full((6, 6), np.nan)
    fields.setdefault("preliminary_T", T.copy())
    return ScanSolution(
        T,
        nan,
        np.zeros(kf.n_voxels, dtype=bool),
        steps,
        np.eye(6),
        converged=False,
        covariance_sandwich=nan.copy(),
        failure=why,
        **fields,
    )


def solve_scan_points(
    points_ref,
    points_new,
    voxelization,
    T_init,
    *,
    voxel_filter: VoxelFilter | None = None,
    pre_filter: VoxelFilter | None = None,
    filter_iteration: int = DEFAULT_FILTER_ITERATION,
    max_iterations: int = DEFAULT_REBIN_MAX_ITERATIONS,
    min_points: int | None = None,
    tol: float = DEFAULT_REBIN_TOL_M,
    condition_threshold: float = DEFAULT_CONDITION_THRESHOLD,
    remove_moving: bool = False,
    moving_threshold_m: float = DEFAULT_MOVING_THRESHOLD_M,
    moving_start_iteration: int = DEFAULT_MOVING_START_ITERATION,
    robust_kernel: str | None = None,
    kernel_scale_m: float | None = None,
    kernel_start_m: float | None = None,
    information_cap: float | None = None,
    rng: np.random.Generator | None = None,
    points_per_voxel: int | None = None,
    frame: int = 0,
    keyframe: KeyframeVoxels | None = None,
) -> ScanSolution:
    """Register a new scan to a keyframe as ICET does: the new scan re-binned into the keyframe's voxels at every step.

    points_ref: (P, 3) float keyframe points, keyframe frame, m; points_new: (Q, 3) float new-scan
    points, NEW sensor frame, m; voxelization: ``grid.fit(points_ref)``; T_init: (4, 4) initial pose of
    the new sensor in the keyframe frame. Each Gauss-Newton step places the new scan by the current
    pose (``points_new @ R.T + t``), re-assigns its points to the keyframe voxels
    (``voxelization.assign``), recomputes the new scan's voxel statistics (the keyframe's are fixed),
    drops voxels with fewer than ``min_points`` points in either scan (default: the grid's), and
    takes one step of :func:`solve_scan`'s model (same residuals, weights, condition check).

    voxel_filter: ``f(voxels, preliminary) -> keep`` run once, after ``filter_iteration`` steps
    (ICET's ``start_filter_iter`` = 7; at convergence if that comes sooner), on the voxels with
    enough points as re-binned there: ``voxels`` is a :class:`ScanVoxels` placed by the current pose
    (keyframe frame) whose ``batch`` is a :class:`~voxbench.estimators.TaskBatch` of them
    (``points_per_voxel`` points each, default 100, drawn by ``rng``, or evenly spaced in scan order
    without one; ``frame`` its frame id; ``voxel`` the keyframe voxel ids), and ``preliminary`` has
    ``T`` = identity (the correction from that placement), ``T_placement`` = the pose, ``kept`` = the
    voxels the step used. The voxels it rejects (by keyframe voxel) stay out until the end.
    pre_filter: a second voxel filter, run once before the first step on the voxels placed by ``T_init`` (without
    a batch: ``voxels.batch`` is None; ``preliminary.T_placement`` is ``T_init``), so that what it decides does not
    depend on any step of the solve (e.g. :class:`voxbench.moving.ConsensusFilter`, which finds moving actors
    from the voxels' own translations); its rejections also stay out until the end, and ``voxel_filter`` still
    runs at ``filter_iteration``. Runs with equal pre-filters (``==``) share their steps in
    :func:`solve_scan_variants`.
    remove_moving: ICET's moving-object rejection (:func:`moving_voxels` with ``moving_threshold_m``),
    re-evaluated at every step from ``moving_start_iteration`` (ICET: 4) on, before the step.
    robust_kernel: None (ICET: least squares) or ``"geman-mcclure"``: every step is iteratively
    re-weighted, each voxel's ``W_j`` times :func:`geman_mcclure_weights` of its compact residual at
    the current pose with scale ``kernel_scale_m`` (m, required: wider than the initial error, or the
    solve stays near ``T_init``; narrower than the outliers' residuals), from the first step on (not ICET's; what
    point-based registration does against moving objects: KISS-ICP's kernel, GICP's correspondence
    distance). The covariances are then those of the weighted system.
    kernel_start_m: None, or the kernel's scale at the first step (m, >= ``kernel_scale_m``), halved at every step
    down to ``kernel_scale_m`` (graduated non-convexity): a start wider than the initial error keeps the solve
    out of the narrow kernel's traps, the narrow end rejects the outliers near convergence.
    information_cap: None (ICET) or a multiple ``c >= 1``: at every step no voxel's information (``trace W_j``, the
    precision of its mean along its compact axes) may exceed ``c`` times the median voxel's; those above are
    down-weighted to it (:func:`information_cap_weights`), so a few dense, precise voxels (a car's flat panels)
    cannot carry the solve. With a kernel too, the two weights multiply.
    tol: convergence on the step, m (rotation counted at the voxels' RMS range), or on a pose that
    comes back within ``tol`` of one of the last :data:`CYCLE_STEPS` (a limit cycle: points swapping
    voxels back and forth); max_iterations: steps in all. keyframe: a :func:`keyframe_voxels` of
    the same points and voxelisation, to reuse across solves of one pair (e.g. one per filter;
    :func:`solve_scan_variants` also shares their steps up to the filter).

    Returns a :class:`ScanSolution`: ``T`` the pose of the new sensor in the keyframe frame (compare
    with ``T_key_new``), ``covariance`` ICET's ``(H^T W H)^-1`` and ``covariance_sandwich`` the robust
    ``(H^T W H)^-1 (sum_j H_j^T W_j r_j r_j^T W_j H_j) (H^T W H)^-1`` with ``m / (m - 6)`` (m compact
    residual rows), both from the last step's residuals; ``kept`` (V,) the voxels of the last step,
    ``rejected`` (V,) the filter's, ``moving`` (V,) the last moving test's, ``preliminary_T`` the pose
    when the filter ran, ``filter_iteration`` the steps done then. When no voxel with a compact axis
    is left (e.g. the filter rejected all), ``failure`` says so, ``converged`` is False and the
    covariances are NaN.
    """
    options = dict(
        voxel_filter=voxel_filter,
        pre_filter=pre_filter,
        filter_iteration=filter_iteration,
        max_iterations=max_iterations,
        min_points=min_points,
        tol=tol,
        condition_threshold=condition_threshold,
        remove_moving=remove_moving,
        moving_threshold_m=moving_threshold_m,
        moving_start_iteration=moving_start_iteration,
        robust_kernel=robust_kernel,
        kernel_scale_m=kernel_scale_m,
        kernel_start_m=kernel_start_m,
        information_cap=information_cap,
        rng=rng,
        points_per_voxel=points_per_voxel,
    )
    runs = _solve_runs(points_ref, points_new, voxelization, T_init, {None: options}, frame=frame, keyframe=keyframe)
    return runs[None].solution


#: The keyword options of :func:`solve_scan_points` a variant of :func:`solve_scan_variants` may set, with their defaults.
SOLVE_OPTIONS = {
    name: p.default
    for name, p in inspect.signature(solve_scan_points).parameters.items()
    if p.kind is inspect.Parameter.KEYWORD_ONLY and name not in ("frame", "keyframe")
}


@dataclass(frozen=True)
class VariantResult:
    """One variant of :func:`solve_scan_variants`.

    solution: its :class:`ScanSolution` (equal to :func:`solve_scan_points`'s alone); seconds: the wall
    time that solve would have taken alone, s: the keyframe's statistics, the steps it shares with other
    variants and its own steps (not the other variants' own steps).
    """

    solution: ScanSolution
    seconds: float


def solve_scan_variants(
    points_ref,
    points_new,
    voxelization,
    T_init,
    variants: Mapping[str, Mapping],
    *,
    rng_factory: Callable[[], np.random.Generator] | None = None,
    frame: int = 0,
    keyframe: KeyframeVoxels | None = None,
    **common,
) -> dict[str, VariantResult]:
    """Several :func:`solve_scan_points` of one scan pair (e.g. one per filter), their common steps taken once.

    points_ref (P, 3) keyframe frame, points_new (Q, 3) new sensor frame, m; voxelization
    ``grid.fit(points_ref)``; T_init (4, 4) the initial pose of the new sensor in the keyframe frame;
    frame, keyframe: as in :func:`solve_scan_points`. variants: ``{name: options}``, each a dict of
    :data:`SOLVE_OPTIONS` (``voxel_filter``, ``remove_moving``, ``robust_kernel``, ...); common: options of
    every variant (a variant's own win). rng_factory: called once per variant for its ``rng`` (the draws
    of its filter's batch; e.g. ``lambda: np.random.default_rng(seed)``); without it each variant's
    ``rng`` option is used (one generator may not serve two variants: their draws would interleave).

    The keyframe's statistics are computed once per ``min_points`` (or taken from ``keyframe``).
    Variants alike in ``tol``, ``condition_threshold``, ``robust_kernel`` / ``kernel_scale_m``, ``information_cap``,
    ``pre_filter`` (equal ones) and the keyframe take their steps as one solve until they part: a variant whose filter runs goes on alone
    from there (its filter sees voxels of its own; when several filters run at the same step and their
    ``rng`` are in the same state, the batch is drawn once and each filter gets a copy), one that ends
    (convergence, ``max_iterations``) leaves, and the moving-object test parts those that run it
    differently. Others run apart from step 0 on the same keyframe.

    Returns ``{name: VariantResult}`` in the order of ``variants``: ``solution`` equal, field by field, to
    ``solve_scan_points(points_ref, points_new, voxelization, T_init, **common, **variants[name],
    rng=rng_factory(), frame=frame, keyframe=keyframe)``, and ``seconds`` the wall time that solve
    would have taken (s: keyframe, shared steps and its own). Raises as that call would (TypeError for
    an unknown option), before any step.
    """
    runs = {}
    for name, variant in variants.items():
        options = {**common, **variant}
        unknown = sorted(set(options) - set(SOLVE_OPTIONS))
        if unknown:
            raise TypeError(f"solve_scan_variants: variant {name!r}: unknown option {unknown[0]!r}")
        if rng_factory is not None:
            if "rng" in options:
                raise ValueError(f"solve_scan_variants: variant {name!r} has an rng and rng_factory is given")
            options["rng"] = rng_factory()
        runs[name] = {**SOLVE_OPTIONS, **options}
    rngs = [id(o["rng"]) for o in runs.values() if o["rng"] is not None]
    if len(set(rngs)) < len(rngs):
        raise ValueError("solve_scan_variants: one rng serves two variants; give each its own (rng_factory)")
    return _solve_runs(points_ref, points_new, voxelization, T_init, runs, frame=frame, keyframe=keyframe)


def _solve_runs(points_ref, points_new, voxelization, T_init, runs: dict, *, frame: int, keyframe) -> dict:
    """The solves of :func:`solve_scan_variants` (``runs``: key -> every option of :data:`SOLVE_OPTIONS`), checked
    in :func:`solve_scan_points`'s order; the runs that share a keyframe and a trajectory step as one until they
    part (:func:`_advance`). Returns key -> :class:`VariantResult`."""
    kfs = {}  # min_points -> (KeyframeVoxels, seconds to build it)
    for opts in runs.values():
        if keyframe is None and opts["min_points"] not in kfs:
            start = time.perf_counter()
            kf = keyframe_voxels(points_ref, voxelization, min_points=opts["min_points"])
            kfs[opts["min_points"]] = (kf, time.perf_counter() - start)
    if keyframe is not None and (keyframe.voxelization is not voxelization or len(keyframe.points) != len(points_ref)):
        raise ValueError("solve_scan_points: keyframe was built from another voxelization or point set")
    pts = np.asarray(points_new, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"solve_scan_points: points_new has shape {pts.shape}, expected (Q, 3)")
    T0 = np.asarray(T_init, dtype=np.float64)
    if T0.shape != (4, 4) or not np.isfinite(T0).all():
        raise ValueError(f"solve_scan_points: T_init must be a finite (4, 4) pose, got shape {T0.shape}")
    checked = {key: _RunOptions.checked(frame=frame, **opts) for key, opts in runs.items()}
    groups = {}  # (keyframe, trajectory) -> (keyframe, seconds to build it, [(key, options)])
    for key, o in checked.items():
        kf, seconds = (keyframe, 0.0) if keyframe is not None else kfs[runs[key]["min_points"]]
        groups.setdefault((id(kf), o.trajectory), (kf, seconds, []))[2].append((key, o))
    done = {}
    for kf, seconds, members in groups.values():
        work = [(_SolveState(kf, pts, T0, seconds), members)]
        while work:
            work += _advance(*work.pop(), done)
    return {key: done[key] for key in runs}


@dataclass(frozen=True, eq=False)
class _RunOptions:
    """The checked options of one :func:`solve_scan_points` run (kernel: its scale, m, or None; n_points: per voxel
    of the filter's batch)."""

    voxel_filter: VoxelFilter | None
    pre_filter: VoxelFilter | None
    filter_iteration: int
    max_iterations: int
    tol: float
    condition_threshold: float
    remove_moving: bool
    moving_threshold_m: float
    moving_start_iteration: int
    kernel: float | None
    kernel_start: float | None
    cap: float | None
    rng: Any
    n_points: int
    frame: int

    @classmethod
    def checked(
        cls,
        *,
        voxel_filter,
        pre_filter,
        filter_iteration,
        max_iterations,
        min_points,
        tol,
        condition_threshold,
        remove_moving,
        moving_threshold_m,
        moving_start_iteration,
        robust_kernel,
        kernel_scale_m,
        kernel_start_m,
        information_cap,
        rng,
        points_per_voxel,
        frame,
    ) -> "_RunOptions":
        """Check the options as :func:`solve_scan_points` does (``min_points`` went to the keyframe)."""
        if max_iterations < 1:
            raise ValueError(f"solve_scan_points: max_iterations must be >= 1, got {max_iterations}")
        if robust_kernel is not None and robust_kernel not in ROBUST_KERNELS:
            raise ValueError(
                f"solve_scan_points: robust_kernel must be None or one of {ROBUST_KERNELS}, got {robust_kernel!r}"
            )
        if robust_kernel is not None and not (
            isinstance(kernel_scale_m, numbers.Real)
            and not isinstance(kernel_scale_m, (bool, np.bool_))
            and np.isfinite(kernel_scale_m)
            and kernel_scale_m > 0
        ):
            raise ValueError(
                f"solve_scan_points: kernel_scale_m must be a positive length in m (no default: it must exceed "
                f"the initial error and stay below the outliers' residuals), got {kernel_scale_m!r}"
            )
        if kernel_start_m is not None and (
            robust_kernel is None
            or not isinstance(kernel_start_m, numbers.Real)
            or isinstance(kernel_start_m, (bool, np.bool_))
            or not np.isfinite(kernel_start_m)
            or kernel_start_m < kernel_scale_m
        ):
            raise ValueError(
                f"solve_scan_points: kernel_start_m must be a length >= kernel_scale_m ({kernel_scale_m!r}), with a "
                f"robust_kernel, got {kernel_start_m!r}"
            )
        if information_cap is not None and not (
            isinstance(information_cap, numbers.Real)
            and not isinstance(information_cap, (bool, np.bool_))
            and np.isfinite(information_cap)
            and information_cap >= 1
        ):
            raise ValueError(
                f"solve_scan_points: information_cap must be a multiple >= 1 of the median voxel's information, "
                f"got {information_cap!r}"
            )
        if voxel_filter is not None and not 0 <= filter_iteration < max_iterations:
            raise ValueError(
                f"solve_scan_points: filter_iteration must be in [0, max_iterations={max_iterations}), "
                f"got {filter_iteration}"
            )
        if pre_filter is not None and not callable(pre_filter):
            raise ValueError(
                f"solve_scan_points: pre_filter must be a voxel filter f(voxels, preliminary), got {pre_filter!r}"
            )
        return cls(
            voxel_filter,
            pre_filter,
            filter_iteration,
            max_iterations,
            tol,
            condition_threshold,
            remove_moving,
            moving_threshold_m,
            moving_start_iteration,
            kernel_scale_m if robust_kernel is not None else None,
            None if kernel_start_m is None else float(kernel_start_m),
            None if information_cap is None else float(information_cap),
            rng,
            _default_points_per_voxel() if points_per_voxel is None else int(points_per_voxel),
            frame,
        )

    @property
    def trajectory(self) -> tuple:
        """What changes the steps from the first on: runs alike in it step as one until a filter, the moving test
        or the end parts them."""
        return (
            self.tol,
            self.condition_threshold,
            self.kernel,
            self.kernel_start,
            self.cap,
            _filter_key(self.pre_filter),
        )

    def kernel_at(self, steps: int) -> float | None:
        """The kernel's scale (m) at step ``steps``: ``kernel_scale_m``, or from ``kernel_start_m`` halved at every
        step down to it (graduated: wide while the error is large, narrow once near)."""
        if self.kernel is None or self.kernel_start is None:
            return self.kernel
        return max(self.kernel, self.kernel_start * 0.5**steps)

    def fires(self, state: "_SolveState") -> bool:
        """Whether the filter runs in this pass (ICET's iteration reached, or converged before it)."""
        return (
            self.voxel_filter is not None
            and state.filter_at is None
            and (state.steps >= self.filter_iteration or state.converged)
        )

    def moving_threshold(self, state: "_SolveState") -> float | None:
        """The moving-object test's threshold (m) in this pass, or None (no test)."""
        return self.moving_threshold_m if self.remove_moving and state.steps >= self.moving_start_iteration else None

    def ends(self, state: "_SolveState") -> bool:
        """Whether the solve ends after this pass's step (converged, the filter done or none)."""
        return state.converged and (self.voxel_filter is None or state.filter_at is not None)


def _filter_key(voxel_filter) -> object:
    """What tells two pre-filters apart in :attr:`_RunOptions.trajectory`: the filter itself when it hashes (equal
    filters then share their steps), else its identity."""
    try:
        hash(voxel_filter)
    except TypeError:
        return ("id", id(voxel_filter))
    return voxel_filter


class _SolveState:
    """Where a :func:`solve_scan_points` run stands between its passes, to be resumed, or copied and resumed apart.

    R (3, 3), t (3,): the current pose of the new sensor, keyframe frame, m; steps: Gauss-Newton steps
    taken; step: the last one (:class:`_Step`, or None); history: the last :data:`CYCLE_STEPS` poses;
    converged; rejected (V,) bool the filter's, filter_at its step (None: not run), report the
    solution's filter fields; moving (V,) bool the last moving test's; kept (V,) bool, weights (V,) or
    None: the last step's voxels and kernel weights; failure: why the run failed, or None; rebin: the
    new scan's :class:`_Rebinner`; s_new, active: its statistics and the voxels shared by both scans at
    (R, t) in this pass (None between passes); seconds: wall time of everything the run has done, s.
    """

    def __init__(self, kf: KeyframeVoxels, points_new: np.ndarray, T0: np.ndarray, seconds: float = 0.0):
        V = kf.n_voxels
        self.kf, self.seconds = kf, seconds
        self.R, self.t = T0[:3, :3].copy(), T0[:3, 3].copy()
        self.rejected, self.moving = np.zeros(V, dtype=bool), np.zeros(V, dtype=bool)
        self.filter_at, self.step, self.steps, self.converged, self.failure = None, None, 0, False, None
        self.report, self.history, self.kept, self.weights = {}, [], None, None
        self.pre_done = False
        self.rebin = _Rebinner(kf, points_new, T0)
        self.s_new, self.active = None, None

    def copy(self) -> "_SolveState":
        """A state that goes on apart: what later passes change in place (masks, report, re-binner) is copied."""
        c = copy.copy(self)
        c.rejected, c.moving = self.rejected.copy(), self.moving.copy()
        c.history, c.rebin = list(self.history), self.rebin.copy()
        c.report = {**self.report, "rejected": c.rejected} if self.report else {}
        return c

    def place(self) -> None:
        """The pass's start: the new scan placed by (R, t) and re-assigned to the keyframe voxels."""
        start = time.perf_counter()
        self.s_new = self.rebin.at(self.R, self.t)
        self.active = self.kf.shared(self.s_new.count)
        self.seconds += time.perf_counter() - start

    def filter_voxels(self, o: _RunOptions) -> ScanVoxels:
        """The voxels a filter sees in this pass: placed by (R, t), keyframe frame, with their batch (``o.rng``'s draws)."""
        idx = np.flatnonzero(self.active)
        placed, voxel_new = self.rebin.placement(self.R, self.t)
        return _placed_voxels(
            self.kf,
            idx,
            self.s_new,
            self.R,
            self.t,
            placed,
            voxel_new,
            rng=o.rng,
            points_per_voxel=o.n_points,
            frame=o.frame,
        )

    def run_filter(self, o: _RunOptions, voxels: ScanVoxels | None = None, voxels_seconds: float = 0.0) -> None:
        """Run ``o.voxel_filter`` once, on ``voxels`` (built in ``voxels_seconds`` s; default :meth:`filter_voxels`)."""
        start = time.perf_counter()
        self.history = []
        idx = np.flatnonzero(self.active)
        fv = self.filter_voxels(o) if voxels is None else voxels
        pose, step = _pose(self.R, self.t), self.step
        prelim = ScanSolution(
            np.eye(4),
            np.full((6, 6), np.nan) if step is None else step.A_pinv.copy(),
            ~self.moving[idx],
            self.steps,
            np.eye(6) if step is None else step.dropped.copy(),
            np.eye(4),
            self.converged,
            T_placement=pose,
        )
        where = f"solve_scan_points: voxel_filter {o.voxel_filter!r}"
        keep = _check_mask(o.voxel_filter(fv, prelim), len(idx), where)
        self.rejected[idx[~keep]] = True
        self.filter_at, self.converged = self.steps, False
        self.report = {
            **self.report,
            "rejected": self.rejected,
            "filter_iteration": self.filter_at,
            "preliminary_T": pose,
        }
        self.seconds += time.perf_counter() - start + voxels_seconds

    def run_pre_filter(self, o: _RunOptions) -> None:
        """Run ``o.pre_filter`` once, before the first step, on the voxels placed by the initial pose (no batch)."""
        start = time.perf_counter()
        idx = np.flatnonzero(self.active)
        voxels = _placed_voxels(self.kf, idx, self.s_new, self.R, self.t)
        pose = _pose(self.R, self.t)
        prelim = ScanSolution(
            np.eye(4),
            np.full((6, 6), np.nan),
            np.ones(len(idx), dtype=bool),
            0,
            np.eye(6),
            np.eye(4),
            False,
            T_placement=pose,
        )
        keep = _check_mask(o.pre_filter(voxels, prelim), len(idx), f"solve_scan_points: pre_filter {o.pre_filter!r}")
        self.rejected[idx[~keep]] = True
        pre = np.zeros(self.kf.n_voxels, dtype=bool)
        pre[idx[~keep]] = True
        self.report = {**self.report, "rejected": self.rejected, "pre_rejected": pre}
        self.seconds += time.perf_counter() - start

    def take_step(self, o: _RunOptions) -> bool:
        """The pass's moving test (``o``'s) and Gauss-Newton step; False (``failure`` set) when no voxel is left."""
        start = time.perf_counter()
        kf, V = self.kf, self.kf.n_voxels
        active = self.active & ~self.rejected
        threshold = o.moving_threshold(self)
        if threshold is not None:
            self.moving[:] = False
            idx = np.flatnonzero(active)
            self.moving[idx] = moving_voxels(_placed_voxels(kf, idx, self.s_new, self.R, self.t), np.eye(4), threshold)
            active &= ~self.moving
        idx = np.flatnonzero(active & kf.L.any(axis=1))
        if len(idx) == 0:
            self.failure = (
                f"after {self.steps} steps no voxel with a compact axis has {kf.min_points} points in both scans"
                + (f"; the voxel filter rejected {int(self.rejected.sum())}" if self.rejected.any() else "")
                + (f"; {int(self.moving.sum())} moving" if self.moving.any() else "")
            )
            self.seconds += time.perf_counter() - start
            return False
        voxels = _placed_voxels(kf, idx, self.s_new, np.eye(3), np.zeros(3))  # new-sensor-frame statistics
        ones = np.ones(len(idx), dtype=bool)
        kernel = o.kernel_at(self.steps)
        step = _gauss_newton_step(voxels, ones, self.R, self.t, kf.scale_m, o.condition_threshold, kernel, o.cap)
        self.R, self.t, self.steps, self.step = step.R, step.t, self.steps + 1, step
        self.kept = np.zeros(V, dtype=bool)
        self.kept[idx] = True
        self.weights = None
        if o.kernel is not None or o.cap is not None:
            self.weights = np.zeros(V)
            self.weights[idx] = step.weights
        # converged: the step fell below tol, or the steps cycle (a point or two swapping voxels
        # back and forth brings the pose back exactly to where it was 2..CYCLE_STEPS steps ago)
        self.converged = step.length_m < o.tol or any(
            _distance(self.R, self.t, *old, kf.scale_m) < o.tol for old in self.history
        )
        self.history = (self.history + [(self.R, self.t)])[-CYCLE_STEPS:]
        self.s_new, self.active = None, None
        self.seconds += time.perf_counter() - start
        return True

    def solution(self, o: _RunOptions) -> ScanSolution:
        """The :class:`ScanSolution` of a run with options ``o`` ended here."""
        moving = self.moving if o.remove_moving else None
        if self.failure is not None:
            return _failed(self.kf, self.R, self.t, self.steps, self.failure, moving=moving, **self.report)
        step, T = self.step, _pose(self.R, self.t)
        return ScanSolution(
            T,
            step.A_pinv,
            self.kept,
            self.steps,
            step.dropped,
            converged=self.converged,
            covariance_sandwich=_sandwich(step),
            moving=moving,
            weights=self.weights,
            **{"preliminary_T": _pose(self.R, self.t), **self.report},
        )


def _advance(state: _SolveState, members: list, done: dict) -> list:
    """One pass of :func:`solve_scan_points`'s loop for the runs ``members`` ((key, :class:`_RunOptions`)) at ``state``.

    The runs that end are put in ``done`` (key -> :class:`VariantResult`). The others come back as
    ``(state, members)`` pairs, one per way they went: each run whose filter ran on a copy of its own,
    the rest grouped by their moving test (the last group on ``state`` itself). [] when none goes on.
    """
    going = [m for m in members if state.steps < m[1].max_iterations]
    if len(going) < len(members):
        _finish(state, [m for m in members if state.steps >= m[1].max_iterations], done, shared=bool(going))
    if not going:
        return []
    state.place()
    if not state.pre_done:  # the members share a trajectory, so one pre-filter (or none) for all of them
        state.pre_done = True
        if going[0][1].pre_filter is not None:
            state.run_pre_filter(going[0][1])
    firing = [m for m in going if m[1].fires(state)]
    branches, by_moving, stopping = [[m] for m in firing], {}, []
    for m in going:
        if not m[1].fires(state):
            (stopping if state.converged else by_moving.setdefault(m[1].moving_threshold(state), [])).append(m)
    branches += by_moving.values()
    _finish(state, stopping, done, shared=bool(branches))
    batches = _shared_filter_voxels(state, firing)
    states = [state.copy() for _ in branches[1:]] + [state][: len(branches)]  # copies before any branch moves on
    out = []
    for s, branch in zip(states, branches):
        o = branch[0][1]
        if o.fires(s):
            s.run_filter(o, *batches.get(branch[0][0], ()))
        ended = branch if not s.take_step(o) else [m for m in branch if m[1].ends(s)]
        rest = [m for m in branch if m not in ended]
        _finish(s, ended, done, shared=bool(rest))
        if rest:
            out.append((s, rest))
    return out


def _finish(state: _SolveState, members: list, done: dict, *, shared: bool) -> None:
    """Put the solutions of the runs ``members`` ended at ``state`` in ``done``; each a copy of its own when
    another run ends there too or ``shared`` (the state goes on)."""
    for i, (key, o) in enumerate(members):
        start = time.perf_counter()
        sol = state.solution(o)
        seconds = state.seconds + time.perf_counter() - start
        done[key] = VariantResult(copy.deepcopy(sol) if shared or i < len(members) - 1 else sol, seconds)


def _shared_filter_voxels(state: _SolveState, firing: list) -> dict:
    """The filter voxels of the runs ``firing`` (their filters run in this pass) that draw alike: key ->
    (voxels, seconds to build them), one build for each set of runs with the same ``n_points``, ``frame`` and
    ``rng`` state (each run its own copy); a run that draws as no other is left out (it builds its own)."""
    out, pending = {}, list(firing)
    while pending:
        (key, o), pending = pending[0], pending[1:]
        same = [
            m for m in pending if (m[1].n_points, m[1].frame) == (o.n_points, o.frame) and _same_draws(m[1].rng, o.rng)
        ]
        if not same:
            continue
        pending = [m for m in pending if m not in same]
        start = time.perf_counter()
        fv = state.filter_voxels(o)
        seconds = time.perf_counter() - start
        users = [key] + [k for k, _ in same]
        for i, k in enumerate(users):
            out[k] = (fv if i == len(users) - 1 else copy.deepcopy(fv), seconds)
    return out


def _same_draws(a, b) -> bool:
    """Whether two ``rng`` (None or numpy Generators) draw the same numbers: both None, or the same kind of bit
    generator in the same state."""
    if a is None or b is None:
        return a is None and b is None
    if not (isinstance(a, np.random.Generator) and isinstance(b, np.random.Generator)):
        return False
    return type(a.bit_generator) is type(b.bit_generator) and _same_state(a.bit_generator.state, b.bit_generator.state)


def _same_state(a, b) -> bool:
    if isinstance(a, dict) or isinstance(b, dict):
        return (
            isinstance(a, dict)
            and isinstance(b, dict)
            and a.keys() == b.keys()
            and all(_same_state(a[k], b[k]) for k in a)
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    return type(a) is type(b) and a == b


def _distance(R: np.ndarray, t: np.ndarray, R_b: np.ndarray, t_b: np.ndarray, scale_m: float) -> float:
    """Distance between two poses, m: translation and rotation angle times ``scale_m`` (as a step's length)."""
    angle = np.linalg.norm(Rotation.from_matrix(R @ R_b.T).as_rotvec())
    return float(np.sqrt(np.sum((t - t_b) ** 2) + (scale_m * angle) ** 2))


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def scan_voxels_at(
    points_ref,
    points_new,
    voxelization,
    T,
    *,
    min_points: int | None = None,
    rng: np.random.Generator | None = None,
    points_per_voxel: int = 0,
    frame: int = 0,
    keyframe: KeyframeVoxels | None = None,
) -> tuple[ScanVoxels, np.ndarray]:
    """Fixed correspondences: the new scan placed by the pose ``T`` (4, 4) and cut into the keyframe's voxels once.

    What :func:`solve_scan` solves (the correspondences of the scene tasks): points_ref (P, 3) keyframe
    frame, points_new (Q, 3) new sensor frame, voxelization ``grid.fit(points_ref)``. Voxels with at
    least ``min_points`` points in both scans (default: the grid's). With ``points_per_voxel`` > 0 the
    voxels carry a TaskBatch (points drawn by ``rng``, as in :func:`solve_scan_points`).
    Returns (ScanVoxels (V', ...) placed in the keyframe frame, (V',) int64 keyframe voxel ids).
    """
    kf = keyframe if keyframe is not None else keyframe_voxels(points_ref, voxelization, min_points=min_points)
    T = np.asarray(T, dtype=np.float64)
    pts = np.asarray(points_new, dtype=np.float64)
    rebin = _Rebinner(kf, pts, T)
    s_new = rebin.at(T[:3, :3], T[:3, 3])
    idx = np.flatnonzero(kf.shared(s_new.count))
    placed, voxel_new = rebin.placement(T[:3, :3], T[:3, 3])
    return _placed_voxels(
        kf, idx, s_new, T[:3, :3], T[:3, 3], placed, voxel_new, rng=rng, points_per_voxel=points_per_voxel, frame=frame
    ), idx


def _correction_jacobian(T_correction: np.ndarray, T_init: np.ndarray) -> np.ndarray:
    """(6, 6) d(pose parameters) / d(correction parameters) for the pose ``T_correction @ T_init``.

    A correction's ``(t, r)`` moves the scan placed by ``T_init``: ``t_pose = R_c t_init + t_c``,
    so ``d t_pose = dt - [R_c t_init]x dr``; the rotation parameters are the same.
    """
    J = np.eye(6)
    J[:3, 3:] = -skew(T_correction[:3, :3] @ T_init[:3, 3])
    return J


def _correction_to_pose(cov: np.ndarray | None, T_correction: np.ndarray, T_init: np.ndarray) -> np.ndarray | None:
    """A covariance (6, 6) of a correction's ``(t, r)`` as one of the pose ``T_correction @ T_init`` (None stays None)."""
    if cov is None:
        return None
    J = _correction_jacobian(T_correction, T_init)
    return J @ cov @ J.T


@dataclass(frozen=True)
class PairErrors:
    """Errors of a solved pose against the truth, keyframe sensor axes (x forward, y left, z up).

    forward_m, lateral_m, vertical_m: ``t_est - t_true`` along x, y, z, m; rotation_rad: angle of
    ``R_est R_true^T``, rad.
    """

    forward_m: float
    lateral_m: float
    vertical_m: float
    rotation_rad: float

    @property
    def translation_m(self) -> float:
        """Norm of the translation error, m."""
        return float(np.linalg.norm([self.forward_m, self.lateral_m, self.vertical_m]))


def pair_errors(T_est, T_true) -> PairErrors:
    """:class:`PairErrors` of a pose ``T_est`` (4, 4) of the new sensor in the keyframe frame against ``T_true`` (4, 4)."""
    from voxbench.evaluation import pose_errors

    e = pose_errors(np.asarray(T_est, dtype=np.float64)[None], np.asarray(T_true, dtype=np.float64)[None])[0]
    return PairErrors(float(e[0]), float(e[1]), float(e[2]), float(np.linalg.norm(e[3:])))


def solution_nees(solution: ScanSolution, T_true, *, covariance: str = "icet", translation_only: bool = False):
    """NEES ``e^T P^+ e`` of a solution's error against its ICET (``"icet"``) or robust (``"sandwich"``) covariance.

    T_true: (4, 4) true pose (or correction, for :func:`solve_scan`); the error is
    :func:`voxbench.evaluation.pose_errors` ``(t (m), rotation vector (rad))``, 6 values or the 3
    translations with ``translation_only``. Returns (nees float, degrees of freedom int: the rank of
    P, :func:`voxbench.evaluation.nees`); about the degrees of freedom on average when P is honest.
    """
    from voxbench.evaluation import nees, pose_errors

    P = {"icet": solution.covariance, "sandwich": solution.covariance_sandwich}.get(covariance, False)
    if P is False:
        raise ValueError(f"solution_nees: covariance must be 'icet' or 'sandwich', got {covariance!r}")
    if P is None or not np.isfinite(P).all():
        raise ValueError(
            f"solution_nees: the solution has no finite {covariance} covariance"
            + (f" ({solution.failure})" if solution.failure else "")
        )
    e = pose_errors(solution.T[None], np.asarray(T_true, dtype=np.float64)[None])
    k = 3 if translation_only else 6
    n, dof = nees(e[:, :k], P[None, :k, :k])
    return float(n[0]), int(dof[0])


def register_scan_pair(
    pair,
    *,
    voxel_filter: VoxelFilter | None = None,
    rebin: bool = True,
    rng: np.random.Generator | None = None,
    **options,
) -> tuple[ScanSolution, PairErrors]:
    """Solve one scan pair end to end and score it.

    pair: a :class:`voxbench.tasks.ScanPair` (or any object with ``points_ref`` (P, 3) keyframe frame,
    ``points_new`` (Q, 3) new sensor frame, ``voxelization``, ``T_init`` and ``T_key_new`` (4, 4)).
    rebin: True, :func:`solve_scan_points` (ICET, re-binned at every step); False, the fixed
    correspondences at ``T_init`` (:func:`scan_voxels_at` + :func:`solve_scan`, the filter after the
    preliminary convergence), reported as a pose too (its covariances carried to the pose's
    parameters). options: go to :func:`solve_scan_points` (or, without ``rebin``, ``min_points`` and
    ``points_per_voxel`` to :func:`scan_voxels_at` and the rest to :func:`solve_scan`).
    Returns (ScanSolution with ``T`` the new sensor's pose in the keyframe frame, :class:`PairErrors`
    of ``T`` against ``pair.T_key_new``).
    """
    T_init = np.asarray(pair.T_init, dtype=np.float64)
    if rebin:
        sol = solve_scan_points(
            pair.points_ref, pair.points_new, pair.voxelization, T_init, voxel_filter=voxel_filter, rng=rng, **options
        )
        return sol, pair_errors(sol.T, pair.T_key_new)
    cut = {k: options.pop(k) for k in ("min_points", "points_per_voxel", "frame") if k in options}
    if voxel_filter is not None:
        cut.setdefault("points_per_voxel", _default_points_per_voxel())
    voxels, idx = scan_voxels_at(pair.points_ref, pair.points_new, pair.voxelization, T_init, rng=rng, **cut)
    c = solve_scan(voxels, voxel_filter=voxel_filter, **options)
    kept = np.zeros(pair.voxelization.n_voxels, dtype=bool)
    kept[idx[c.kept]] = True
    dropped = _correction_jacobian(c.T, T_init) @ c.dropped_directions
    dropped = dropped / np.maximum(np.linalg.norm(dropped, axis=0), 1e-300)
    sol = dataclasses.replace(
        c,
        T=c.T @ T_init,
        kept=kept,
        preliminary_T=c.preliminary_T @ T_init,
        dropped_directions=dropped,
        covariance=_correction_to_pose(c.covariance, c.T, T_init),
        covariance_sandwich=_correction_to_pose(c.covariance_sandwich, c.T, T_init),
    )
    return sol, pair_errors(sol.T, pair.T_key_new)


def _default_points_per_voxel() -> int:
    from voxbench.data.schema import DEFAULT_POINTS_PER_VOXEL

    return DEFAULT_POINTS_PER_VOXEL


# --------------------------------------------------------------------------------------
# voxel filters
# --------------------------------------------------------------------------------------


def sigma2_scores(voxels: ScanVoxels, solution: ScanSolution) -> np.ndarray:
    """Normalised residual score of every voxel at a (preliminary) solution: ``(|y_j| - mean) / std``.

    ``|y_j|`` is the compact residual norm of :func:`voxel_residuals` at ``solution.T`` (m); the
    mean and standard deviation are over the voxels the solution used that have a compact
    axis. Returns (V,) float64, dimensionless (0 everywhere when the residuals do not spread).
    Higher = more likely biased.
    """
    res = np.linalg.norm(voxel_residuals(voxels, solution.T), axis=1)
    pool = res[np.asarray(solution.kept) & voxels.L.any(axis=1)]
    if len(pool) == 0:
        return np.zeros(len(voxels))
    std = pool.std()
    return (res - pool.mean()) / std if std > 0 else np.zeros(len(voxels))


def sigma2_filter(voxels: ScanVoxels, solution: ScanSolution, k: float = DEFAULT_SIGMA2_K) -> np.ndarray:
    """Magnusson's rejection: keep the voxels whose residual is at most ``k`` standard deviations above the mean.

    Returns keep (V,) bool (``sigma2_scores <= k``). Use ``functools.partial(sigma2_filter, k=3)``
    for another k.
    """
    return sigma2_scores(voxels, solution) <= k


def combine_filters(*filters: VoxelFilter) -> VoxelFilter:
    """A filter that keeps a voxel only when every one of ``filters`` keeps it (logical AND)."""
    if not filters:
        raise ValueError("combine_filters: give at least one filter")

    def combined(voxels: ScanVoxels, solution: ScanSolution) -> np.ndarray:
        keep = np.ones(len(voxels), dtype=bool)
        for f in filters:
            keep &= _check_mask(f(voxels, solution), len(voxels), f"combine_filters: filter {f!r}")
        return keep

    combined.filters = filters  # type: ignore[attr-defined]
    return combined


# --------------------------------------------------------------------------------------
# the DNN monitor statistic around any translation estimator
# --------------------------------------------------------------------------------------


def _take_batch(batch, idx):
    if hasattr(batch, "take"):
        return batch.take(idx)
    return SimpleNamespace(**{k: (v[idx] if isinstance(v, np.ndarray) else v) for k, v in vars(batch).items()})


def place_new_scan(batch, T: np.ndarray):
    """A copy of a TaskBatch-like ``batch`` with its new scan moved by the correction ``T`` (4, 4).

    Moves ``points_new`` ((B, N, 3) float32, voxel-local frame: keyframe frame minus mean_ref),
    ``mean_new`` and ``cov_new``, and recomputes ``d2d_full = mean_ref - mean_new`` and
    ``d2d_sampled`` (means of the sampled points); the keyframe fields, ``U``, ``L`` and bounds
    stay. Works on dataclasses (``dataclasses.replace``) and on plain attribute objects.
    """
    R, t = T[:3, :3], T[:3, 3]
    mean_ref = np.asarray(batch.mean_ref, dtype=np.float64)
    pts = np.asarray(batch.points_new, dtype=np.float64) + mean_ref[:, None, :]
    pts = pts @ R.T + t - mean_ref[:, None, :]
    mean_new = np.asarray(batch.mean_new, dtype=np.float64) @ R.T + t
    changes = {
        "points_new": pts.astype(np.asarray(batch.points_new).dtype),
        "mean_new": mean_new,
        "cov_new": R @ np.asarray(batch.cov_new, dtype=np.float64) @ R.T,
        "d2d_full": mean_ref - mean_new,
        "d2d_sampled": np.asarray(batch.points_ref, dtype=np.float64).mean(axis=1) - pts.mean(axis=1),
    }
    if dataclasses.is_dataclass(batch):
        return dataclasses.replace(batch, **changes)
    out = copy.copy(batch)
    for k, v in changes.items():
        setattr(out, k, v)
    return out


def monitor_filter(estimator, threshold_m: float) -> VoxelFilter:
    """A voxel filter that rejects voxels where a translation estimator disagrees with D2D (the DNN filter).

    estimator: an object with ``predict(batch)`` returning a Prediction (``.translation``
    (V, 3)), or a callable ``batch -> (V, 3)`` array; threshold_m: the alert limit T, m.
    The statistic is :func:`voxbench.d2d.monitor_statistic`.
    The filter moves ``voxels.batch``'s new scan to the preliminary solution
    (:func:`place_new_scan`, as the paper feeds the DNN after a preliminary D2D convergence),
    predicts, and keeps voxels whose :func:`monitor_statistic` is ``<= threshold_m``.
    """
    predict = estimator.predict if hasattr(estimator, "predict") else estimator
    if not callable(predict):
        raise ValueError(f"monitor_filter: {estimator!r} has no predict method and is not callable")

    def dnn_filter(voxels: ScanVoxels, solution: ScanSolution) -> np.ndarray:
        if voxels.batch is None:
            raise ValueError("monitor_filter: ScanVoxels.batch is None; build the voxels with ScanVoxels.from_batch")
        batch = place_new_scan(voxels.batch, solution.T)
        out = predict(batch)
        translation = getattr(out, "translation", out)
        if translation is None:
            raise ValueError(f"monitor_filter: {estimator!r} predicted no translation")
        translation = np.asarray(translation, dtype=np.float64)
        if translation.shape != (len(voxels), 3):
            raise ValueError(
                f"monitor_filter: {estimator!r} predicted shape {translation.shape}, expected ({len(voxels)}, 3)"
            )
        return monitor_statistic(translation, batch.d2d_full, batch.U, batch.L) <= threshold_m

    return dnn_filter


# --------------------------------------------------------------------------------------
# many frames
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameSolutions:
    """Solutions of several frames: frame (F,) int ids, T (F, 4, 4), covariance (F, 6, 6),
    n_kept (F,) int voxels kept, solutions: the F :class:`ScanSolution`."""

    frame: np.ndarray
    T: np.ndarray
    covariance: np.ndarray
    n_kept: np.ndarray
    solutions: tuple


def register_frames(
    batch, *, voxel_filter: VoxelFilter | None = None, use_counts: bool = True, **solver_options
) -> FrameSolutions:
    """Solve every frame of a TaskBatch-like ``batch`` (its ``frame`` field groups the voxels).

    Frames come out in ascending id, to be compared with the frames table's ``T_correction``
    rows of those ids (:func:`voxbench.evaluation.trajectory_metrics`). ``solver_options`` go
    to :func:`solve_scan`.
    """
    frame = np.asarray(batch.frame)
    order = np.argsort(frame, kind="stable")
    ids, starts = np.unique(frame[order], return_index=True)
    groups = np.split(order, starts[1:])
    sols = tuple(
        solve_scan(
            ScanVoxels.from_batch(_take_batch(batch, g), use_counts=use_counts),
            voxel_filter=voxel_filter,
            **solver_options,
        )
        for g in groups
    )
    return FrameSolutions(
        frame=ids,
        T=np.stack([s.T for s in sols]),
        covariance=np.stack([s.covariance for s in sols]),
        n_kept=np.array([int(s.kept.sum()) for s in sols]),
        solutions=sols,
    )
