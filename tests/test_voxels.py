"""Tests for voxbench.voxels: grids, per-voxel statistics, eigen axes and the compact mask L."""

import numpy as np
import pytest

from voxbench.voxels import (
    CartesianGrid,
    SphericalGrid,
    compact_mask,
    eigen_axes,
    voxel_statistics,
)


def sph(r, az, el):
    """Cartesian points from (range, azimuth, elevation) arrays."""
    r, az, el = np.broadcast_arrays(np.asarray(r, float), np.asarray(az, float), np.asarray(el, float))
    return np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], axis=1)


def rot_z(deg):
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------------ spherical binning

# fid=12: 12 azimuth bins of 30 deg starting at -pi; 4 elevation bins of 0.1 rad over (-0.2, 0.2).
GRID = SphericalGrid(fid=12, elevation_span_rad=(-0.2, 0.2), min_range_m=1.0, gap_m=0.5, pad_m=0.5, min_points=3)
D30 = np.pi / 6


def spike(a_bin, e_bin):
    return a_bin * 4 + e_bin


def test_spherical_grid_sizes_follow_fid():
    assert (GRID.n_azimuth, GRID.n_elevation, GRID.n_spikes) == (12, 4, 48)


def test_to_grid_coords_maps_plus_pi_to_minus_pi():
    c = SphericalGrid.to_grid_coords([[-5.0, 0.0, 0.0], [-5.0, -0.0, 0.0], [0.0, 2.0, 2.0]])
    np.testing.assert_allclose(c[0], [5.0, -np.pi, 0.0])
    np.testing.assert_allclose(c[1], [5.0, -np.pi, 0.0])
    np.testing.assert_allclose(c[2], [np.sqrt(8), np.pi / 2, np.pi / 4])


def test_range_gap_keeps_the_nearest_cluster_only():
    # One spike (azimuth 15 deg -> bin 6, elevation 0.05 -> bin 2): clusters at 5 m and 9 m.
    r = np.array([5.0, 5.1, 5.2, 5.3, 9.0, 9.1, 9.2, 9.3])
    pts = sph(r, np.deg2rad(15.0), 0.05)
    vox = GRID.fit(pts)
    assert vox.n_voxels == 1
    assert vox.kind == "spherical"
    np.testing.assert_array_equal(vox.voxel_of, [0, 0, 0, 0, -1, -1, -1, -1])
    np.testing.assert_array_equal(vox.cell, [spike(6, 2)])
    # Range padded by pad_m (the gap, 3.7 m, is far wider than 2 * pad_m).
    np.testing.assert_allclose(vox.bounds_lo, [[4.5, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(vox.bounds_hi, [[5.8, D30, 0.1]], atol=1e-12)
    np.testing.assert_allclose(vox.centers, sph([5.15], [D30 / 2], [0.05]), atol=1e-12)
    # The 9 m cluster is not in the voxel when assigned either.
    np.testing.assert_array_equal(vox.assign(pts), vox.voxel_of)


def test_padding_stops_at_half_the_gap_to_a_neighbouring_cluster():
    # Spike (bin 6, bin 2): kept cluster 5.0..5.2, then a 2-point cluster at 5.8 (gap 0.6 -> pad 0.3).
    # Spike (bin 7, bin 1): a 2-point cluster at 3.0..3.1 (too small, skipped), kept 4.0..4.3 (gap 0.9 -> pad 0.45).
    a = np.deg2rad(np.r_[[15.0] * 5, [45.0] * 6])
    e = np.r_[[0.05] * 5, [-0.05] * 6]
    r = np.array([5.0, 5.1, 5.2, 5.8, 5.9, 3.0, 3.1, 4.0, 4.1, 4.2, 4.3])
    vox = GRID.fit(sph(r, a, e))
    np.testing.assert_array_equal(vox.cell, [spike(6, 2), spike(7, 1)])
    np.testing.assert_array_equal(vox.voxel_of, [0, 0, 0, -1, -1, -1, -1, 1, 1, 1, 1])
    np.testing.assert_allclose(vox.bounds_lo[:, 0], [4.5, 3.55], atol=1e-12)
    np.testing.assert_allclose(vox.bounds_hi[:, 0], [5.5, 4.8], atol=1e-12)
    np.testing.assert_allclose(vox.bounds_lo[1, 1:], [D30, -0.1], atol=1e-12)
    np.testing.assert_allclose(vox.bounds_hi[1, 1:], [2 * D30, 0.0], atol=1e-12)


def test_min_points_counts_at_least():
    r = np.array([5.0, 5.1, 5.2, 7.0, 7.1])
    a = np.deg2rad([15.0, 15.0, 15.0, 75.0, 75.0])  # 3 points (a voxel) and 2 points (none)
    vox = GRID.fit(sph(r, a, 0.05))
    np.testing.assert_array_equal(vox.voxel_of, [0, 0, 0, -1, -1])
    strict = SphericalGrid(fid=12, elevation_span_rad=(-0.2, 0.2), min_range_m=1.0, min_points=4)
    assert strict.fit(sph(r, a, 0.05)).n_voxels == 0


def test_points_nearer_than_min_range_are_ignored():
    # 0.8 and 0.9 m are below min_range (1 m); without it they would join 1.2..1.4 (gaps 0.3 < 0.5).
    r = np.array([0.8, 0.9, 1.2, 1.3, 1.4])
    vox = GRID.fit(sph(r, np.deg2rad(15.0), 0.05))
    np.testing.assert_array_equal(vox.voxel_of, [-1, -1, 0, 0, 0])
    np.testing.assert_allclose(vox.bounds_lo[0, 0], 1.0)  # padding clamped at min_range_m
    np.testing.assert_allclose(vox.bounds_hi[0, 0], 1.9)
    np.testing.assert_array_equal(vox.assign(sph([0.95, 1.05], np.deg2rad(15.0), 0.05)), [-1, 0])
    no_min = SphericalGrid(fid=12, elevation_span_rad=(-0.2, 0.2), min_range_m=0.0, min_points=3)
    np.testing.assert_array_equal(no_min.fit(sph(r, np.deg2rad(15.0), 0.05)).voxel_of, [0] * 5)


def test_azimuth_wraps_at_plus_minus_pi():
    eps = 0.01
    r = np.full(9, 5.0) + np.arange(9) * 0.01
    az = np.r_[[np.pi - eps] * 3, [-np.pi + eps] * 3, [np.pi] * 3]
    pts = sph(r, az, 0.05)
    pts[6:, 1] = 0.0  # exactly behind: atan2(0, -x) = +pi, which maps to -pi (bin 0)
    vox = GRID.fit(pts)
    np.testing.assert_array_equal(vox.cell, [spike(0, 2), spike(11, 2)])
    np.testing.assert_array_equal(vox.voxel_of, [1, 1, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(vox.bounds_lo[:, 1], [-np.pi, np.pi - D30], atol=1e-12)
    np.testing.assert_allclose(vox.bounds_hi[:, 1], [-np.pi + D30, np.pi], atol=1e-12)


def test_points_outside_the_elevation_span_are_in_no_voxel():
    pts = sph([5.0, 5.1, 5.2, 5.0, 5.1, 5.2], np.deg2rad(15.0), [0.25] * 3 + [-0.195] * 3)
    vox = GRID.fit(pts)
    np.testing.assert_array_equal(vox.voxel_of, [-1, -1, -1, 0, 0, 0])
    np.testing.assert_array_equal(vox.cell, [spike(6, 0)])


def test_spherical_assign_of_shifted_points_uses_the_range_bounds():
    pts = sph([5.0, 5.1, 5.2, 5.3], np.deg2rad(15.0), 0.05)  # voxel range [4.5, 5.8]
    vox = GRID.fit(pts)
    new = sph([5.4, 5.7, 5.9, 4.4, 4.6, 5.0, 5.0], np.deg2rad([15, 15, 15, 15, 15, 35, 15]), [0.05] * 6 + [0.15])
    np.testing.assert_array_equal(vox.assign(new), [0, 0, -1, -1, 0, -1, -1])


def test_spherical_fit_on_a_random_scan_is_consistent():
    rng = np.random.default_rng(3)
    n = 20000
    r = np.where(rng.random(n) < 0.5, rng.uniform(2, 8, n), rng.uniform(12, 30, n))
    pts = sph(r, rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.25, 0.25, n))
    grid = SphericalGrid(fid=30, elevation_span_rad=(-0.2, 0.2), min_range_m=3.0, min_points=10)
    vox = grid.fit(pts)
    assert vox.n_voxels > 0
    inside = vox.voxel_of >= 0
    assert vox.contains_points(pts[inside], vox.voxel_of[inside]).all()
    np.testing.assert_array_equal(vox.assign(pts), vox.voxel_of)
    counts = np.bincount(vox.voxel_of[inside], minlength=vox.n_voxels)
    assert counts.min() >= 10
    assert len(np.unique(vox.cell)) == vox.n_voxels  # one voxel per spike
    assert (vox.bounds_hi[:, 0] - vox.bounds_lo[:, 0]).min() > 0


def test_spherical_grid_rejects_bad_parameters():
    with pytest.raises(ValueError, match="fid"):
        SphericalGrid(fid=2, elevation_span_rad=(-0.2, 0.2))
    with pytest.raises(ValueError, match="elevation_span_rad"):
        SphericalGrid(fid=12, elevation_span_rad=(0.2, -0.2))
    with pytest.raises(ValueError, match="gap_m"):
        SphericalGrid(fid=12, elevation_span_rad=(-0.2, 0.2), gap_m=-1.0)
    with pytest.raises(ValueError, match="points"):
        GRID.fit(np.zeros((4, 2)))


# ------------------------------------------------------------------ cartesian grid


def test_cartesian_fit_keeps_cells_with_at_least_min_points_and_assigns_shifted_points():
    grid = CartesianGrid(1.0, min_points=3)
    pts = np.array(
        [
            [0.2, 0.5, 0.5],
            [0.5, 0.5, 0.5],
            [0.8, 0.5, 0.5],  # cell (0,0,0): voxel 0
            [1.2, 0.5, 0.5],
            [1.5, 0.5, 0.5],
            [1.8, 0.5, 0.5],
            [1.9, 0.5, 0.5],  # cell (1,0,0): voxel 1
            [-0.2, 0.5, 0.5],
            [-0.6, 0.5, 0.5],
        ]  # cell (-1,0,0): 2 points, no voxel
    )
    vox = grid.fit(pts)
    assert vox.kind == "cartesian" and vox.n_voxels == 2
    np.testing.assert_array_equal(vox.voxel_of, [0, 0, 0, 1, 1, 1, 1, -1, -1])
    np.testing.assert_allclose(vox.bounds_lo, [[0, 0, 0], [1, 0, 0]])
    np.testing.assert_allclose(vox.bounds_hi, [[1, 1, 1], [2, 1, 1]])
    np.testing.assert_allclose(vox.centers, [[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
    shifted = pts + [0.3, 0.0, 0.0]
    np.testing.assert_array_equal(vox.assign(shifted), [0, 0, 1, 1, 1, -1, -1, 0, -1])
    np.testing.assert_array_equal(vox.assign([[0.5, 0.5, 1.0], [np.nan, 0, 0]]), [-1, -1])


def test_cartesian_cells_with_negative_indices():
    grid = CartesianGrid(0.5, min_points=1)
    vox = grid.fit([[-0.1, -0.7, 0.2]])
    np.testing.assert_allclose(vox.bounds_lo, [[-0.5, -1.0, 0.0]])
    np.testing.assert_allclose(vox.bounds_hi, [[0.0, -0.5, 0.5]])
    np.testing.assert_array_equal(vox.assign([[-0.4, -0.9, 0.1], [0.1, -0.9, 0.1]]), [0, -1])


def test_cartesian_grid_rejects_bad_input():
    with pytest.raises(ValueError, match="edge_m"):
        CartesianGrid(0.0)
    with pytest.raises(ValueError, match="points"):
        CartesianGrid(1.0).fit([[np.inf, 0.0, 0.0]])


# ------------------------------------------------------------------ statistics


def test_voxel_statistics_match_numpy_per_voxel():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-2, 2, size=(3000, 3)).astype(np.float32) + np.float32(100.0)
    vox = CartesianGrid(1.0, min_points=30).fit(pts)
    st = voxel_statistics(pts, vox.voxel_of, vox.n_voxels)
    assert st.mean.dtype == np.float64 and st.cov.dtype == np.float64
    assert st.count.dtype == np.int64
    assert vox.n_voxels > 10
    for v in range(vox.n_voxels):
        p = pts[vox.voxel_of == v].astype(np.float64)
        assert st.count[v] == len(p)
        np.testing.assert_allclose(st.mean[v], p.mean(axis=0), rtol=0, atol=1e-10)
        np.testing.assert_allclose(st.cov[v], np.cov(p.T), rtol=0, atol=1e-10)
    assert st.count.sum() == (vox.voxel_of >= 0).sum()


def test_voxel_statistics_of_tiny_voxels_are_nan():
    pts = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    st = voxel_statistics(pts, np.array([0, 2, 2]), 3)
    np.testing.assert_array_equal(st.count, [1, 0, 2])
    np.testing.assert_allclose(st.mean[0], [1, 2, 3])
    assert np.isnan(st.mean[1]).all()
    assert np.isnan(st.cov[0]).all() and np.isnan(st.cov[1]).all()
    np.testing.assert_allclose(st.cov[2], np.diag([2.0, 0.0, 0.0]))  # ddof=1: (1 + 1) / 1
    with pytest.raises(ValueError, match="voxel_of"):
        voxel_statistics(pts, np.array([0, 3, 2]), 3)


# ------------------------------------------------------------------ eigen axes


def test_eigen_axes_known_answer_and_sign_convention():
    w, U = eigen_axes(np.diag([3.0, 1.0, 2.0]))
    np.testing.assert_allclose(w, [1, 2, 3])
    np.testing.assert_allclose(U, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12)
    # A rotation whose columns have negative dominant components: the convention flips them.
    R = rot_z(30.0) @ np.diag([-1.0, -1.0, 1.0])
    cov = R @ np.diag([0.01, 0.04, 0.09]) @ R.T
    w, U = eigen_axes(cov[None])
    np.testing.assert_allclose(w[0], [0.01, 0.04, 0.09], atol=1e-12)
    np.testing.assert_allclose(U[0], rot_z(30.0), atol=1e-12)


def test_eigen_axes_are_deterministic_and_batch_independent():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(200, 3, 3))
    cov = A @ np.swapaxes(A, 1, 2)
    w, U = eigen_axes(cov)
    assert (np.diff(w, axis=1) >= 0).all()
    np.testing.assert_allclose(U @ (w[:, :, None] * np.swapaxes(U, 1, 2)), cov, atol=1e-10)
    np.testing.assert_allclose(np.swapaxes(U, 1, 2) @ U, np.broadcast_to(np.eye(3), U.shape), atol=1e-12)
    dominant = np.take_along_axis(U, np.argmax(np.abs(U), axis=1)[:, None, :], axis=1)
    assert (dominant > 0).all()
    perm = rng.permutation(200)
    w2, U2 = eigen_axes(cov[perm])
    np.testing.assert_allclose(U2, U[perm], atol=1e-12)
    np.testing.assert_allclose(w2, w[perm], atol=1e-12)
    w3, U3 = eigen_axes(np.where(np.arange(200)[:, None, None] == 5, np.nan, cov))
    assert np.isnan(U3[5]).all() and np.isnan(w3[5]).all()
    np.testing.assert_array_equal(U3[6], U[6])


# ------------------------------------------------------------------ compact mask L


def _stats_axes(pts, vox):
    st = voxel_statistics(pts, vox.voxel_of, vox.n_voxels)
    w, U = eigen_axes(st.cov)
    return st, w, U, compact_mask(vox, st.mean, w, U)


def test_planar_patch_wider_than_its_voxel_keeps_only_its_normal():
    rng = np.random.default_rng(2)
    n = 20000
    pts = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), 0.5 + rng.normal(0, 0.005, n)])
    vox = CartesianGrid(1.0, min_points=100).fit(pts)
    assert vox.n_voxels == 16
    st, w, U, L = _stats_axes(pts, vox)
    np.testing.assert_array_equal(L, np.tile([True, False, False], (16, 1)))
    np.testing.assert_allclose(U[:, :, 0], np.tile([0.0, 0.0, 1.0], (16, 1)), atol=1e-2)  # normal, +z


def test_wall_in_a_spherical_voxel_keeps_only_its_normal():
    rng = np.random.default_rng(4)
    n = 40000
    az = rng.uniform(-0.5, 0.5, n)
    el = rng.uniform(-0.2, 0.2, n)
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    pts = d * (10.0 / d[:, :1])  # the wall x = 10 m
    pts[:, 0] += rng.normal(0, 0.01, n)
    grid = SphericalGrid(fid=36, elevation_span_rad=(-0.3, 0.3), min_range_m=1.0, min_points=200)
    vox = grid.fit(pts)
    # Spikes whose 10 deg x 0.05 rad patch of wall lies fully inside the sampled region.
    lo, hi = vox.bounds_lo, vox.bounds_hi
    full = (lo[:, 1] >= -0.5) & (hi[:, 1] <= 0.5) & (lo[:, 2] >= -0.2 - 1e-9) & (hi[:, 2] <= 0.2 + 1e-9)
    assert full.sum() == 32  # 4 azimuth x 8 elevation bins
    st, w, U, L = _stats_axes(pts, vox)
    np.testing.assert_array_equal(L[full], np.tile([True, False, False], (int(full.sum()), 1)))
    assert (np.abs(U[full][:, 0, 0]) > 0.99).all()


def test_small_blob_inside_its_voxel_keeps_all_three_axes():
    rng = np.random.default_rng(5)
    pts = rng.normal([0.5, 0.5, 0.5], [0.06, 0.04, 0.02], size=(2000, 3))
    vox = CartesianGrid(1.0, min_points=100).fit(pts)
    assert vox.n_voxels == 1
    _, _, _, L = _stats_axes(pts, vox)
    np.testing.assert_array_equal(L, [[True, True, True]])


def test_compact_rule_by_hand_one_end_inside_is_enough():
    vox = CartesianGrid(1.0, min_points=1).fit([[0.5, 0.5, 0.5]])  # the box [0, 1]^3
    mean = np.array([[0.1, 0.5, 0.5]])
    sig = np.array([0.05, 0.2, 0.01])  # 3 sigma: 0.15, 0.6, 0.03
    L = compact_mask(vox, mean, (sig**2)[None], np.eye(3)[None])
    # x: 0.1 - 0.15 is outside but 0.1 + 0.15 inside -> compact; y: 0.5 +- 0.6 both outside -> ambiguous.
    np.testing.assert_array_equal(L, [[True, False, True]])
    # Rotated 45 deg about z: axis 0 along (1, 1)/sqrt2 from the centre, half-length 0.6 -> ends at
    # 0.5 +- 0.424 inside; 0.8 -> 0.5 +- 0.566 outside.
    U = rot_z(45.0)[None]
    L = compact_mask(vox, [[0.5, 0.5, 0.5]], [[0.2**2, (0.8 / 3) ** 2, 0.01]], U)
    np.testing.assert_array_equal(L, [[True, False, True]])
    nan = compact_mask(vox, [[np.nan] * 3], [[np.nan] * 3], np.full((1, 3, 3), np.nan))
    np.testing.assert_array_equal(nan, [[False, False, False]])
    with pytest.raises(ValueError, match="U"):
        compact_mask(vox, mean, (sig**2)[None], np.eye(3))


def test_spherical_compact_rule_uses_range_azimuth_and_elevation_bounds():
    vox = GRID.fit(sph([5.0, 5.1, 5.2, 5.3], np.deg2rad(15.0), 0.05))  # r [4.5, 5.8], az [0, 30 deg], el [0, 0.1]
    mean = sph([5.15], [D30 / 2], [0.05])
    radial = mean[0] / np.linalg.norm(mean[0])
    tangent = np.array([-radial[1], radial[0], 0.0]) / np.hypot(radial[0], radial[1])
    up = np.cross(radial, tangent)
    U = np.stack([radial, tangent, up], axis=1)[None]
    # Radial half-length 0.6 (ends 4.55, 5.75: inside), then 0.7 (4.45, 5.85: both outside).
    # Tangent half-length 1.0 at 5.15 m: +-11 deg vs the bin's +-15 deg -> inside; 2.0 m -> outside.
    # Up half-length 0.2 m: +-0.039 rad vs +-0.05 -> inside; 0.3 m -> outside.
    hl = np.array([[0.6, 1.0, 0.2], [0.7, 2.0, 0.3]])
    for half, expect in zip(hl, ([True, True, True], [False, False, False])):
        L = compact_mask(vox, mean, ((half / 3) ** 2)[None], U)
        np.testing.assert_array_equal(L[0], expect)


def test_subset_renumbers_voxels_and_assign_fills_only_kept_ones():
    grid = CartesianGrid(1.0, min_points=1)
    pts = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [2.5, 0.5, 0.5], [9.0, 9.0, 9.0]])
    vox = grid.fit(pts)
    sub = vox.subset([2, 0])
    np.testing.assert_array_equal(sub.voxel_of, [1, -1, 0, -1])
    np.testing.assert_array_equal(sub.assign(pts), [1, -1, 0, -1])
    sph_vox = GRID.fit(sph([5.0, 5.1, 5.2, 7.0, 7.1, 7.2], np.deg2rad([15.0] * 3 + [75.0] * 3), 0.05))
    sph_sub = sph_vox.subset([1])
    np.testing.assert_array_equal(sph_sub.assign(sph([5.1, 7.1], np.deg2rad([15.0, 75.0]), 0.05)), [-1, 0])
