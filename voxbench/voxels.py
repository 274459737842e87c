"""Voxel grids for a keyframe scan (cartesian and ICET-style spherical), per-voxel statistics, U and L.

The flow for one scan pair::

    vox = grid.fit(keyframe_points)                  # voxels of the keyframe
    ref = voxel_statistics(keyframe_points, vox.voxel_of, vox.n_voxels)
    new = voxel_statistics(new_points, vox.assign(new_points), vox.n_voxels)
    eigvals, U = eigen_axes(ref.cov)                 # U: eigenvectors (columns), eigenvalues ascending
    L = compact_mask(vox, ref.mean, eigvals, U)      # compact axes (the ICET rule)

Grid coordinates (``bounds_lo`` / ``bounds_hi``):

- cartesian: ``(x, y, z)`` in metres, keyframe frame; a cell is ``[i*edge, (i+1)*edge)``
  on each axis, the grid is anchored at the keyframe origin.
- spherical: ``(range m, azimuth rad, elevation rad)`` about the keyframe sensor origin.
  Azimuth is ``atan2(y, x)`` in ``[-pi, pi)`` (``+pi`` is mapped to ``-pi``), so 0 is
  straight ahead (sensor x) and the wrap-around is directly behind; azimuth bins start
  at ``-pi`` and no bin straddles the wrap. Elevation is ``atan2(z, hypot(x, y))`` in
  ``[-pi/2, pi/2]``.

Point counts: a voxel has *at least* ``min_points`` keyframe points (both grids).
Covariances are sample covariances (``ddof=1``, as ``np.cov``), float64.

Non-finite input, the same in both grids: ``fit`` (the keyframe) raises ``ValueError`` naming
the first non-finite row; ``assign`` (another scan) puts a non-finite point in no voxel (-1);
:func:`voxel_statistics` raises on a non-finite point assigned to a voxel. A voxel with fewer
than two points has a NaN covariance (a sample covariance needs two), and its eigen axes are
NaN: callers keep voxels of at least ``min_points`` (>= 3 in recipes) in both scans.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

import numpy as np

from voxbench import exact
from voxbench import kernels

__all__ = [
    "CartesianGrid",
    "SphericalGrid",
    "Voxelization",
    "VoxelStats",
    "voxel_statistics",
    "eigen_axes",
    "compact_mask",
    "COMPACT_SIGMAS",
]

#: Half-length of an axis, in standard deviations, tested against the voxel by the ICET rule.
COMPACT_SIGMAS = 3.0

_KEY_BITS = 21
_KEY_OFFSET = 1 << (_KEY_BITS - 1)  # cell indices in [-2**20, 2**20)
_KEY_MASK = (1 << _KEY_BITS) - 1


def _as_points(points, name: str = "points") -> np.ndarray:
    """``points`` as a (P, 3) float64 array, or a ValueError naming ``name``."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (P, 3), got {np.shape(points)}")
    return arr


_NO_ROWS = np.zeros(0, dtype=np.int64)


def _require_finite(points: np.ndarray, voxel_of=None, name: str = "points") -> None:
    """ValueError naming the first non-finite row of ``points`` (among the rows with ``voxel_of >= 0``, if given)."""
    if voxel_of is None:
        k, n_bad = kernels.first_nonfinite_row(points, _NO_ROWS, True)
    else:
        k, n_bad = kernels.first_nonfinite_row(points, voxel_of, False)
    if k >= 0:
        raise ValueError(f"{name}: row {k} ({points[k].tolist()}) is not finite ({n_bad} such rows)")


# --------------------------------------------------------------------------------------
# Voxelization: the result of grid.fit
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Voxelization:
    """The voxels a grid found in a keyframe scan.

    Attributes:
        voxel_of: (P,) int64, voxel index of each keyframe point, -1 when in no voxel.
        bounds_lo: (V, 3) float64, voxel lower bounds in grid coordinates
            (cartesian: x, y, z m; spherical: range m, azimuth rad, elevation rad).
        bounds_hi: (V, 3) float64, voxel upper bounds in grid coordinates.
        centers: (V, 3) float64, voxel centres, cartesian, keyframe frame, m
            (spherical: the point at the middle range, azimuth and elevation).
        kind: ``"cartesian"`` or ``"spherical"``.
        grid: the :class:`CartesianGrid` or :class:`SphericalGrid` that made it.
        cell: (V,) int64, grid cell of each voxel (cartesian: packed cell index;
            spherical: spike index ``azimuth_bin * n_elevation + elevation_bin``).
    """

    voxel_of: np.ndarray
    bounds_lo: np.ndarray
    bounds_hi: np.ndarray
    centers: np.ndarray
    kind: str
    grid: Union["CartesianGrid", "SphericalGrid"]
    cell: np.ndarray

    @property
    def n_voxels(self) -> int:
        """V, the number of voxels."""
        return int(self.bounds_lo.shape[0])

    def __len__(self) -> int:
        return self.n_voxels

    def to_grid_coords(self, points) -> np.ndarray:
        """(Q, 3) cartesian points, keyframe frame -> (Q, 3) float64 grid coordinates."""
        return self.grid.to_grid_coords(points)

    def assign(self, points) -> np.ndarray:
        """Put another scan's points into these voxels, by their bounds.

        Args:
            points: (Q, 3) float, keyframe frame (i.e. already placed by the pose estimate), m.

        Returns:
            (Q,) int64 voxel index of each point, -1 outside every voxel. On the keyframe
            points themselves it returns ``voxel_of``.
        """
        return self.grid._assign(self, _as_points(points))

    def contains_grid_coords(self, coords, voxel) -> np.ndarray:
        """Whether grid coordinates lie inside given voxels (closed bounds).

        Args:
            coords: (Q, 3) float, grid coordinates (see :meth:`to_grid_coords`).
            voxel: (Q,) int, voxel index for each row; -1 gives False.

        Returns:
            (Q,) bool. NaN coordinates give False.
        """
        coords = _as_points(coords, "coords")
        voxel = np.asarray(voxel)
        if voxel.shape != (coords.shape[0],):
            raise ValueError(f"voxel: expected shape ({coords.shape[0]},), got {voxel.shape}")
        if voxel.size and voxel.max(initial=-1) >= self.n_voxels:
            raise ValueError(f"voxel: index {int(voxel.max())} out of range for {self.n_voxels} voxels")
        ok = voxel >= 0
        v = np.where(ok, voxel, 0)
        if self.n_voxels == 0:
            return np.zeros(coords.shape[0], dtype=bool)
        lo = self.bounds_lo[v]
        hi = self.bounds_hi[v]
        return ok & np.all((coords >= lo) & (coords <= hi), axis=1)

    def subset(self, keep) -> "Voxelization":
        """The voxels ``keep`` ((K,) int indices, ascending or not) as a new Voxelization.

        Voxel ``keep[i]`` becomes voxel ``i``; ``voxel_of`` is renumbered (points of dropped
        voxels get -1), and ``assign`` then fills only the kept voxels.
        """
        keep = np.asarray(keep, dtype=np.int64).reshape(-1)
        if keep.size and (keep.min() < 0 or keep.max() >= self.n_voxels):
            raise ValueError(f"keep: indices must be in [0, {self.n_voxels}), got {keep.min()}..{keep.max()}")
        if np.unique(keep).size != keep.size:
            raise ValueError("keep: indices must be distinct")
        remap = np.full(self.n_voxels + 1, -1, dtype=np.int64)
        remap[keep] = np.arange(keep.size, dtype=np.int64)
        return Voxelization(
            voxel_of=remap[self.voxel_of],  # -1 indexes the trailing -1
            bounds_lo=self.bounds_lo[keep],
            bounds_hi=self.bounds_hi[keep],
            centers=self.centers[keep],
            kind=self.kind,
            grid=self.grid,
            cell=self.cell[keep],
        )

    def contains_points(self, points, voxel) -> np.ndarray:
        """Whether cartesian points (Q, 3), keyframe frame, lie inside voxels ``voxel`` (Q,): (Q,) bool."""
        return self.contains_grid_coords(self.to_grid_coords(points), voxel)


# --------------------------------------------------------------------------------------
# Cartesian grid
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CartesianGrid:
    """Cubic cells of edge ``edge_m`` anchored at the keyframe origin.

    A voxel is an occupied cell with at least ``min_points`` keyframe points.

    Args:
        edge_m: cell edge, m (> 0).
        min_points: least keyframe points for a cell to be a voxel (>= 1).
    """

    edge_m: float
    min_points: int = 50
    kind: str = field(default="cartesian", init=False)

    def __post_init__(self):
        if not (np.isfinite(self.edge_m) and self.edge_m > 0):
            raise ValueError(f"CartesianGrid.edge_m: must be a positive finite length in m, got {self.edge_m!r}")
        if int(self.min_points) != self.min_points or self.min_points < 1:
            raise ValueError(f"CartesianGrid.min_points: must be an integer >= 1, got {self.min_points!r}")

    def as_dict(self) -> dict:
        """The grid's parameters as a JSON-able dict (for dataset metadata)."""
        return {"kind": self.kind, "edge_m": float(self.edge_m), "min_points": int(self.min_points)}

    def to_grid_coords(self, points) -> np.ndarray:
        """(Q, 3) points -> (Q, 3) float64 grid coordinates (x, y, z m: the identity)."""
        return _as_points(points).copy()

    def _cell_keys(self, points: np.ndarray, strict: bool) -> tuple[np.ndarray, np.ndarray]:
        """Packed int64 cell key of each point and a (P,) bool of which keys are valid."""
        with np.errstate(invalid="ignore"):
            ijk = np.floor(points / self.edge_m)
        ok = np.all(np.isfinite(ijk), axis=1) & np.all(np.abs(ijk + 0.5) < _KEY_OFFSET, axis=1)
        if strict and not ok.all():
            bad = int(np.flatnonzero(~ok)[0])
            raise ValueError(
                f"points: row {bad} ({points[bad].tolist()}) is not finite or lies beyond "
                f"{_KEY_OFFSET} cells of edge_m={self.edge_m} from the origin"
            )
        ijk = np.where(ok[:, None], ijk, 0).astype(np.int64) + _KEY_OFFSET
        keys = (ijk[:, 0] << (2 * _KEY_BITS)) | (ijk[:, 1] << _KEY_BITS) | ijk[:, 2]
        return keys, ok

    @staticmethod
    def _unpack(keys: np.ndarray) -> np.ndarray:
        """(V,) packed keys -> (V, 3) int64 cell indices."""
        i = (keys >> (2 * _KEY_BITS)) & _KEY_MASK
        j = (keys >> _KEY_BITS) & _KEY_MASK
        k = keys & _KEY_MASK
        return np.stack([i, j, k], axis=1) - _KEY_OFFSET

    def fit(self, points) -> Voxelization:
        """Voxelise a keyframe scan.

        Args:
            points: (P, 3) float, keyframe frame, m. Must be finite.

        Returns:
            :class:`Voxelization`; voxels are ordered by cell index (x, then y, then z).
        """
        points = _as_points(points)
        keys, _ = self._cell_keys(points, strict=True)
        cells, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        keep = counts >= self.min_points
        cell_to_voxel = np.full(cells.shape[0], -1, dtype=np.int64)
        cell_to_voxel[keep] = np.arange(int(keep.sum()), dtype=np.int64)
        voxel_of = cell_to_voxel[inverse.reshape(-1)]
        kept = cells[keep]
        lo = self._unpack(kept).astype(np.float64) * self.edge_m
        hi = lo + self.edge_m
        return Voxelization(
            voxel_of=voxel_of,
            bounds_lo=lo,
            bounds_hi=hi,
            centers=0.5 * (lo + hi),
            kind=self.kind,
            grid=self,
            cell=kept,
        )

    def _assign(self, vox: Voxelization, points: np.ndarray) -> np.ndarray:
        keys, ok = self._cell_keys(points, strict=False)
        out = np.full(points.shape[0], -1, dtype=np.int64)
        if vox.n_voxels == 0:
            return out
        order = np.argsort(vox.cell, kind="stable")  # cells are sorted after fit, maybe not after subset
        cells = vox.cell[order]
        pos = np.minimum(np.searchsorted(cells, keys), vox.n_voxels - 1)
        hit = ok & (cells[pos] == keys)
        out[hit] = order[pos[hit]]
        return out


# --------------------------------------------------------------------------------------
# Spherical grid (ICET)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SphericalGrid:
    """ICET-style spherical voxels: azimuth x elevation "spikes", one range bin per spike.

    The sky around the keyframe sensor is cut into ``fid`` azimuth bins over ``2*pi``
    (starting at ``-pi``) and ``fid // 3`` elevation bins over ``elevation_span_rad``.
    In each spike the points' ranges are sorted and split into clusters wherever two
    consecutive ranges differ by more than ``gap_m``. The voxel of a spike is its
    nearest cluster with at least ``min_points`` points (nearer, smaller clusters are
    skipped), with its range bounds padded by ``pad_m`` on each side, but by at most half
    the gap to a neighbouring cluster of the same spike (so the padded voxel never takes
    another cluster's points), and never below ``min_range_m``. Points nearer than
    ``min_range_m`` or outside the elevation span are in no voxel.

    Args:
        fid: azimuth bins over 2*pi (>= 3); elevation bins are ``fid // 3``.
        elevation_span_rad: (lo, hi) elevation span covered by the elevation bins, rad.
        min_range_m: points nearer than this are ignored, m.
        gap_m: a range gap larger than this splits a spike into clusters, m.
        pad_m: most padding of a cluster's range bounds, m.
        min_points: least keyframe points for a cluster to be a voxel (>= 1).
    """

    fid: int
    elevation_span_rad: tuple[float, float]
    min_range_m: float = 0.0
    gap_m: float = 0.5
    pad_m: float = 0.5
    min_points: int = 50
    kind: str = field(default="spherical", init=False)

    def __post_init__(self):
        if int(self.fid) != self.fid or self.fid < 3:
            raise ValueError(f"SphericalGrid.fid: must be an integer >= 3, got {self.fid!r}")
        span = tuple(float(x) for x in np.asarray(self.elevation_span_rad, dtype=np.float64).reshape(-1))
        if len(span) != 2 or not (-np.pi / 2 <= span[0] < span[1] <= np.pi / 2):
            raise ValueError(
                "SphericalGrid.elevation_span_rad: expected (lo, hi) with "
                f"-pi/2 <= lo < hi <= pi/2 rad, got {self.elevation_span_rad!r}"
            )
        object.__setattr__(self, "elevation_span_rad", span)
        for name in ("min_range_m", "gap_m", "pad_m"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val >= 0):
                raise ValueError(f"SphericalGrid.{name}: must be a finite length >= 0 m, got {val!r}")
        if int(self.min_points) != self.min_points or self.min_points < 1:
            raise ValueError(f"SphericalGrid.min_points: must be an integer >= 1, got {self.min_points!r}")

    @property
    def n_azimuth(self) -> int:
        """Azimuth bins (``fid``)."""
        return int(self.fid)

    @property
    def n_elevation(self) -> int:
        """Elevation bins (``fid // 3``)."""
        return int(self.fid) // 3

    @property
    def n_spikes(self) -> int:
        """Azimuth x elevation cells."""
        return self.n_azimuth * self.n_elevation

    def as_dict(self) -> dict:
        """The grid's parameters as a JSON-able dict (for dataset metadata)."""
        return {
            "kind": self.kind,
            "fid": int(self.fid),
            "elevation_span_rad": list(self.elevation_span_rad),
            "min_range_m": float(self.min_range_m),
            "gap_m": float(self.gap_m),
            "pad_m": float(self.pad_m),
            "min_points": int(self.min_points),
        }

    @staticmethod
    def to_grid_coords(points) -> np.ndarray:
        """(Q, 3) cartesian points, keyframe sensor frame -> (Q, 3) float64 (range m, azimuth rad, elevation rad).

        Azimuth ``atan2(y, x)`` in ``[-pi, pi)``; elevation ``atan2(z, hypot(x, y))`` in ``[-pi/2, pi/2]``.
        """
        p = _as_points(points)
        rxy = exact.hypot(p[:, 0], p[:, 1])
        r = exact.hypot(rxy, p[:, 2])
        az = exact.arctan2(p[:, 1], p[:, 0])
        az = np.where(az >= np.pi, az - 2 * np.pi, az)
        el = exact.arctan2(p[:, 2], rxy)
        return np.stack([r, az, el], axis=1)

    @staticmethod
    def from_grid_coords(coords) -> np.ndarray:
        """(Q, 3) (range m, azimuth rad, elevation rad) -> (Q, 3) float64 cartesian, m."""
        c = _as_points(coords, "coords")
        r, az, el = c[:, 0], c[:, 1], c[:, 2]
        ce = exact.cos(el)
        return np.stack([r * ce * exact.cos(az), r * ce * exact.sin(az), r * exact.sin(el)], axis=1)

    def _spike_args(self) -> tuple:
        """The grid's arguments of :func:`voxbench.kernels.spike_index` (after ``coords``)."""
        lo, hi = self.elevation_span_rad
        scale_az = self.n_azimuth / (2 * np.pi)
        scale_el = self.n_elevation / (hi - lo)
        return scale_az, lo, hi, scale_el, self.n_azimuth, self.n_elevation, float(self.min_range_m)

    def _spike_of(self, coords: np.ndarray) -> np.ndarray:
        """Spike index (Q,) int64 of grid coordinates, -1 for the points that may be in no voxel.

        A point may be in a voxel when its coordinates are finite, its range at least ``min_range_m`` and its
        elevation inside the span; its spike is ``a * n_elevation + e``, the azimuth bin
        ``floor((az + pi) * n_azimuth / (2 pi))`` and the elevation bin ``floor((el - lo) * n_elevation / (hi - lo))``
        clipped to the bins.
        """
        return kernels.spike_index(coords, *self._spike_args())

    def _spikes(self, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spike index (Q,) int64 of grid coordinates (0 where not valid) and (Q,) bool of points that may be in a voxel."""
        spike = self._spike_of(coords)
        valid = spike >= 0
        spike[~valid] = 0
        return spike, valid

    def fit(self, points) -> Voxelization:
        """Voxelise a keyframe scan.

        Args:
            points: (P, 3) float, keyframe sensor frame (the sensor at the origin), m. Must be finite.

        Returns:
            :class:`Voxelization`; at most one voxel per spike, voxels ordered by spike.
        """
        points = _as_points(points)
        _require_finite(points)  # as CartesianGrid.fit: a keyframe with NaN is refused, not silently thinned
        coords = self.to_grid_coords(points)
        # Valid points sorted by (spike, range), split into clusters at spike changes and range gaps, the
        # nearest cluster of enough points in each spike kept and padded (voxbench.kernels.spherical_fit).
        voxel_of, spikes, r_lo, r_hi = kernels.spherical_fit(
            self._spike_of(coords),
            coords[:, 0],
            self.n_spikes,
            float(self.gap_m),
            float(self.pad_m),
            int(self.min_points),
            float(self.min_range_m),
        )
        return self._voxelization(voxel_of, spikes, r_lo, r_hi)

    def _spike_bounds(self, spikes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        a = spikes // self.n_elevation
        e = spikes % self.n_elevation
        daz = 2 * np.pi / self.n_azimuth
        lo, hi = self.elevation_span_rad
        dele = (hi - lo) / self.n_elevation
        az_lo = -np.pi + a * daz
        az_hi = np.where(a == self.n_azimuth - 1, np.pi, -np.pi + (a + 1) * daz)
        el_lo = lo + e * dele
        el_hi = np.where(e == self.n_elevation - 1, hi, lo + (e + 1) * dele)
        return az_lo, az_hi, el_lo, el_hi

    def _voxelization(self, voxel_of, spikes, r_lo, r_hi) -> Voxelization:
        az_lo, az_hi, el_lo, el_hi = self._spike_bounds(spikes)
        blo = np.stack([r_lo, az_lo, el_lo], axis=1).astype(np.float64)
        bhi = np.stack([r_hi, az_hi, el_hi], axis=1).astype(np.float64)
        centers = self.from_grid_coords(0.5 * (blo + bhi))
        return Voxelization(
            voxel_of=voxel_of,
            bounds_lo=blo,
            bounds_hi=bhi,
            centers=centers,
            kind=self.kind,
            grid=self,
            cell=spikes.astype(np.int64),
        )

    def _assign(self, vox: Voxelization, points: np.ndarray) -> np.ndarray:
        coords = self.to_grid_coords(points)
        lookup = np.full(self.n_spikes, -1, dtype=np.int64)
        lookup[vox.cell] = np.arange(vox.n_voxels, dtype=np.int64)
        # a point's spike's voxel, when the point lies within its range bounds (voxbench.kernels.spherical_assign)
        return kernels.spherical_assign(coords, lookup, vox.bounds_lo[:, 0], vox.bounds_hi[:, 0], *self._spike_args())


# --------------------------------------------------------------------------------------
# Per-voxel statistics, eigen axes, compact mask
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class VoxelStats:
    """Per-voxel point statistics.

    Attributes:
        count: (V,) int64, points in each voxel.
        mean: (V, 3) float64, mean of the voxel's points, same frame as the points, m; NaN when count is 0.
        cov: (V, 3, 3) float64, sample covariance (ddof=1), m^2; NaN when count < 2.
    """

    count: np.ndarray
    mean: np.ndarray
    cov: np.ndarray


def voxel_statistics(points, voxel_of, n_voxels: int) -> VoxelStats:
    """Count, mean and sample covariance (ddof=1) of the points in each voxel (a compiled kernel).

    Two passes (means, then centred outer products) so that voxels far from the origin
    keep their precision.

    Args:
        points: (P, 3) float (float32 is promoted to float64), m.
        voxel_of: (P,) int, voxel of each point, -1 for points in no voxel.
        n_voxels: V.

    Returns:
        :class:`VoxelStats` with float64 ``mean`` (V, 3) and ``cov`` (V, 3, 3): ``mean`` NaN for a
        voxel without points, ``cov`` NaN for one with fewer than 2 (a one-point voxel has no
        sample covariance). Raises ``ValueError`` naming the row of a non-finite point in a voxel.
    """
    points = _as_points(points)
    voxel_of = np.asarray(voxel_of)
    if voxel_of.shape != (points.shape[0],):
        raise ValueError(f"voxel_of: expected shape ({points.shape[0]},) to match points, got {voxel_of.shape}")
    if not np.issubdtype(voxel_of.dtype, np.integer):
        _require_finite(points, np.where(voxel_of >= 0, 0, -1))  # the first error, as for an integer voxel_of
        raise ValueError(f"voxel_of: expected an integer array, got dtype {voxel_of.dtype}")
    _require_finite(points, voxel_of)
    n_voxels = int(n_voxels)
    if n_voxels < 0:
        raise ValueError(f"n_voxels: must be >= 0, got {n_voxels}")
    if voxel_of.size and voxel_of.max() >= n_voxels:
        raise ValueError(f"voxel_of: index {int(voxel_of.max())} out of range for n_voxels={n_voxels}")
    # sums and centred products added point by point in row order (voxbench.kernels.voxel_moments)
    count, mean, cov = kernels.voxel_moments(points, voxel_of.astype(np.int64, copy=False), n_voxels)
    return VoxelStats(count=count, mean=mean, cov=cov)


def eigen_axes(cov) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of voxel covariances with a deterministic sign per eigenvector.

    Sign convention: each eigenvector's largest-magnitude component is positive (on a
    tie, the first such component). ``U`` is orthogonal but not necessarily a proper
    rotation (det may be -1). Rows whose covariance is not finite give NaN.

    Args:
        cov: (V, 3, 3) float (or one (3, 3)), symmetric, m^2.

    Returns:
        eigvals: (V, 3) float64, ascending, m^2.
        U: (V, 3, 3) float64, eigenvectors as columns (``U[v, :, k]`` goes with ``eigvals[v, k]``).
    """
    c = np.asarray(cov, dtype=np.float64)
    single = c.ndim == 2
    if single:
        c = c[None]
    if c.ndim != 3 or c.shape[1:] != (3, 3):
        raise ValueError(f"cov: expected shape (V, 3, 3) or (3, 3), got {np.shape(cov)}")
    V = c.shape[0]
    eigvals = np.full((V, 3), np.nan)
    U = np.full((V, 3, 3), np.nan)
    ok = np.isfinite(c).all(axis=(1, 2))
    if ok.any():
        cs = c[ok]
        # symmetrised, each column's largest-magnitude component positive (voxbench.exact.eigh3: no LAPACK)
        w, u = exact.eigh3(cs)
        eigvals[ok] = w
        U[ok] = u
    if single:
        return eigvals[0], U[0]
    return eigvals, U


def compact_mask(vox: Voxelization, mean, eigvals, U) -> np.ndarray:
    """The compact-axis mask L of each voxel (the ICET rule).

    Axis k of voxel v is ambiguous (False) when both ends ``mean ± 3*sqrt(eigvals[v, k]) * U[v, :, k]``
    lie outside the voxel (cartesian: its box; spherical: its range, azimuth and elevation
    bounds), and compact (True) otherwise. Voxels with NaN statistics get all False.

    Args:
        vox: the keyframe :class:`Voxelization` the statistics belong to.
        mean: (V, 3) float, keyframe voxel means, keyframe frame, m.
        eigvals: (V, 3) float, ascending eigenvalues, m^2 (tiny negatives are clipped to 0).
        U: (V, 3, 3) float, eigenvectors as columns.

    Returns:
        L: (V, 3) bool, True where axis k of U is compact (kept).
    """
    V = vox.n_voxels
    mean = np.asarray(mean, dtype=np.float64)
    eigvals = np.asarray(eigvals, dtype=np.float64)
    U = np.asarray(U, dtype=np.float64)
    for name, arr, shape in (("mean", mean, (V, 3)), ("eigvals", eigvals, (V, 3)), ("U", U, (V, 3, 3))):
        if arr.shape != shape:
            raise ValueError(f"{name}: expected shape {shape} for {V} voxels, got {arr.shape}")
    with np.errstate(invalid="ignore"):
        half = COMPACT_SIGMAS * np.sqrt(np.clip(eigvals, 0.0, None))  # (V, 3)
    axes = np.swapaxes(U, 1, 2) * half[:, :, None]  # (V, k, 3): row k = half-length * U[:, :, k]
    ends = np.stack([mean[:, None, :] + axes, mean[:, None, :] - axes], axis=2)  # (V, k, 2, 3)
    voxel = np.broadcast_to(np.arange(V)[:, None, None], (V, 3, 2)).reshape(-1)
    inside = vox.contains_points(ends.reshape(-1, 3), voxel).reshape(V, 3, 2)
    return inside.any(axis=2)
