"""Scan-level D2D registration (ICET-style Gauss-Newton on fixed voxel correspondences) with a voxel-filter hook.

One frame is a keyframe and a new scan already placed by the initial estimate, cut into
the keyframe's voxels (:class:`ScanVoxels`). :func:`solve_scan` finds the rigid correction
``T`` (4x4, keyframe frame) that, applied to the new scan, aligns it with the keyframe,
and predicts its covariance; in between, a voxel filter may drop voxels after a
preliminary convergence, as in the paper's Experiment II:

    solution = solve_scan(voxels)                                             # no voxel rejection
    solution = solve_scan(voxels, voxel_filter=sigma2_filter)                 # 2-sigma rejection only
    solution = solve_scan(voxels, voxel_filter=combine_filters(sigma2_filter, dnn_filter))  # 2-sigma & DNN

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

A voxel filter is any callable ``voxel_filter(voxels: ScanVoxels, preliminary: ScanSolution)
-> keep (V,) bool``; :func:`sigma2_filter` (Magnusson's residual test), :func:`monitor_filter`
(the paper's DNN monitor statistic around any translation estimator) and
:func:`combine_filters` (logical AND) build them.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench.d2d import monitor_statistic  # |L U^T (x_dnn - d2d_full)|, the one definition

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
                    raise ValueError(f"ScanVoxels: field {name!r} has {int((c < 1).sum())} voxels with fewer than 1 point")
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
        return cls(batch.mean_ref, batch.cov_ref, batch.mean_new, batch.cov_new, batch.U, batch.L, **counts, batch=batch)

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

    T: (4, 4) float64 correction, keyframe frame: ``R x + t`` moves the new scan onto the keyframe;
    covariance: (6, 6) float64 predicted covariance of ``(tx, ty, tz, rx, ry, rz)``, m and rad
    (0 along ``dropped_directions``); kept: (V,) bool voxels used in the final solve;
    iterations: Gauss-Newton iterations of the final solve; dropped_directions: (6, k) float64
    unit columns, parameter directions left unconstrained by the condition check (k = 0..6);
    preliminary_T: (4, 4) the solution before the voxel filter (= T without a filter);
    converged: whether the last update fell below ``tol``.
    """

    T: np.ndarray
    covariance: np.ndarray
    kept: np.ndarray
    iterations: int
    dropped_directions: np.ndarray
    preliminary_T: np.ndarray
    converged: bool = True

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


def _skew(p: np.ndarray) -> np.ndarray:
    """(V, 3) -> (V, 3, 3) cross-product matrices [p]x."""
    S = np.zeros(p.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -p[..., 2], p[..., 1]
    S[..., 1, 0], S[..., 1, 2] = p[..., 2], -p[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -p[..., 1], p[..., 0]
    return S


def voxel_residuals(voxels: ScanVoxels, T: np.ndarray) -> np.ndarray:
    """Compact residuals ``y_j = L U^T (mean_ref - (R mean_new + t))`` of every voxel at ``T``.

    T: (4, 4) correction. Returns (V, 3) float64, eigen frame of each keyframe voxel, m,
    masked (ambiguous) axes 0.
    """
    r = voxels.mean_ref - (voxels.mean_new @ T[:3, :3].T + T[:3, 3])
    return np.einsum("vji,vj->vi", voxels.U, r) * voxels.L


def _linear_system(voxels: ScanVoxels, active: np.ndarray, R: np.ndarray, t: np.ndarray):
    """``A = sum H^T W H`` (6, 6) and ``g = sum H^T W y`` (6,) over the active voxels at (R, t)."""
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
    J = np.concatenate([np.broadcast_to(-np.eye(3), (len(p), 3, 3)), _skew(p)], axis=2)  # dr/d(dt, dr)
    H = Ut @ J * L[:, :, None]
    HtW = np.transpose(H, (0, 2, 1)) @ W
    return np.einsum("vij,vjk->ik", HtW, H), np.einsum("vij,vj->i", HtW, y)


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


def _gauss_newton(voxels, active, T0, max_iterations, tol, condition_threshold):
    informative = active & voxels.L.any(axis=1)
    scale = float(np.sqrt(np.mean(np.sum(voxels.mean_ref[informative] ** 2, axis=1)))) if informative.any() else 1.0
    scale = scale if scale > 0 else 1.0
    R, t = T0[:3, :3].copy(), T0[:3, 3].copy()
    A_pinv, dropped, converged, iterations = np.zeros((6, 6)), np.eye(6), False, 0
    for iterations in range(1, max_iterations + 1):
        A, g = _linear_system(voxels, informative, R, t)
        A_pinv, dropped = _conditioned_inverse(A, scale, condition_threshold)
        delta = -A_pinv @ g
        R = (Rotation.from_rotvec(delta[3:]) * Rotation.from_matrix(R)).as_matrix()
        t = t + delta[:3]
        if np.sqrt(np.sum(delta[:3] ** 2) + scale**2 * np.sum(delta[3:] ** 2)) < tol:
            converged = True
            break
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T, A_pinv, iterations, dropped, converged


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
    dropped_directions (6, k), preliminary_T).
    """
    if len(voxels) == 0:
        raise ValueError("solve_scan: the frame has no voxels")
    if max_iterations < 1:
        raise ValueError(f"solve_scan: max_iterations must be >= 1, got {max_iterations}")
    T0 = np.eye(4) if initial_T is None else np.asarray(initial_T, dtype=np.float64)
    if T0.shape != (4, 4):
        raise ValueError(f"solve_scan: initial_T has shape {T0.shape}, expected (4, 4)")
    all_voxels = np.ones(len(voxels), dtype=bool)
    T, cov, it, dropped, conv = _gauss_newton(voxels, all_voxels, T0, max_iterations, tol, condition_threshold)
    preliminary = ScanSolution(T, cov, all_voxels, it, dropped, T, conv)
    if voxel_filter is None:
        return preliminary
    keep = _check_mask(voxel_filter(voxels, preliminary), len(voxels), f"solve_scan: voxel_filter {voxel_filter!r}")
    T, cov, it, dropped, conv = _gauss_newton(voxels, keep, preliminary.T, max_iterations, tol, condition_threshold)
    return ScanSolution(T, cov, keep.copy(), it, dropped, preliminary.T, conv)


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

_REPLACED_FIELDS = ("points_new", "mean_new", "cov_new", "d2d_full", "d2d_sampled")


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
            raise ValueError(f"monitor_filter: {estimator!r} predicted shape {translation.shape}, expected ({len(voxels)}, 3)")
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


def register_frames(batch, *, voxel_filter: VoxelFilter | None = None, use_counts: bool = True, **solver_options) -> FrameSolutions:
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
        solve_scan(ScanVoxels.from_batch(_take_batch(batch, g), use_counts=use_counts), voxel_filter=voxel_filter, **solver_options)
        for g in groups
    )
    return FrameSolutions(
        frame=ids,
        T=np.stack([s.T for s in sols]),
        covariance=np.stack([s.covariance for s in sols]),
        n_kept=np.array([int(s.kept.sum()) for s in sols]),
        solutions=sols,
    )
