"""voxbench.kernels against the numpy code they replaced (kept here as the reference), bit for bit.

The references below are the numpy implementations of ``SphericalGrid._spikes`` / ``fit`` / ``_assign``, of
``voxel_statistics`` and of the finite check as they were before the kernels: every kernel
must give the same arrays, dtype, shape and bytes (NaN bit patterns included), on random inputs and on the edge
cases (empty, one point, all points in one voxel, points in no voxel, non-finite points).
"""

import numpy as np
import pytest

from voxbench import kernels
from voxbench.kernels import keyed
from voxbench.voxels import SphericalGrid, voxel_statistics

# --------------------------------------------------------------------------------------
# numpy references (the code the kernels replaced)
# --------------------------------------------------------------------------------------


def ref_spikes(grid, coords):
    lo, hi = grid.elevation_span_rad
    r, az, el = coords[:, 0], coords[:, 1], coords[:, 2]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(coords).all(axis=1) & (r >= grid.min_range_m) & (el >= lo) & (el <= hi)
        a = np.floor((az + np.pi) * (grid.n_azimuth / (2 * np.pi)))
        e = np.floor((el - lo) * (grid.n_elevation / (hi - lo)))
    a = np.clip(np.where(valid, a, 0), 0, grid.n_azimuth - 1).astype(np.int64)
    e = np.clip(np.where(valid, e, 0), 0, grid.n_elevation - 1).astype(np.int64)
    return a * grid.n_elevation + e, valid


def ref_fit(grid, points):
    """(voxel_of, spikes, r_lo, r_hi) of the numpy SphericalGrid.fit (finite points)."""
    coords = grid.to_grid_coords(points)
    spike, valid = ref_spikes(grid, coords)
    voxel_of = np.full(points.shape[0], -1, dtype=np.int64)
    idx = np.flatnonzero(valid)
    n = idx.size
    empty = (voxel_of, np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
    if n == 0:
        return empty
    order = np.lexsort((coords[idx, 0], spike[idx]))
    pts = idx[order]
    sp = spike[pts]
    rs = coords[pts, 0]
    start = np.empty(n, dtype=bool)
    start[0] = True
    start[1:] = (sp[1:] != sp[:-1]) | (np.diff(rs) > grid.gap_m)
    cluster = np.cumsum(start) - 1
    starts = np.flatnonzero(start)
    ends = np.append(starts[1:], n)
    counts = ends - starts
    c_spike = sp[starts]
    c_rmin = rs[starts]
    c_rmax = rs[ends - 1]
    eligible = np.flatnonzero(counts >= grid.min_points)
    if eligible.size == 0:
        return empty
    e_spike = c_spike[eligible]
    first = np.ones(eligible.size, dtype=bool)
    first[1:] = e_spike[1:] != e_spike[:-1]
    keep = eligible[first]
    n_clusters = starts.size
    pad_lo = np.full(keep.size, float(grid.pad_m))
    has_prev = keep > 0
    prev = np.where(has_prev, keep - 1, 0)
    has_prev &= c_spike[prev] == c_spike[keep]
    pad_lo[has_prev] = np.minimum(pad_lo[has_prev], 0.5 * (c_rmin[keep] - c_rmax[prev])[has_prev])
    pad_hi = np.full(keep.size, float(grid.pad_m))
    nxt = np.minimum(keep + 1, n_clusters - 1)
    has_next = (keep + 1 < n_clusters) & (c_spike[nxt] == c_spike[keep])
    pad_hi[has_next] = np.minimum(pad_hi[has_next], 0.5 * (c_rmin[nxt] - c_rmax[keep])[has_next])
    r_lo = np.maximum(c_rmin[keep] - pad_lo, grid.min_range_m)
    r_hi = c_rmax[keep] + pad_hi
    cluster_to_voxel = np.full(n_clusters, -1, dtype=np.int64)
    cluster_to_voxel[keep] = np.arange(keep.size, dtype=np.int64)
    voxel_of[pts] = cluster_to_voxel[cluster]
    return voxel_of, c_spike[keep], r_lo, r_hi


def ref_assign(grid, vox, points):
    coords = grid.to_grid_coords(points)
    spike, valid = ref_spikes(grid, coords)
    lookup = np.full(grid.n_spikes, -1, dtype=np.int64)
    lookup[vox.cell] = np.arange(vox.n_voxels, dtype=np.int64)
    v = np.where(valid, lookup[spike], -1)
    out = np.full(points.shape[0], -1, dtype=np.int64)
    has = v >= 0
    if vox.n_voxels:
        vv = np.where(has, v, 0)
        r = coords[:, 0]
        has &= (r >= vox.bounds_lo[vv, 0]) & (r <= vox.bounds_hi[vv, 0])
    out[has] = v[has]
    return out


def ref_first_nonfinite(points, rows=None):
    bad = ~np.isfinite(points).all(axis=1)
    if rows is not None:
        bad &= rows
    return (int(np.flatnonzero(bad)[0]) if bad.any() else -1), int(bad.sum())


def ref_statistics(points, voxel_of, n_voxels):
    """(count, mean, cov) of the numpy voxel_statistics (valid arguments)."""
    sel = voxel_of >= 0
    v = voxel_of[sel].astype(np.intp)
    p = points[sel]
    count = np.bincount(v, minlength=n_voxels).astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        sums = np.stack([np.bincount(v, weights=p[:, k], minlength=n_voxels) for k in range(3)], axis=1)
        mean = sums / count[:, None]
        d = p - mean[v]
        cov = np.empty((n_voxels, 3, 3))
        denom = (count - 1).astype(np.float64)
        denom[count < 2] = np.nan
        for a in range(3):
            for b in range(a, 3):
                c = np.bincount(v, weights=d[:, a] * d[:, b], minlength=n_voxels) / denom
                cov[:, a, b] = c
                cov[:, b, a] = c
    return count, mean, cov


def assert_same(a, b):
    """Same dtype, shape and bytes (so NaN bit patterns and signed zeros too)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, (a.dtype, a.shape, b.dtype, b.shape)
    assert np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()


# --------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------

GRID = SphericalGrid(fid=12, elevation_span_rad=(-0.4, 0.1), min_range_m=1.0, gap_m=0.5, pad_m=0.5, min_points=5)


def scan(rng, n, clumps=8, spread=0.3):
    """Points in a few clumps (dense spikes with range gaps) plus scattered ones, some below min_range / off span."""
    centres = rng.normal(size=(clumps, 3)) * [10, 10, 1]
    pts = centres[rng.integers(0, clumps, n)] + rng.normal(size=(n, 3)) * spread
    k = n // 5
    pts[:k] = rng.uniform(-15, 15, size=(k, 3))
    return pts


def quantised(rng, n):
    """Points on a coarse lattice: many exactly equal ranges (lexsort ties) and points on bin edges."""
    return rng.integers(-6, 7, size=(n, 3)).astype(np.float64) * 0.5


GRIDS = [
    GRID,
    SphericalGrid(fid=50, elevation_span_rad=(np.deg2rad(-25.0), np.deg2rad(3.0)), min_range_m=3.0, min_points=50),
    SphericalGrid(fid=3, elevation_span_rad=(-np.pi / 2, np.pi / 2), gap_m=0.0, pad_m=0.0, min_points=1),
    SphericalGrid(fid=30, elevation_span_rad=(-0.5, 0.5), min_range_m=0.0, gap_m=2.0, pad_m=3.0, min_points=2),
]


# --------------------------------------------------------------------------------------
# spike index and sort
# --------------------------------------------------------------------------------------


def test_spike_index_matches_numpy_on_edges_and_non_finite_coordinates():
    rng = np.random.default_rng(1)
    lo, hi = GRID.elevation_span_rad
    coords = np.column_stack([rng.uniform(0, 20, 4000), rng.uniform(-np.pi, np.pi, 4000), rng.uniform(-1, 1, 4000)])
    edges = np.array(
        [
            [5.0, -np.pi, lo],
            [5.0, np.nextafter(np.pi, 0), hi],
            [GRID.min_range_m, 0.0, 0.0],
            [np.nextafter(GRID.min_range_m, 0), 0.0, 0.0],
            [5.0, 0.0, np.nextafter(lo, -1)],
            [5.0, 0.0, np.nextafter(hi, 1)],
            [np.nan, 0.0, 0.0],
            [5.0, np.nan, 0.0],
            [5.0, 0.0, np.inf],
            [np.inf, 0.0, 0.0],
            [5.0, np.pi, 0.0],  # outside to_grid_coords' range, clipped into the last bin as before
        ]
    )
    coords = np.concatenate([coords, edges, np.zeros((0, 3))])
    for grid in GRIDS:
        spike, valid = ref_spikes(grid, coords)
        got = kernels.spike_index(coords, *grid._spike_args())
        assert_same(got, np.where(valid, spike, -1))
        s, v = grid._spikes(coords)
        assert_same(s, spike)
        assert_same(v, valid)


@pytest.mark.parametrize("n", [0, 1, 2, 17, 5000])
def test_spike_sort_is_the_lexsort_permutation(n):
    rng = np.random.default_rng(n)
    for n_spikes in (1, 7, 800):
        spike = rng.integers(-1, n_spikes, n)
        r = rng.integers(0, 40, n) * 0.25  # many ties: broken by row, as the lexsort does
        idx = np.flatnonzero(spike >= 0)
        assert_same(kernels.spike_sort(spike, r, n_spikes), idx[np.lexsort((r[idx], spike[idx]))])
        r = rng.uniform(0, 100, n)
        assert_same(kernels.spike_sort(spike, r, n_spikes), idx[np.lexsort((r[idx], spike[idx]))])


def test_spike_sort_of_one_big_spike_with_sorted_reversed_and_equal_ranges():
    n = 1000
    for r in (np.arange(n, dtype=float), np.arange(n, 0, -1, dtype=float), np.full(n, 3.0)):
        spike = np.zeros(n, dtype=np.int64)
        assert_same(kernels.spike_sort(spike, r, 1), np.lexsort((r, spike)))
    assert_same(kernels.spike_sort(np.full(5, -1), np.ones(5), 3), np.zeros(0, dtype=np.int64))


# --------------------------------------------------------------------------------------
# fit and assign
# --------------------------------------------------------------------------------------


def assert_fit_matches(grid, points):
    vox = grid.fit(points)
    voxel_of, spikes, r_lo, r_hi = ref_fit(grid, points)
    assert_same(vox.voxel_of, voxel_of)
    assert_same(vox.cell, spikes)
    ref = grid._voxelization(voxel_of, spikes, r_lo, r_hi)
    for name in ("bounds_lo", "bounds_hi", "centers"):
        assert_same(getattr(vox, name), getattr(ref, name))
    return vox


@pytest.mark.parametrize("seed", range(6))
def test_fit_matches_numpy_on_random_scans(seed):
    rng = np.random.default_rng(seed)
    for grid in GRIDS:
        assert_fit_matches(grid, scan(rng, int(rng.integers(50, 6000))))
        assert_fit_matches(grid, quantised(rng, 3000))


def test_fit_edge_cases_match_numpy():
    rng = np.random.default_rng(7)
    for grid in GRIDS:
        assert_fit_matches(grid, np.zeros((0, 3)))  # empty
        assert_fit_matches(grid, np.array([[5.0, 0.1, -0.1]]))  # one point
        assert_fit_matches(grid, np.array([[5.0, 0.1, -0.1]] * 60))  # all in one voxel, equal ranges
        assert_fit_matches(grid, np.array([[5.0, 0.1, -0.1]]) + rng.normal(size=(60, 3)) * 0.01)
        assert_fit_matches(grid, np.array([[0.5, 0.0, 0.0]] * 60))  # all below min_range (or all in one)
        assert_fit_matches(grid, np.array([[0.0, 0.0, 0.0]] * 3))  # at the origin (range 0)
        assert_fit_matches(grid, np.array([[1.0, 0.0, 50.0]] * 60))  # above every span but the full one
        assert_fit_matches(grid, np.ascontiguousarray(scan(rng, 2000)[::2]))
        assert_fit_matches(grid, scan(rng, 4000)[::2])  # a strided view
        assert_fit_matches(grid, scan(rng, 2000).astype(np.float32))


def test_fit_pads_by_at_most_half_the_gap_to_the_neighbouring_clusters_as_numpy():
    # one spike (straight ahead, level): a small near cluster, a big one 0.7 m on, a small far one 0.8 m beyond
    r = np.concatenate([[4.0, 4.1], np.linspace(4.8, 5.2, 10), [6.0, 6.05, 6.1]])
    pts = r[:, None] * [np.cos(0.05), 0.0, -np.sin(0.05)]  # ranges r
    grid = SphericalGrid(fid=12, elevation_span_rad=(-0.4, 0.1), min_range_m=1.0, gap_m=0.5, pad_m=0.5, min_points=5)
    vox = assert_fit_matches(grid, pts)
    assert vox.n_voxels == 1 and (vox.voxel_of >= 0).sum() == 10
    lo, hi = vox.bounds_lo[0, 0], vox.bounds_hi[0, 0]
    assert lo == pytest.approx(4.8 - 0.35) and hi == pytest.approx(5.2 + 0.4)
    assert_fit_matches(grid, pts[::-1].copy())  # the same voxels whatever the row order
    assert_fit_matches(grid, np.concatenate([pts, pts]))  # equal ranges


def test_fit_refuses_a_non_finite_keyframe_naming_the_first_row():
    pts = scan(np.random.default_rng(3), 100)
    pts[[7, 40], [1, 2]] = [np.nan, np.inf]
    with pytest.raises(ValueError, match=r"points: row 7 \(\[.*nan.*\]\) is not finite \(2 such rows\)"):
        GRID.fit(pts)


@pytest.mark.parametrize("seed", range(4))
def test_assign_matches_numpy_including_non_finite_points_and_subsets(seed):
    rng = np.random.default_rng(100 + seed)
    for grid in GRIDS:
        vox = grid.fit(scan(rng, 4000))
        other = scan(rng, 3000) + rng.normal(size=3) * 0.3
        other[rng.integers(0, 3000, 40), rng.integers(0, 3, 40)] = rng.choice([np.nan, np.inf, -np.inf], 40)
        other = np.concatenate([other, quantised(rng, 500), np.zeros((1, 3))])
        assert_same(vox.assign(other), ref_assign(grid, vox, other))
        assert_same(vox.assign(other[::3]), ref_assign(grid, vox, np.ascontiguousarray(other[::3])))
        assert_same(vox.assign(np.zeros((0, 3))), np.zeros(0, dtype=np.int64))
        keep = rng.permutation(vox.n_voxels)[: vox.n_voxels // 2]
        sub = vox.subset(keep)
        assert_same(sub.assign(other), ref_assign(grid, sub, other))
        empty = grid.fit(np.zeros((0, 3)))
        assert_same(empty.assign(other), np.full(len(other), -1, dtype=np.int64))


def test_assign_on_the_keyframe_returns_voxel_of():
    rng = np.random.default_rng(5)
    for grid in GRIDS:
        pts = scan(rng, 5000)
        vox = grid.fit(pts)
        assert_same(vox.assign(pts), vox.voxel_of)


# --------------------------------------------------------------------------------------
# voxel statistics and the finite check
# --------------------------------------------------------------------------------------


def assert_stats_match(points, voxel_of, n_voxels):
    s = voxel_statistics(points, voxel_of, n_voxels)
    count, mean, cov = ref_statistics(np.asarray(points, dtype=np.float64), np.asarray(voxel_of), n_voxels)
    assert_same(s.count, count)
    assert_same(s.mean, mean)
    assert_same(s.cov, cov)


@pytest.mark.parametrize("seed", range(5))
def test_voxel_statistics_match_numpy_bit_for_bit(seed):
    rng = np.random.default_rng(200 + seed)
    for n, V in ((10_000, 300), (3000, 5), (500, 2000)):  # dense, few voxels, mostly empty or one-point voxels
        pts = rng.normal(size=(n, 3)) * 50 + 1000.0  # far from the origin: the two passes matter
        voxel_of = rng.integers(-1, V, n)
        assert_stats_match(pts, voxel_of, V)
        assert_stats_match(pts, voxel_of.astype(np.int32), V)
        assert_stats_match(pts.astype(np.float32), voxel_of, V)
        assert_stats_match(pts[::-1], voxel_of, V + 3)  # a strided view; trailing empty voxels


def test_voxel_statistics_edge_cases_match_numpy():
    rng = np.random.default_rng(9)
    pts = rng.normal(size=(50, 3))
    assert_stats_match(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), 0)  # nothing
    assert_stats_match(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), 4)  # empty voxels: NaN mean and cov
    assert_stats_match(pts[:1], np.zeros(1, dtype=np.int64), 1)  # one point: a mean, NaN cov
    assert_stats_match(pts, np.zeros(50, dtype=np.int64), 1)  # all in one voxel
    assert_stats_match(np.ones((50, 3)), np.zeros(50, dtype=np.int64), 1)  # all equal: cov exactly 0
    assert_stats_match(pts, np.full(50, -1), 3)  # no point in a voxel
    assert_stats_match(pts, np.full(50, -1), 0)
    bad = pts.copy()
    bad[::7] = np.nan  # non-finite points in no voxel are allowed
    voxel_of = np.where(np.isfinite(bad).all(axis=1), rng.integers(0, 4, 50), -1)
    assert_stats_match(bad, voxel_of, 4)
    assert_stats_match(pts, np.where(rng.random(50) < 0.5, -5, 1).astype(np.int8), 2)  # any negative: no voxel


def test_voxel_statistics_errors_as_before():
    pts = np.random.default_rng(2).normal(size=(20, 3))
    pts[[3, 11]] = np.inf
    voxel_of = np.zeros(20, dtype=np.int64)
    voxel_of[3] = -1
    with pytest.raises(ValueError, match=r"points: row 11 \(.*\) is not finite \(1 such rows\)"):
        voxel_statistics(pts, voxel_of, 1)
    # the finite check comes first, then the dtype, then the bounds (the order of the numpy code)
    with pytest.raises(ValueError, match=r"points: row 11 .* is not finite"):
        voxel_statistics(pts, voxel_of.astype(float), 1)
    ok = np.zeros((20, 3))
    with pytest.raises(ValueError, match="expected an integer array, got dtype float64"):
        voxel_statistics(ok, voxel_of.astype(float), 1)
    with pytest.raises(ValueError, match="expected an integer array, got dtype bool"):
        voxel_statistics(ok, voxel_of >= 0, 1)
    with pytest.raises(ValueError, match="index 0 out of range for n_voxels=0"):
        voxel_statistics(ok, voxel_of, 0)
    with pytest.raises(ValueError, match="n_voxels: must be >= 0"):
        voxel_statistics(ok, voxel_of, -1)
    with pytest.raises(ValueError, match=r"expected shape \(20,\)"):
        voxel_statistics(ok, voxel_of[:5], 1)


def test_first_nonfinite_row_matches_numpy():
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(1000, 3))
    pts[rng.integers(0, 1000, 30), rng.integers(0, 3, 30)] = rng.choice([np.nan, np.inf, -np.inf], 30)
    voxel_of = rng.integers(-1, 3, 1000)
    none = np.zeros(0, dtype=np.int64)
    assert kernels.first_nonfinite_row(pts, none, True) == ref_first_nonfinite(pts)
    assert kernels.first_nonfinite_row(pts, voxel_of, False) == ref_first_nonfinite(pts, voxel_of >= 0)
    assert kernels.first_nonfinite_row(np.zeros((0, 3)), none, True) == (-1, 0)
    assert kernels.first_nonfinite_row(pts[:1] * 0, none, True) == (-1, 0)


def ref_keyed_sample(members, starts, counts, items, n, key):
    """keyed_sample as first written: every group's draws fully sorted (np.argsort, stable)."""
    out = np.empty((len(starts), n), np.int64)
    for v, (s, c, item) in enumerate(zip(starts, counts, items)):
        u = np.array([kernels.keyed_uniform(key, item, 2 * k) for k in range(c)])
        order = np.argsort(u, kind="mergesort")
        out[v, : min(n, c)] = members[s + order[: min(n, c)]]
        for k in range(c, n):
            j = int(kernels.keyed_uniform(key, item, 2 * k + 1) * c)
            out[v, k] = members[s + order[min(j, c - 1)]]
    return out


@pytest.mark.parametrize("seed", range(4))
def test_keyed_sample_selects_as_the_full_sort(seed):
    rng = np.random.default_rng(seed)
    counts = np.array([1, 7, 99, 100, 101, 399, 400, 401, 5000], np.int64)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64)
    members = rng.permutation(int(counts.sum())).astype(np.int64)
    items = rng.integers(0, 2**40, len(counts)).astype(np.uint64)
    key = int(rng.integers(0, 2**63))
    got = kernels.keyed_sample(members, starts, counts, items, 100, key)
    np.testing.assert_array_equal(got, ref_keyed_sample(members, starts, counts, items, 100, key))


def test_keyed_order_keeps_ties_in_index_order():
    u = np.repeat(np.linspace(0.0, 1.0, 50), 20)[np.random.default_rng(0).permutation(1000)]
    for n in (1, 20, 21, 100):
        np.testing.assert_array_equal(keyed._keyed_order(u, n), np.argsort(u, kind="mergesort")[:n])


@pytest.mark.parametrize("n", [1, 2, 3, 17, 5000, 20000])
def test_column_means_and_bounds_are_numpys(n):
    rng = np.random.default_rng(n)
    points = rng.standard_normal((n, 3)) * 10.0 ** rng.uniform(-3, 3, (n, 1))
    assert_same(kernels.column_means(points), points.mean(axis=0))
    lo, hi = kernels.column_bounds(points)
    assert_same(lo, points.min(axis=0))
    assert_same(hi, points.max(axis=0))
    points[n // 2, 1] = np.nan
    lo, hi = kernels.column_bounds(points)
    assert_same(lo, points.min(axis=0))
    assert_same(hi, points.max(axis=0))


def test_face_normals_are_numpys():
    rng = np.random.default_rng(3)
    vertices = rng.standard_normal((3000, 3)) * 10.0 ** rng.uniform(-2, 2, (3000, 1))
    faces = rng.integers(0, 3000, (5000, 3))
    faces[:10, 1] = faces[:10, 0]  # degenerate: zero normal
    vertices[5] = np.nan
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    ref = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0).astype(np.float32)
    assert_same(kernels.face_normals(vertices, faces), ref)


def ref_actor_columns(sample_times, sample_positions, times, poses, column_azimuths, rad, halfwidth, max_range):
    """SceneRaycaster._actor_columns as numpy code (before kernels.actor_columns)."""
    from voxbench import exact

    if len(sample_times) == 1:
        pos = np.broadcast_to(sample_positions[0], (len(times), 3))
    else:
        pos = np.stack([np.interp(times, sample_times, sample_positions[:, k]) for k in range(3)], axis=1)
    q = np.einsum("nji,nj->ni", poses[:, :3, :3], pos - poses[:, :3, 3])
    horiz = exact.hypot(q[:, 0], q[:, 1])
    reach = np.linalg.norm(q, axis=1) - rad <= max_range
    with np.errstate(divide="ignore", invalid="ignore"):
        half = exact.arcsin(np.clip(rad / horiz, 0.0, 1.0)) + halfwidth
    off = np.abs(np.pi - np.mod(np.pi - (exact.arctan2(q[:, 1], q[:, 0]) - column_azimuths), 2 * np.pi))
    return reach & ((horiz <= rad) | (off <= half))


@pytest.mark.parametrize("samples", [1, 2, 7])
def test_actor_columns_is_the_numpy_culling(samples):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(samples)
    n = 4000
    sample_times = np.sort(rng.uniform(-1, 1, samples))
    sample_positions = rng.normal(0, 8, (samples, 3))
    times = np.concatenate([rng.uniform(-1.5, 1.5, n - samples - 1), sample_times, [np.nan]])
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=samples).as_matrix()
    poses[:, :3, 3] = rng.normal(0, 2, (n, 3))
    poses[:50, :3, 3] = sample_positions[0]  # the sensor at the centre: horiz 0
    az = rng.uniform(-np.pi, np.pi, n)
    for rad in (0.0, 0.7, 3.0):
        got = kernels.actor_columns(sample_times, sample_positions, times, poses, az, rad, 0.01, 12.0)
        ref = ref_actor_columns(sample_times, sample_positions, times, poses, az, rad, 0.01, 12.0)
        np.testing.assert_array_equal(got, ref)
        assert 0 < ref.sum() < n


def test_sensor_in_body_is_exact_matmul_of_the_rigid_inverse():
    from scipy.spatial.transform import Rotation

    from voxbench import exact

    rng = np.random.default_rng(0)
    k = 500
    body, sensor = np.tile(np.eye(4), (k, 1, 1)), np.tile(np.eye(4), (k, 1, 1))
    for T in (body, sensor):
        T[:, :3, :3] = Rotation.random(k, random_state=int(rng.integers(100))).as_matrix()
        T[:, :3, 3] = rng.normal(0, 10, (k, 3))
    assert_same(kernels.sensor_in_body(body, sensor), exact.matmul(exact.rigid_inverse(body), sensor))


def test_mean_displacement_is_the_numpy_truth():
    from scipy.spatial.transform import Rotation

    from voxbench import exact

    rng = np.random.default_rng(5)
    poses = np.tile(np.eye(4), (7, 1, 1))
    poses[:, :3, :3] = Rotation.random(7, random_state=1).as_matrix()
    poses[:, :3, 3] = rng.normal(0, 5, (7, 3))
    target = poses[3].copy()
    for n in (1, 3000):
        points = rng.normal(0, 8, (n, 3))
        which = rng.integers(0, 7, n)
        T_hit = poses[which]
        local = np.einsum("pji,pj->pi", T_hit[:, :3, :3], points - T_hit[:, :3, 3])
        ref = (exact.transform(local, target) - points).mean(axis=0)
        assert_same(kernels.mean_displacement(points, poses, which, target), ref)
