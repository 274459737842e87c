"""The spherical grid's per-voxel work for :mod:`voxbench.voxels`: the first non-finite row, each point's spike
(azimuth-elevation cell), the points sorted by spike and range, the range clusters that make a spike's voxels,
the assignment of points to them, and the voxel moments (counts, means, covariances).
"""

from __future__ import annotations

import numpy as np
from numba import njit


_RUN = 16  # a spike's points are sorted by insertion in runs of this many, then merged


@njit(cache=True, nogil=True)
def first_nonfinite_row(points, voxel_of, all_rows):
    """(first, count) of the rows of ``points`` (P, 3) with a non-finite value; first = -1 when there is none.

    With ``all_rows`` False only the rows with ``voxel_of >= 0`` count (``voxel_of`` (P,) int); with it True
    ``voxel_of`` is not read (pass an empty array).
    """
    first = -1
    count = 0
    for i in range(points.shape[0]):
        if not all_rows and voxel_of[i] < 0:
            continue
        if not (np.isfinite(points[i, 0]) and np.isfinite(points[i, 1]) and np.isfinite(points[i, 2])):
            if first < 0:
                first = i
            count += 1
    return first, count


@njit(cache=True, nogil=True, inline="always")
def _spike_of(r, az, el, az_scale, el_lo, el_hi, el_scale, n_azimuth, n_elevation, min_range):
    """Spike index of one point's grid coordinates, -1 when it may be in no voxel (see :func:`spike_index`)."""
    if not (np.isfinite(r) and np.isfinite(az) and np.isfinite(el)):
        return -1
    if not (r >= min_range and el >= el_lo and el <= el_hi):
        return -1
    a = np.floor((az + np.pi) * az_scale)
    e = np.floor((el - el_lo) * el_scale)
    a = min(max(a, 0.0), n_azimuth - 1.0)
    e = min(max(e, 0.0), n_elevation - 1.0)
    return np.int64(a) * n_elevation + np.int64(e)


@njit(cache=True, nogil=True)
def spike_index(coords, az_scale, el_lo, el_hi, el_scale, n_azimuth, n_elevation, min_range):
    """Spike of each row of spherical grid coordinates ``coords`` (Q, 3): (Q,) int64, -1 where in no voxel.

    A row may be in a voxel when it is finite, ``r >= min_range`` and ``el_lo <= el <= el_hi``; its spike is
    ``a * n_elevation + e`` with ``a = floor((az + pi) * az_scale)`` and ``e = floor((el - el_lo) * el_scale)``
    clipped to the bins (``az_scale = n_azimuth / (2 pi)``, ``el_scale = n_elevation / (el_hi - el_lo)``,
    computed by the caller).
    """
    q = coords.shape[0]
    out = np.empty(q, dtype=np.int64)
    for i in range(q):
        out[i] = _spike_of(
            coords[i, 0],
            coords[i, 1],
            coords[i, 2],
            az_scale,
            el_lo,
            el_hi,
            el_scale,
            n_azimuth,
            n_elevation,
            min_range,
        )
    return out


@njit(cache=True, nogil=True)
def _sort_run(keys, rows, lo, hi, buf_keys, buf_rows):
    """Sort ``keys[lo:hi]`` ascending, stably, moving ``rows`` along; ``buf_*``: scratch of at least ``hi - lo``.

    Insertion sort of runs of ``_RUN`` elements, then bottom-up merges (ping-pong between the arrays and the
    scratch). Stable: an element passes only strictly larger keys, and a merge takes from the left run on ties.
    """
    for r0 in range(lo, hi, _RUN):
        r1 = min(r0 + _RUN, hi)
        for k in range(r0 + 1, r1):
            key, row = keys[k], rows[k]
            j = k - 1
            while j >= r0 and keys[j] > key:
                keys[j + 1] = keys[j]
                rows[j + 1] = rows[j]
                j -= 1
            keys[j + 1] = key
            rows[j + 1] = row
    n = hi - lo
    width = _RUN
    src_k, src_r, dst_k, dst_r = keys, rows, buf_keys, buf_rows
    src_off, dst_off = lo, 0  # the run data starts at src_off in src, is written from dst_off in dst
    in_buf = False
    while width < n:
        for a0 in range(0, n, 2 * width):
            m = min(a0 + width, n)
            b1 = min(a0 + 2 * width, n)
            i, j, o = a0, m, a0
            while i < m and j < b1:  # branch-free: selects, not jumps (the comparisons are unpredictable)
                ki, kj = src_k[src_off + i], src_k[src_off + j]
                right = kj < ki
                dst_k[dst_off + o] = kj if right else ki
                dst_r[dst_off + o] = src_r[src_off + j] if right else src_r[src_off + i]
                j += right
                i += 1 - right
                o += 1
            while i < m:
                dst_k[dst_off + o] = src_k[src_off + i]
                dst_r[dst_off + o] = src_r[src_off + i]
                i += 1
                o += 1
            while j < b1:
                dst_k[dst_off + o] = src_k[src_off + j]
                dst_r[dst_off + o] = src_r[src_off + j]
                j += 1
                o += 1
        src_k, src_r, dst_k, dst_r = dst_k, dst_r, src_k, src_r
        src_off, dst_off = dst_off, src_off
        in_buf = not in_buf
        width *= 2
    if in_buf:  # the sorted run ended in the scratch: copy it back
        for k in range(n):
            keys[lo + k] = buf_keys[k]
            rows[lo + k] = buf_rows[k]


@njit(cache=True, nogil=True)
def spike_sort(spike, r, n_spikes):
    """The rows with ``spike >= 0``, ordered by (spike, r), ties by row: ``np.lexsort((r[idx], spike[idx]))`` of them.

    spike: (P,) int64 in [-1, n_spikes); r: (P,) float64, finite where spike >= 0. Returns (n,) int64 row indices.
    A counting sort by spike (stable: rows in index order within a spike), then a stable sort by range inside
    each spike (:func:`_sort_run`): the permutation of the lexsort.
    """
    counts = np.zeros(n_spikes + 1, dtype=np.int64)
    for i in range(spike.shape[0]):
        if spike[i] >= 0:
            counts[spike[i] + 1] += 1
    biggest = 0
    for s in range(n_spikes):
        biggest = max(biggest, counts[s + 1])
        counts[s + 1] += counts[s]  # counts[s]: start of spike s
    n = counts[n_spikes]
    order = np.empty(n, dtype=np.int64)
    keys = np.empty(n, dtype=np.float64)
    fill = counts[:n_spikes].copy()
    for i in range(spike.shape[0]):
        s = spike[i]
        if s >= 0:
            order[fill[s]] = i
            keys[fill[s]] = r[i]
            fill[s] += 1
    buf_keys = np.empty(biggest, dtype=np.float64)
    buf_rows = np.empty(biggest, dtype=np.int64)
    for s in range(n_spikes):
        if counts[s + 1] - counts[s] > 1:
            _sort_run(keys, order, counts[s], counts[s + 1], buf_keys, buf_rows)
    return order


@njit(cache=True, nogil=True)
def spherical_clusters(pts, sp, rs, n_points, gap_m, pad_m, min_points, min_range_m):
    """The spherical voxels of points sorted by (spike, range): clusters, the nearest big one per spike, bounds.

    pts: (n,) int64 rows of the sorted points; sp: (n,) int64 their spikes; rs: (n,) float64 their ranges
    (ascending within a spike); n_points: P, rows of the scan. A cluster starts at a spike change or where
    two consecutive ranges differ by more than ``gap_m``; a spike's voxel is its first (nearest) cluster of at
    least ``min_points`` points; its range bounds are the cluster's, padded by ``pad_m`` but by at most half
    the gap to the spike's previous / next cluster, the lower one never below ``min_range_m``.

    Returns voxel_of (P,) int64 (-1: in no voxel), spikes (V,) int64, r_lo (V,) and r_hi (V,) float64.
    """
    n = pts.shape[0]
    voxel_of = np.full(n_points, -1, dtype=np.int64)
    # clusters: [starts[c], starts[c + 1])
    starts = np.empty(n + 1, dtype=np.int64)
    n_clusters = 0
    for k in range(n):
        if k == 0 or sp[k] != sp[k - 1] or (rs[k] - rs[k - 1]) > gap_m:
            starts[n_clusters] = k
            n_clusters += 1
    starts[n_clusters] = n
    # the kept cluster of each spike: the first with enough points (spikes come in ascending order)
    keep = np.empty(n_clusters, dtype=np.int64)
    n_keep = 0
    last_spike = -1
    for c in range(n_clusters):
        s = sp[starts[c]]
        if s != last_spike and starts[c + 1] - starts[c] >= min_points:
            keep[n_keep] = c
            n_keep += 1
            last_spike = s
    spikes = np.empty(n_keep, dtype=np.int64)
    r_lo = np.empty(n_keep, dtype=np.float64)
    r_hi = np.empty(n_keep, dtype=np.float64)
    for v in range(n_keep):
        c = keep[v]
        a, b = starts[c], starts[c + 1]  # b exclusive
        s = sp[a]
        rmin, rmax = rs[a], rs[b - 1]
        lo_pad = pad_m
        if c > 0 and sp[starts[c - 1]] == s:
            lo_pad = min(lo_pad, 0.5 * (rmin - rs[a - 1]))  # rs[a - 1]: the previous cluster's largest range
        hi_pad = pad_m
        if c + 1 < n_clusters and sp[b] == s:
            hi_pad = min(hi_pad, 0.5 * (rs[b] - rmax))  # rs[b]: the next cluster's smallest range
        spikes[v] = s
        r_lo[v] = max(rmin - lo_pad, min_range_m)
        r_hi[v] = rmax + hi_pad
        for k in range(a, b):
            voxel_of[pts[k]] = v
    return voxel_of, spikes, r_lo, r_hi


@njit(cache=True, nogil=True)
def spherical_fit(spike, r, n_spikes, gap_m, pad_m, min_points, min_range_m):
    """:func:`spike_sort` then :func:`spherical_clusters`: the spherical voxels of a keyframe scan.

    spike: (P,) int64 spike of each point, -1 when it may be in no voxel (:func:`spike_index`); r: (P,) float64
    ranges. Returns voxel_of (P,) int64, spikes (V,) int64, r_lo (V,), r_hi (V,) float64.
    """
    pts = spike_sort(spike, r, n_spikes)
    n = pts.shape[0]
    sp = np.empty(n, dtype=np.int64)
    rs = np.empty(n, dtype=np.float64)
    for k in range(n):
        sp[k] = spike[pts[k]]
        rs[k] = r[pts[k]]
    return spherical_clusters(pts, sp, rs, spike.shape[0], gap_m, pad_m, min_points, min_range_m)


@njit(cache=True, nogil=True)
def spherical_assign(coords, lookup, r_lo, r_hi, az_scale, el_lo, el_hi, el_scale, n_azimuth, n_elevation, min_range):
    """Voxel of each row of spherical grid coordinates ``coords`` (Q, 3): (Q,) int64, -1 outside every voxel.

    lookup: (n_spikes,) int64, voxel of each spike (-1: none); r_lo, r_hi: (V,) float64 range bounds of the
    voxels (closed). The spike of a row as :func:`spike_index` (its other arguments are those).
    """
    q = coords.shape[0]
    out = np.empty(q, dtype=np.int64)
    for i in range(q):
        r = coords[i, 0]
        s = _spike_of(
            r, coords[i, 1], coords[i, 2], az_scale, el_lo, el_hi, el_scale, n_azimuth, n_elevation, min_range
        )
        v = -1
        if s >= 0:
            v = lookup[s]
            if v >= 0 and not (r >= r_lo[v] and r <= r_hi[v]):
                v = -1
        out[i] = v
    return out


@njit(cache=True, nogil=True, error_model="numpy")  # numpy's division: 0 / 0 is NaN, not ZeroDivisionError
def voxel_moments(points, voxel_of, n_voxels):
    """Count (V,) int64, mean (V, 3) and sample covariance (ddof=1) (V, 3, 3) float64 of the points in each voxel.

    points: (P, 3) float64, finite where voxel_of >= 0; voxel_of: (P,) int in [-1, n_voxels) (rows < 0 ignored).
    Two passes, each adding point by point in row order (the order of ``np.bincount`` with weights): the sums,
    then the products of the centred coordinates ``(p[a] - mean[a]) * (p[b] - mean[b])``; mean NaN where a voxel
    has no point (``0 / 0``), cov NaN where it has fewer than two (the product sums divided by ``np.nan``): the
    same NaNs, bit for bit, as the numpy code this replaced.
    """
    count = np.zeros(n_voxels, dtype=np.int64)
    sums = np.zeros((n_voxels, 3), dtype=np.float64)
    for i in range(points.shape[0]):
        v = voxel_of[i]
        if v < 0:
            continue
        count[v] += 1
        sums[v, 0] += points[i, 0]
        sums[v, 1] += points[i, 1]
        sums[v, 2] += points[i, 2]
    mean = np.empty((n_voxels, 3), dtype=np.float64)
    for v in range(n_voxels):
        for k in range(3):
            # where empty 0 / 0: the NaN numpy's division gives (sign bit set on x86)
            mean[v, k] = sums[v, k] / count[v]
    prod = np.zeros((n_voxels, 6), dtype=np.float64)  # xx xy xz yy yz zz
    for i in range(points.shape[0]):
        v = voxel_of[i]
        if v < 0:
            continue
        dx = points[i, 0] - mean[v, 0]
        dy = points[i, 1] - mean[v, 1]
        dz = points[i, 2] - mean[v, 2]
        prod[v, 0] += dx * dx
        prod[v, 1] += dx * dy
        prod[v, 2] += dx * dz
        prod[v, 3] += dy * dy
        prod[v, 4] += dy * dz
        prod[v, 5] += dz * dz
    cov = np.empty((n_voxels, 3, 3), dtype=np.float64)
    for v in range(n_voxels):
        denom = np.float64(count[v] - 1) if count[v] >= 2 else np.nan
        j = 0
        for a in range(3):
            for b in range(a, 3):
                c = prod[v, j] / denom
                cov[v, a, b] = c
                cov[v, b, a] = c
                j += 1
    return count, mean, cov
