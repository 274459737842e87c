"""Compiled kernels (numba): the per-voxel work of :mod:`voxbench.voxels` and the ray set-up of the ray caster.

Each kernel is one or two plain loops over the points that replace a chain of numpy calls, with the same
arithmetic in the same order, so that the results are bit-identical to the numpy code they replaced:

- only IEEE ``+ - * /``, comparisons, ``floor`` and integer work happen here; the transcendental functions
  (``hypot``, ``arctan2``, ``cos``, ``sin`` of the grid coordinates) stay in numpy, whose SIMD loops may round
  differently from the scalar libm calls numba makes;
- sums are accumulated point by point in index order, the order of ``np.bincount(..., weights=...)``;
- no ``fastmath`` (which would let LLVM reassociate sums or contract ``a * b + c`` into an FMA) and no
  ``parallel`` (generation already runs one process per core).

``cache=True`` keeps the compiled code in ``__pycache__`` (or ``NUMBA_CACHE_DIR``): a fresh process loads it
instead of compiling. The kernels take validated arrays (shapes, dtypes, bounds checked by the callers in
:mod:`voxbench.voxels`); they do no argument checking of their own.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "first_nonfinite_row",
    "spike_index",
    "spike_sort",
    "spherical_clusters",
    "spherical_fit",
    "spherical_assign",
    "voxel_moments",
    "keyed_uniform",
    "keyed_sample",
    "hit_distances",
    "column_rays",
    "face_normals",
    "actor_columns",
    "sensor_in_body",
    "column_bounds",
    "column_means",
    "mean_displacement",
]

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


_WEYL = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, nogil=True, inline="always")
def _splitmix(x):
    x ^= x >> np.uint64(30)
    x *= _MIX1
    x ^= x >> np.uint64(27)
    x *= _MIX2
    x ^= x >> np.uint64(31)
    return x


@njit(cache=True, nogil=True)
def keyed_uniform(key, item, counter):
    """A float64 uniform in [0, 1) that depends only on ``(key, item, counter)`` (SplitMix64, 53 bits).

    ``item`` names what the draw belongs to (a voxel's cell), ``counter`` which of its draws it is.
    """
    state = _splitmix(np.uint64(key) + (np.uint64(item) + np.uint64(1)) * _WEYL)
    x = _splitmix(state + (np.uint64(counter) + np.uint64(1)) * _WEYL)
    return np.float64(x >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True)
def _keyed_order(u, n):
    """The first ``min(n, len(u))`` entries of ``np.argsort(u, kind="mergesort")`` (stable: ties by index).

    When ``u`` is much longer than ``n``, only the entries at or below its n-th smallest value are sorted:
    they hold the first n of the stable order, in the same relative order.
    """
    c = u.shape[0]
    if c <= 4 * n:
        return np.argsort(u, kind="mergesort")[: min(n, c)]
    threshold = np.partition(u, n - 1)[n - 1]
    m = 0
    for k in range(c):
        m += u[k] <= threshold
    cand = np.empty(m, dtype=np.int64)
    j = 0
    for k in range(c):
        if u[k] <= threshold:
            cand[j] = k
            j += 1
    return cand[np.argsort(u[cand], kind="mergesort")[:n]]


@njit(cache=True, nogil=True)
def keyed_sample(members, starts, counts, items, n, key):
    """(V, n) int64: ``n`` of each group's ``members`` in a random order keyed by ``(key, items[v])``.

    members: (M,) int64, the groups' members one group after the other, each in a fixed order;
    starts, counts: (V,) int64 of each group in ``members``; items: (V,) uint64 identity of each group.
    A group of at least ``n`` members gives ``n`` of them without replacement (a uniform random
    permutation's first ``n``: member k's rank is that of its draw ``(key, item, 2k)``); a smaller
    one gives all its members in that order, then draws with replacement (draws ``2k + 1``). A
    group's result depends on its own members, ``key`` and ``item`` only.
    """
    V = starts.shape[0]
    out = np.empty((V, n), dtype=np.int64)
    for v in range(V):
        c = counts[v]
        u = np.empty(c)
        for k in range(c):
            u[k] = keyed_uniform(key, items[v], 2 * k)
        order = _keyed_order(u, n)
        s = starts[v]
        for k in range(min(n, c)):
            out[v, k] = members[s + order[k]]
        for k in range(c, n):
            j = np.int64(keyed_uniform(key, items[v], 2 * k + 1) * c)
            out[v, k] = members[s + order[min(j, c - 1)]]
    return out


@njit(cache=True, nogil=True, inline="always")
def _edges(vertices, a, b, c):
    """The edges ``b - a`` and ``c - a`` of triangle (a, b, c) as six float64 components."""
    return (
        vertices[b, 0] - vertices[a, 0],
        vertices[b, 1] - vertices[a, 1],
        vertices[b, 2] - vertices[a, 2],
        vertices[c, 0] - vertices[a, 0],
        vertices[c, 1] - vertices[a, 1],
        vertices[c, 2] - vertices[a, 2],
    )


@njit(cache=True, nogil=True)
def hit_distances(origins, directions, vertices, faces, triangle, out):
    """``out[i]`` = the distance along ray i to the plane of its hit triangle (where ``triangle[i] >= 0``).

    origins, directions: (M, 3) float32 rays; vertices (V, 3) float64, faces (F, 3) int64 of the
    mesh; triangle (M,) int32 hit triangles (-1: miss, left alone); out (M,) float32. Moller-Trumbore's
    ``t`` in float64 in a fixed order of operations; a triangle seen edge-on (zero determinant)
    keeps the value it had.
    """
    for i in range(triangle.shape[0]):
        f = triangle[i]
        if f < 0:
            continue
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        ox = np.float64(origins[i, 0]) - vertices[a, 0]
        oy = np.float64(origins[i, 1]) - vertices[a, 1]
        oz = np.float64(origins[i, 2]) - vertices[a, 2]
        dx = np.float64(directions[i, 0])
        dy = np.float64(directions[i, 1])
        dz = np.float64(directions[i, 2])
        e1x, e1y, e1z, e2x, e2y, e2z = _edges(vertices, a, b, c)
        px = dy * e2z - dz * e2y
        py = dz * e2x - dx * e2z
        pz = dx * e2y - dy * e2x
        det = e1x * px + e1y * py + e1z * pz
        if det == 0.0:
            continue
        qx = oy * e1z - oz * e1y
        qy = oz * e1x - ox * e1z
        qz = ox * e1y - oy * e1x
        out[i] = np.float32((e2x * qx + e2y * qy + e2z * qz) / det)


@njit(cache=True, nogil=True)
def column_rays(sensor_dirs, rot_t, positions, origins, directions):
    """World rays of n firing columns of R rays each, written into ``origins`` and ``directions`` (n * R, 3).

    sensor_dirs: (n, R, 3) float32 ray directions, sensor frame; rot_t: (n, 3, 3) float32 ``R_c^T`` of each
    column's pose; positions: (n, 3) float32 sensor origins. Ray ``c * R + r`` starts at ``positions[c]`` along
    ``sensor_dirs[c, r] @ rot_t[c]``, the three float32 products summed in index order (as ``exact.matmul``).
    """
    n, r = sensor_dirs.shape[0], sensor_dirs.shape[1]
    for c in range(n):
        for k in range(r):
            i = c * r + k
            d0, d1, d2 = sensor_dirs[c, k, 0], sensor_dirs[c, k, 1], sensor_dirs[c, k, 2]
            for j in range(3):
                v = d0 * rot_t[c, 0, j]
                v = v + d1 * rot_t[c, 1, j]
                v = v + d2 * rot_t[c, 2, j]
                directions[i, j] = v
                origins[i, j] = positions[c, j]


@njit(cache=True, nogil=True)
def column_bounds(points):
    """(lo (3,), hi (3,)) float64: the minimum and maximum of each column of (P, 3) float64 points, P >= 1.

    ``points.min(axis=0)`` and ``points.max(axis=0)`` (NaN where a column has one), which numpy computes
    one row at a time, 50 times slower for a few thousand rows; a zero's sign may differ from numpy's.
    """
    lo = points[0].copy()
    hi = points[0].copy()
    for i in range(1, points.shape[0]):
        for k in range(3):
            x = points[i, k]
            if x < lo[k] or x != x:
                lo[k] = x
            if x > hi[k] or x != x:
                hi[k] = x
    return lo, hi


@njit(cache=True, nogil=True)
def column_means(points):
    """(3,) float64 ``points.mean(axis=0)`` of (P, 3) float64 C-contiguous points, bit for bit: numpy adds
    the rows of a C-contiguous array one after the other (no pairwise summation along axis 0), then
    divides by P."""
    s = np.zeros(3)
    for i in range(points.shape[0]):
        for k in range(3):
            s[k] += points[i, k]
    return s / points.shape[0]


@njit(cache=True, nogil=True)
def face_normals(vertices, faces):
    """(F, 3) float32 unit normals of a mesh's triangles (0 for a degenerate one), as the numpy code they replaced:
    ``np.cross(b - a, c - a)`` in float64, divided by its ``np.linalg.norm`` (squares summed left to right, then
    sqrt) where that is > 0, rounded to float32. vertices: (V, 3) float64; faces: (F, 3) int64."""
    out = np.zeros((faces.shape[0], 3), np.float32)
    for f in range(faces.shape[0]):
        ux, uy, uz, vx, vy, vz = _edges(vertices, faces[f, 0], faces[f, 1], faces[f, 2])
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        if length > 0:
            out[f, 0] = np.float32(nx / length)
            out[f, 1] = np.float32(ny / length)
            out[f, 2] = np.float32(nz / length)
    return out


@njit(cache=True, nogil=True, inline="always")
def _interp(x, xp, fp, k):
    """``np.interp(x, xp, fp[:, k])`` for one x (xp increasing, at least 2 samples), as numpy computes it."""
    n = xp.shape[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0, k]
    if x >= xp[n - 1]:
        return fp[n - 1, k]
    j = np.searchsorted(xp, x, side="right") - 1  # xp[j] <= x < xp[j + 1]
    if xp[j] == x:
        return fp[j, k]
    slope = (fp[j + 1, k] - fp[j, k]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j, k]
    if r != r:  # numpy's retry from the other end
        r = slope * (x - xp[j + 1]) + fp[j + 1, k]
        if r != r and fp[j, k] == fp[j + 1, k]:
            r = fp[j, k]
    return r


@njit(cache=True, nogil=True, error_model="numpy")
def actor_columns(sample_times, sample_positions, times, poses, column_azimuths, radius, halfwidth, max_range):
    """(n,) bool: the firing columns whose rays can reach an actor's bounding sphere (``SceneRaycaster._actor_columns``).

    sample_times (S,), sample_positions (S, 3): the actor trajectory's samples (its body origin, world frame,
    interpolated as ``np.interp``); times (n,), poses (n, 4, 4): each column's firing time and ``T_world_sensor``;
    column_azimuths (n,) rad. The numpy code's operations in its order: the centre in the sensor frame as
    ``np.einsum`` sums it (from 0, index order), ``np.linalg.norm``'s squares left to right, libm's ``hypot``,
    ``asin`` and ``atan2`` (as :mod:`voxbench.exact`), numpy's float ``mod``.
    """
    n = times.shape[0]
    keep = np.zeros(n, np.bool_)
    c3 = np.empty(3)
    q = np.empty(3)
    two_pi = 2 * np.pi
    for c in range(n):
        for k in range(3):
            p = (
                sample_positions[0, k]
                if sample_times.shape[0] == 1
                else _interp(times[c], sample_times, sample_positions, k)
            )
            c3[k] = p - poses[c, k, 3]
        for i in range(3):
            acc = 0.0
            for j in range(3):
                acc = acc + poses[c, j, i] * c3[j]
            q[i] = acc
        horiz = math.hypot(q[0], q[1])
        reach = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) - radius <= max_range
        ratio = radius / horiz
        if ratio == ratio:  # np.clip keeps NaN
            ratio = min(max(ratio, 0.0), 1.0)
        half = math.asin(ratio) + halfwidth
        a = np.pi - (math.atan2(q[1], q[0]) - column_azimuths[c])
        m = np.fmod(a, two_pi)  # numpy's float mod: fmod (exact), moved into [0, 2 pi)
        if m != 0.0:
            if m < 0.0:
                m += two_pi
        else:
            m = 0.0
        keep[c] = reach and (horiz <= radius or abs(np.pi - m) <= half)
    return keep


@njit(cache=True, nogil=True)
def sensor_in_body(body, sensor):
    """(K, 4, 4) float64 ``T_body_sensor = exact.matmul(exact.rigid_inverse(body), sensor)`` of (K, 4, 4) poses,
    with those functions' products and sums in their order (``-(R^T t)`` summed left to right, then each entry
    of the product over the four terms left to right)."""
    out = np.empty(body.shape)
    inv = np.zeros((4, 4))
    inv[3, 3] = 1.0
    for k in range(body.shape[0]):
        for i in range(3):
            for j in range(3):
                inv[i, j] = body[k, j, i]
        for i in range(3):
            s = inv[i, 0] * body[k, 0, 3]
            s = s + inv[i, 1] * body[k, 1, 3]
            s = s + inv[i, 2] * body[k, 2, 3]
            inv[i, 3] = -s
        for i in range(4):
            for j in range(4):
                s = inv[i, 0] * sensor[k, 0, j]
                s = s + inv[i, 1] * sensor[k, 1, j]
                s = s + inv[i, 2] * sensor[k, 2, j]
                s = s + inv[i, 3] * sensor[k, 3, j]
                out[k, i, j] = s
    return out


@njit(cache=True, nogil=True)
def mean_displacement(points, poses, which, target):
    """(3,) float64 mean over p of ``target @ inv(poses[which[p]]) @ points[p] - points[p]`` for rigid poses.

    points: (P, 3) float64, P >= 1; poses: (U, 4, 4) float64; which: (P,) int64 into poses; target: (4, 4).
    As the numpy code of ``tasks.body_truth``: ``np.einsum("pji,pj->pi", R, p - t)`` (summed from 0 in index
    order), then :func:`voxbench.exact.transform` by ``target`` (left to right, translation last), the
    differences added row after row (``mean(axis=0)``) and divided by P.
    """
    s = np.zeros(3)
    d = np.empty(3)
    local = np.empty(3)
    for p in range(points.shape[0]):
        u = which[p]
        for j in range(3):
            d[j] = points[p, j] - poses[u, j, 3]
        for i in range(3):
            acc = 0.0
            for j in range(3):
                acc = acc + poses[u, j, i] * d[j]
            local[i] = acc
        for i in range(3):
            at = local[0] * target[i, 0] + local[1] * target[i, 1] + local[2] * target[i, 2]
            s[i] += (at + target[i, 3]) - points[p, i]
    return s / points.shape[0]
