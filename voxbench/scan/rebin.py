"""The keyframe side of a scan pair (:class:`KeyframeVoxels`) and the new scan re-binned into its voxels at a pose
(:class:`_Rebinner`, :func:`scan_voxels_at`): what ICET's solver recomputes at every step."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench.pose import matmul_small
from voxbench.sampling import draw_key, sample_per_voxel
from voxbench.scan.solver import _range_scale
from voxbench.scan.voxels import ScanVoxels

# --------------------------------------------------------------------------------------
# ICET: the new scan re-binned into the keyframe's voxels at every iteration
# --------------------------------------------------------------------------------------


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
