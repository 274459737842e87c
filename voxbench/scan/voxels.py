"""The voxels of one frame with fixed correspondences (:class:`ScanVoxels`) and a solved frame
(:class:`ScanSolution`), the types every solver and voxel filter of :mod:`voxbench.scan` shares."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation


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


def _take_batch(batch, idx):
    if hasattr(batch, "take"):
        return batch.take(idx)
    return SimpleNamespace(**{k: (v[idx] if isinstance(v, np.ndarray) else v) for k, v in vars(batch).items()})
