"""ICET's D2D model and its Gauss-Newton on fixed correspondences: the residuals, the weights (robust kernel,
information cap), the linear system, the condition check and :func:`solve_scan`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench.pose import skew
from voxbench.scan.voxels import ScanSolution, ScanVoxels, VoxelFilter

DEFAULT_MAX_ITERATIONS = 30
DEFAULT_TOL_M = 1e-7
DEFAULT_CONDITION_THRESHOLD = 1e-5
VARIANCE_FLOOR_M2 = 1e-12  # added to the combined covariance of the means, m^2 (1 micrometre std), keeps W finite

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
