"""Tests of voxbench.scan's ICET solver that re-bins the new scan at every step (solve_scan_points).

The scene: boxes on a ground plane, every face sampled on a regular lattice (the same surface
points in both scans, each with its own noise), seen from a keyframe sensor and from a new sensor
1 m ahead and 1.7 deg turned. Placed by an initial estimate 25 cm off, the boxes' corners and
small faces are clipped by the voxel bounds at the wrong place: fixed correspondences inherit
that clipping as a bias of centimetres, re-binning at every step removes it.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from voxbench.scan.voxels import ScanSolution
from voxbench.scan.covariance import _correction_to_pose, pair_errors, solution_nees
from voxbench.scan.rebin import _Rebinner, assignment_margin, keyframe_voxels, scan_voxels_at
from voxbench.scan.solver import geman_mcclure_weights, solve_scan
from voxbench.scan.filters import monitor_filter, sigma2_filter
from voxbench.scan.frames import register_scan_pair
from voxbench.scan.icet import solve_scan_points
from voxbench.voxels import CartesianGrid, SphericalGrid, voxel_statistics

NOISE_M = 0.001  # per-point noise of each scan, m
SPACING_M = 0.07  # lattice spacing of the sampled faces, m


def pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


T_KEY_NEW = pose([0.0, 0.0, 0.03], [1.0, 0.2, 0.0])  # the new sensor 1 m ahead, 1.7 deg turned
T_INIT = T_KEY_NEW @ pose([0.002, -0.002, 0.01], [0.2, -0.15, 0.05])  # 25 cm and 0.6 deg off


def lattice(origin, u, v, spacing=SPACING_M) -> np.ndarray:
    """Points of the parallelogram origin + a u + b v, a and b in (0, 1), on a regular lattice."""
    nu = max(int(round(np.linalg.norm(u) / spacing)), 2)
    nv = max(int(round(np.linalg.norm(v) / spacing)), 2)
    a, b = np.meshgrid((np.arange(nu) + 0.5) / nu, (np.arange(nv) + 0.5) / nv, indexing="ij")
    return origin + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v


def box(center, size, yaw) -> np.ndarray:
    """The top and four sides of a box standing on the ground, yawed by ``yaw`` about its centre."""
    lo = -0.5 * np.asarray(size, dtype=np.float64)
    ex, ey, ez = np.eye(3) * np.asarray(size)[:, None]
    faces = [
        lattice(lo + ez, ex, ey),
        lattice(lo, ex, ez),
        lattice(lo + ey, ex, ez),
        lattice(lo, ey, ez),
        lattice(lo + ex, ey, ez),
    ]
    return np.concatenate(faces) @ Rotation.from_euler("z", yaw).as_matrix().T + np.asarray(center)


def boxes_scene(rng, n_boxes=16) -> np.ndarray:
    """(P, 3) points of boxes 0.4-1.6 m on a side, 4-15 m around the keyframe sensor, on the ground z = -1.7 m."""
    parts = [lattice(np.array([-15.0, -15.0, -1.7]), np.array([30.0, 0, 0]), np.array([0, 30.0, 0]), spacing=0.2)]
    for _ in range(n_boxes):
        r, az = rng.uniform(4.0, 15.0), rng.uniform(-np.pi, np.pi)
        size = rng.uniform(0.4, 1.6, 3)
        parts.append(box([r * np.cos(az), r * np.sin(az), -1.7 + size[2] / 2], size, rng.uniform(0, np.pi)))
    pts = np.concatenate(parts)
    return pts[(np.abs(pts[:, 0]) < 15) & (np.abs(pts[:, 1]) < 15)]


def observe(rng, world_ref, world_new=None, T_key_new=T_KEY_NEW):
    """The keyframe (keyframe frame) and new scan (new sensor frame) of world points, each with its own noise."""
    world_new = world_ref if world_new is None else world_new
    ref = world_ref + rng.normal(scale=NOISE_M, size=world_ref.shape)
    new = world_new + rng.normal(scale=NOISE_M, size=world_new.shape)
    return ref, (new - T_key_new[:3, 3]) @ T_key_new[:3, :3]


GRIDS = {
    "cartesian": CartesianGrid(1.0, min_points=10),
    "spherical": SphericalGrid(fid=50, elevation_span_rad=(-0.6, 0.3), min_range_m=2.0, min_points=10),
}


def scan_pair(seed=0, grid="spherical", **scene):
    rng = np.random.default_rng(seed)
    ref, new = observe(rng, boxes_scene(rng, **scene))
    return SimpleNamespace(
        points_ref=ref, points_new=new, voxelization=GRIDS[grid].fit(ref), T_init=T_INIT, T_key_new=T_KEY_NEW
    )


def translation_error_m(T) -> float:
    return float(np.linalg.norm(T[:3, 3] - T_KEY_NEW[:3, 3]))


# --------------------------------------------------------------------------------------
# re-binning: exactly a full re-bin at every pose
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("grid", list(GRIDS))
def test_points_moved_less_than_their_margin_keep_their_voxel(grid):
    pair = scan_pair(1, grid)
    rng = np.random.default_rng(2)
    placed = pair.points_new @ T_INIT[:3, :3].T + T_INIT[:3, 3]
    vox = pair.voxelization
    margin = assignment_margin(vox, placed)
    assert (margin >= 0).all() and np.median(margin) > 0.01  # most points sit centimetres inside their bounds
    direction = rng.normal(size=placed.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    assert np.array_equal(vox.assign(placed + 0.999 * margin[:, None] * direction), vox.assign(placed))
    # and the margin is tight for some: moved 2x their margin towards random directions, points change voxel
    assert (vox.assign(placed + 2.0 * margin[:, None] * direction) != vox.assign(placed)).any()


@pytest.mark.parametrize("grid", list(GRIDS))
def test_incremental_rebinning_equals_a_full_rebin_at_every_pose(grid):
    pair = scan_pair(3, grid)
    kf = keyframe_voxels(pair.points_ref, pair.voxelization)
    rebin = _Rebinner(kf, pair.points_new, T_INIT)
    # a path from T_init to the truth with shrinking steps, as a solve takes
    path = [
        T_KEY_NEW @ pose(np.array([0.002, -0.002, 0.01]) * s, np.array([0.2, -0.15, 0.05]) * s)
        for s in (1.0, 0.3, 0.1, 0.05, 0.04, 0.02, 0.01, 0.0)
    ]
    for T in path:
        got = rebin.at(T[:3, :3], T[:3, 3])
        placed = pair.points_new @ T[:3, :3].T + T[:3, 3]
        voxel = pair.voxelization.assign(placed)
        want = voxel_statistics(pair.points_new, voxel, kf.n_voxels)
        assert np.array_equal(rebin.voxel, voxel)
        assert np.array_equal(got.count, want.count)
        ok = want.count >= 2
        assert np.allclose(got.mean[ok], want.mean[ok], rtol=0, atol=1e-9)
        assert np.allclose(got.cov[ok], want.cov[ok], rtol=0, atol=1e-9)
    assert rebin.full_rebins < len(path)  # the small steps re-assign only the points near a bound


# --------------------------------------------------------------------------------------
# fixed bins are biased by clipping; re-binning converges to the truth
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("grid", list(GRIDS))
def test_fixed_bins_are_biased_by_clipping_and_rebinning_reaches_the_truth(grid):
    pair = scan_pair(5, grid)
    fixed, fixed_err = register_scan_pair(pair, rebin=False)
    rebinned, err = register_scan_pair(pair)
    assert fixed_err.translation_m > 0.01  # centimetres: the clipping at the initial estimate
    assert rebinned.converged and rebinned.failure is None
    assert err.translation_m < 0.001 and err.rotation_rad < 1e-4
    assert abs(err.forward_m) < 0.001 and abs(err.lateral_m) < 0.001 and abs(err.vertical_m) < 0.001
    # the bias is the bins' placement: the same fixed solver binned at the truth is unbiased
    at_truth, _ = scan_voxels_at(pair.points_ref, pair.points_new, pair.voxelization, T_KEY_NEW)
    assert translation_error_m(solve_scan(at_truth).T @ T_KEY_NEW) < 0.001
    # the pose is what a fresh re-bin at it would give a zero step for (a fixed point), within the tolerance
    again = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, rebinned.T)
    assert again.iterations <= 3 and np.allclose(again.T[:3, 3], rebinned.T[:3, 3], atol=1e-5)


def test_errors_are_forward_lateral_vertical_along_the_keyframe_axes():
    T_est = T_KEY_NEW.copy()
    T_est[:3, 3] += [0.03, -0.02, 0.01]
    T_est[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.002]).as_matrix() @ T_est[:3, :3]
    e = pair_errors(T_est, T_KEY_NEW)
    assert (e.forward_m, e.lateral_m, e.vertical_m) == pytest.approx((0.03, -0.02, 0.01), abs=1e-12)
    assert e.rotation_rad == pytest.approx(0.002, abs=1e-12)
    assert e.translation_m == pytest.approx(np.sqrt(0.03**2 + 0.02**2 + 0.01**2))


# --------------------------------------------------------------------------------------
# the voxel filter: once, at the stated iteration, on the re-binned voxels
# --------------------------------------------------------------------------------------


def test_filter_runs_once_after_seven_steps_on_the_voxels_rebinned_there():
    pair = scan_pair(3)
    calls = []

    def spy(voxels, preliminary):
        calls.append((voxels, preliminary))
        return np.ones(len(voxels), dtype=bool)

    plain = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    assert plain.iterations > 8  # the solve is still moving at step 7, so the test means something
    assert translation_error_m(plain.T) < 0.002
    sol = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT, voxel_filter=spy)
    assert len(calls) == 1 and sol.filter_iteration == 7
    voxels, prelim = calls[0]
    assert prelim.iterations == 7 and np.array_equal(prelim.T, np.eye(4))
    assert np.array_equal(prelim.T_placement, sol.preliminary_T)
    # the filter saw exactly the voxels a fresh re-bin at that pose gives, placed in the keyframe frame
    fresh, ids = scan_voxels_at(pair.points_ref, pair.points_new, pair.voxelization, prelim.T_placement)
    assert np.array_equal(voxels.batch.voxel, ids)
    assert np.array_equal(voxels.count_new, fresh.count_new)
    assert np.allclose(voxels.mean_new, fresh.mean_new, atol=1e-9)
    assert np.allclose(voxels.cov_new, fresh.cov_new, atol=1e-9)
    assert np.allclose(voxels.batch.d2d_full, fresh.mean_ref - fresh.mean_new, atol=1e-9)
    # keeping everything changes nothing
    assert np.allclose(sol.T, plain.T, atol=1e-7) and not sol.rejected.any()


def test_rejected_voxels_stay_rejected_to_the_end():
    pair = scan_pair(5)
    seen = []

    def reject_ahead(voxels, preliminary):  # the voxels ahead of the sensor (by keyframe voxel id, once)
        seen.append(voxels.batch.voxel.copy())
        return voxels.mean_ref[:, 0] <= 0.0

    sol = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT, voxel_filter=reject_ahead)
    ahead = pair.voxelization.centers[:, 0] > 0
    assert len(seen) == 1 and sol.rejected.any()
    assert np.array_equal(
        np.flatnonzero(sol.rejected),
        np.sort(seen[0][keyframe_voxels(pair.points_ref, pair.voxelization).mean[seen[0], 0] > 0]),
    )
    assert not (sol.kept & sol.rejected).any() and sol.kept.any()
    assert sol.kept[ahead].sum() <= sol.kept[~ahead].sum()
    assert sol.converged and translation_error_m(sol.T) < 0.002


def test_a_filter_asked_for_after_convergence_runs_at_convergence():
    pair = scan_pair(4)
    calls = []
    sol = solve_scan_points(
        pair.points_ref,
        pair.points_new,
        pair.voxelization,
        T_INIT,
        filter_iteration=25,
        voxel_filter=lambda v, p: calls.append(p.iterations) or np.ones(len(v), dtype=bool),
    )
    plain = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    assert calls == [plain.iterations] == [sol.filter_iteration] and sol.converged


@pytest.mark.parametrize("which", ["voxel_filter", "pre_filter"])
def test_a_filter_rejecting_every_voxel_is_a_failure_not_a_success(which):
    pair = scan_pair(6)
    sol = solve_scan_points(
        pair.points_ref,
        pair.points_new,
        pair.voxelization,
        T_INIT,
        **{which: lambda v, p: np.zeros(len(v), dtype=bool)},
    )
    assert not sol.converged and "rejected" in sol.failure
    assert sol.rejected.sum() > 100 and not sol.kept.any()
    assert np.isnan(sol.covariance).all() and np.isnan(sol.covariance_sandwich).all()
    assert np.array_equal(sol.T, sol.preliminary_T)
    with pytest.raises(ValueError, match="no finite icet covariance"):
        solution_nees(sol, T_KEY_NEW)


def test_monitor_filter_sees_the_rebinned_batch():
    pair = scan_pair(3)
    seen = []
    offset = np.array([1.0, 1.0, 1.0])

    def estimator(batch):  # disagrees with D2D by (1, 1, 1) m in the voxels more than 5 m ahead of the sensor
        ahead = batch.mean_ref[:, 0] > 5.0
        seen.append((batch, ahead))
        return batch.d2d_full + np.where(ahead[:, None], offset, 0.0)

    sol = solve_scan_points(
        pair.points_ref,
        pair.points_new,
        pair.voxelization,
        T_INIT,
        voxel_filter=monitor_filter(estimator, 0.05),
        rng=np.random.default_rng(0),
    )
    ((batch, ahead),) = seen
    # rejected: the voxels ahead whose compact axes see the offset, |L U^T offset| > 5 cm
    stat = np.linalg.norm(np.einsum("vji,j->vi", batch.U, offset) * batch.L, axis=1)
    assert np.array_equal(np.flatnonzero(sol.rejected), np.sort(batch.voxel[ahead & (stat > 0.05)]))
    assert ahead.sum() > 20 and (ahead & (stat > 0.05)).sum() > 0.8 * ahead.sum()
    assert sol.converged and translation_error_m(sol.T) < 0.002


def test_filter_batch_points_are_the_voxels_points_in_the_voxel_local_frame():
    pair = scan_pair(8)
    got = []
    solve_scan_points(
        pair.points_ref,
        pair.points_new,
        pair.voxelization,
        T_INIT,
        points_per_voxel=16,
        voxel_filter=lambda v, p: got.append(v) or np.ones(len(v), dtype=bool),
    )
    b = got[0].batch
    assert b.points_ref.shape == (len(b), 16, 3) and b.points_ref.dtype == np.float32
    # the sampled points lie in their voxel (keyframe frame = voxel-local + mean_ref)
    vox = pair.voxelization
    for pts in (b.points_ref, b.points_new):
        world = pts.astype(np.float64) + b.mean_ref[:, None, :]
        inside = vox.contains_points(world.reshape(-1, 3), np.repeat(b.voxel.astype(np.int64), 16))
        assert inside.mean() > 0.999  # float32 rounding may put a point on a bound a hair outside


# --------------------------------------------------------------------------------------
# moving objects
# --------------------------------------------------------------------------------------


def moving_car_pair(seed=0):
    """The boxes scene and a 4.5 x 1.8 x 1.5 m car at (7, 3.5) that moved 0.6 m sideways between the scans.

    Cartesian grid. Returns the pair and the keyframe voxels that hold car points in either scan
    (the new scan placed by the truth)."""
    rng = np.random.default_rng(seed)
    world = boxes_scene(rng)
    car = box([7.0, 3.5, -1.7 + 0.75], [4.5, 1.8, 1.5], 0.0)
    ref, new = observe(rng, np.concatenate([world, car]), np.concatenate([world, car + [0.0, 0.6, 0.0]]))
    vox = GRIDS["cartesian"].fit(ref)
    placed = new[len(world) :] @ T_KEY_NEW[:3, :3].T + T_KEY_NEW[:3, 3]
    car_voxels = np.union1d(vox.voxel_of[len(world) :], vox.assign(placed))
    return SimpleNamespace(
        points_ref=ref, points_new=new, voxelization=vox, T_init=T_INIT, T_key_new=T_KEY_NEW
    ), car_voxels[car_voxels >= 0]


def test_moving_car_pulls_the_solution_and_icet_moving_rejection_removes_it():
    pair, car = moving_car_pair()
    plain, plain_err = register_scan_pair(pair)
    rm, rm_err = register_scan_pair(pair, remove_moving=True)
    assert plain_err.translation_m > 0.01
    assert rm_err.translation_m < 0.002
    flagged = np.flatnonzero(rm.moving)
    assert len(flagged) >= 5 and np.isin(flagged, car).all()  # only car voxels are flagged
    assert not rm.kept[flagged].any()


def test_moving_rejection_starts_at_its_iteration():
    pair, car = moving_car_pair()
    late = solve_scan_points(
        pair.points_ref,
        pair.points_new,
        pair.voxelization,
        T_INIT,
        remove_moving=True,
        moving_start_iteration=29,
        max_iterations=30,
    )
    never = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    assert late.iterations == never.iterations and np.allclose(late.T, never.T) and not late.moving.any()


def test_sigma2_filter_works_unchanged_on_rebinned_voxels():
    pair, car = moving_car_pair()
    sol, err = register_scan_pair(pair, voxel_filter=sigma2_filter)
    assert err.translation_m < 0.001  # 29 mm without it (above)
    assert sol.rejected.any() and np.isin(np.flatnonzero(sol.rejected), car).all()


def test_geman_mcclure_weights_by_hand():
    y = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.09, 0.12], [0.0, 0.0, -0.2]])  # |y| = 0, k, 3k, 4k
    assert np.allclose(geman_mcclure_weights(y, 0.05), [1.0, 0.25, 0.01, 1 / 289])


def test_robust_kernel_wider_than_the_initial_error_down_weights_the_moving_car():
    pair, car = moving_car_pair()  # T_INIT is 25 cm off, the car moved 60 cm
    sol, err = register_scan_pair(pair, robust_kernel="geman-mcclure", kernel_scale_m=0.2)
    assert err.translation_m < 0.002  # 29 mm with plain least squares
    assert sol.weights.shape == sol.kept.shape and sol.rejected is None
    used = np.flatnonzero(sol.kept)
    static_w, car_w = sol.weights[np.setdiff1d(used, car)], sol.weights[np.intersect1d(used, car)]
    assert np.percentile(static_w, 10) > 0.5 and np.median(static_w) > 0.9
    # the car's sides moved along their normals (down-weighted); its top did not (it keeps its weight)
    assert np.median(car_w) < 0.5 and (car_w < 0.1).sum() >= 5
    assert np.isfinite(sol.covariance).all() and np.isfinite(sol.covariance_sandwich).all()


def test_robust_kernel_narrower_than_the_initial_error_is_trapped():
    # at 5 cm every voxel's residual at T_INIT (25 cm, 0.6 deg off) is far in the kernel's tail: the voxels that
    # happen to agree best with the wrong pose dominate, and the solve settles in a local minimum (docs/registration.md)
    pair, car = moving_car_pair()
    sol, err = register_scan_pair(pair, robust_kernel="geman-mcclure", kernel_scale_m=0.05)
    assert sol.converged and err.translation_m > 0.05


def test_robust_kernel_costs_at_most_a_millimetre_on_a_static_scene():
    pair = scan_pair(3)
    plain, plain_err = register_scan_pair(pair)
    gm, gm_err = register_scan_pair(pair, robust_kernel="geman-mcclure", kernel_scale_m=np.float32(0.3))
    assert abs(gm_err.translation_m - plain_err.translation_m) < 1e-3
    assert plain.weights is None and np.median(gm.weights[gm.kept]) > 0.95


def test_robust_kernel_arguments_are_checked():
    pair = scan_pair(0)
    with pytest.raises(ValueError, match="robust_kernel must be None or one of"):
        solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT, robust_kernel="huber")
    for bad in (0.0, None, float("nan"), True, "0.2"):
        with pytest.raises(ValueError, match="kernel_scale_m must be a positive length"):
            solve_scan_points(
                pair.points_ref,
                pair.points_new,
                pair.voxelization,
                T_INIT,
                robust_kernel="geman-mcclure",
                kernel_scale_m=bad,
            )


# --------------------------------------------------------------------------------------
# covariances
# --------------------------------------------------------------------------------------


def test_covariances_are_positive_and_of_the_size_of_the_error():
    pair = scan_pair(9)
    sol, err = register_scan_pair(pair)
    for P in (sol.covariance, sol.covariance_sandwich):
        assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0
        sd = np.sqrt(np.diag(P))
        assert np.all(sd[:3] < 0.005) and np.all(sd[:3] > 1e-6)  # sub-millimetre to millimetres
    n, dof = solution_nees(sol, T_KEY_NEW)
    assert dof == 6 and n == pytest.approx(float(_nees_by_hand(sol.T, sol.covariance)))
    n3, dof3 = solution_nees(sol, T_KEY_NEW, covariance="sandwich", translation_only=True)
    assert dof3 == 3 and n3 == pytest.approx(float(_nees_by_hand(sol.T, sol.covariance_sandwich, 3)))


def _nees_by_hand(T, P, k=6):
    e = np.r_[T[:3, 3] - T_KEY_NEW[:3, 3], Rotation.from_matrix(T[:3, :3] @ T_KEY_NEW[:3, :3].T).as_rotvec()][:k]
    return e @ np.linalg.solve(P[:k, :k], e)


def test_solution_nees_by_hand_on_a_diagonal_covariance():
    P = np.diag([0.01**2, 0.02**2, 0.01**2, 1e-3**2, 1e-3**2, 2e-3**2])
    T = T_KEY_NEW.copy()
    T[:3, 3] += [0.01, 0.04, 0.0]  # 1 sd forward, 2 sd lateral
    sol = ScanSolution(T, P, np.ones(1, dtype=bool), 1, np.zeros((6, 0)), T, covariance_sandwich=4 * P)
    assert solution_nees(sol, T_KEY_NEW) == (pytest.approx(5.0), 6)
    assert solution_nees(sol, T_KEY_NEW, covariance="sandwich") == (pytest.approx(1.25), 6)
    with pytest.raises(ValueError, match="'icet' or 'sandwich'"):
        solution_nees(sol, T_KEY_NEW, covariance="robust")


def test_fixed_pair_covariance_is_carried_to_the_pose():
    pair = scan_pair(10)
    sol, _ = register_scan_pair(pair, rebin=False)
    voxels, _ = scan_voxels_at(pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    corr = solve_scan(voxels)
    assert np.allclose(sol.T, corr.T @ T_INIT)
    # the rotation block is the correction's; translation picks up the lever arm of the rotation
    assert np.allclose(sol.covariance[3:, 3:], corr.covariance[3:, 3:])
    p = corr.T[:3, :3] @ T_INIT[:3, 3]
    rng = np.random.default_rng(0)
    d = rng.multivariate_normal(np.zeros(6), corr.covariance, size=20000)
    t_pose = (Rotation.from_rotvec(d[:, 3:]).as_matrix() @ p) + d[:, :3]  # perturbed correction applied to t_init
    sd = np.sqrt(np.diag(sol.covariance[:3, :3]))
    assert np.allclose(np.cov(t_pose.T) / np.outer(sd, sd), sol.covariance[:3, :3] / np.outer(sd, sd), atol=0.03)
    # by hand: 0.1 rad of yaw uncertainty at a 1.2 m forward lever arm is 0.12 m of lateral uncertainty
    C = np.diag([0.01**2, 0.01**2, 0.01**2, 0.0, 0.0, 0.1**2])
    P = _correction_to_pose(C, np.eye(4), pose([0, 0, 0], [1.2, 0.0, 0.0]))
    assert P[1, 1] == pytest.approx(0.01**2 + 0.12**2) and P[0, 0] == pytest.approx(0.01**2)
    assert P[1, 5] == pytest.approx(1.2 * 0.1**2) and P[5, 5] == pytest.approx(0.1**2)


# --------------------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------------------


def test_arguments_are_checked_with_their_names():
    pair = scan_pair(11)
    other = GRIDS["spherical"].fit(pair.points_ref[:1000])
    with pytest.raises(ValueError, match="fitted to 1000 points"):
        solve_scan_points(pair.points_ref, pair.points_new, other, T_INIT)
    with pytest.raises(ValueError, match="T_init"):
        solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, np.eye(3))
    with pytest.raises(ValueError, match="points_new"):
        solve_scan_points(pair.points_ref, pair.points_new[:, :2], pair.voxelization, T_INIT)
    with pytest.raises(ValueError, match="filter_iteration"):
        solve_scan_points(
            pair.points_ref, pair.points_new, pair.voxelization, T_INIT, filter_iteration=30, voxel_filter=sigma2_filter
        )
    with pytest.raises(ValueError, match="keep mask has shape"):
        solve_scan_points(
            pair.points_ref,
            pair.points_new,
            pair.voxelization,
            T_INIT,
            voxel_filter=lambda v, p: np.ones(3, dtype=bool),
        )


def test_a_scan_that_misses_every_voxel_is_a_failure():
    pair = scan_pair(12)
    far = np.eye(4)
    far[:3, 3] = [500.0, 0.0, 0.0]
    sol = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, far)
    assert not sol.converged and "no voxel" in sol.failure and sol.iterations == 0


def test_a_solve_ending_in_a_limit_cycle_stops_as_converged():
    # in this pair one point swaps voxels back and forth near the end: the pose alternates between
    # two poses 1.8 micrometres apart (each step above tol = 1e-6 m); the solve stops at the cycle
    pair = scan_pair(30)
    sol = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    assert sol.converged and sol.iterations < 20
    again = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, sol.T)
    assert again.converged and np.linalg.norm(again.T[:3, 3] - sol.T[:3, 3]) < 1e-5
    assert translation_error_m(sol.T) < 0.002


def test_a_keyframe_computed_once_serves_several_solves():
    pair = scan_pair(13)
    kf = keyframe_voxels(pair.points_ref, pair.voxelization)
    a = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    b = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT, keyframe=kf)
    assert np.array_equal(a.T, b.T) and np.array_equal(a.kept, b.kept)
    with pytest.raises(ValueError, match="another voxelization"):
        solve_scan_points(
            pair.points_ref, pair.points_new, GRIDS["spherical"].fit(pair.points_ref), T_INIT, keyframe=kf
        )
    # a higher min_points keeps fewer voxels
    strict = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT, min_points=200)
    assert 0 < strict.kept.sum() < a.kept.sum()


def test_a_city_scan_pair_end_to_end():
    # city-mini test pair 2 (ego compensated, 110k returns a scan): fixed correspondences cut at T_init
    # are 7.9 cm off forward; re-binned with 2-sigma, 0.5 mm (small_gicp GICP: 5.6 mm on the same pair)
    from voxbench.recipes import load_recipe
    from voxbench.tasks import scan_pair as real_pair

    pair = real_pair(load_recipe(Path(__file__).parents[1] / "generators" / "city-mini.toml"), "test", 2)
    fixed, fixed_err = register_scan_pair(pair, rebin=False)
    sol, err = register_scan_pair(pair, voxel_filter=sigma2_filter)
    assert abs(fixed_err.forward_m) > 0.03
    assert sol.converged and abs(err.forward_m) < 0.003 and err.translation_m < 0.005
    assert sol.filter_iteration <= 7 and 0 < sol.rejected.sum() < 0.2 * sol.kept.sum()  # (converged after 6 steps)
    for which in ("icet", "sandwich"):
        n, dof = solution_nees(sol, pair.T_key_new, covariance=which)
        assert dof == 6 and n < 100  # (the fixed solver's NEES on such pairs is in the thousands)


# --------------------------------------------------------------------------------------
# the pre-filter: once, at T_init, before the first step
# --------------------------------------------------------------------------------------


def test_pre_filter_runs_once_before_the_first_step_at_the_initial_placement():
    pair = scan_pair(1, grid="cartesian")
    seen = []

    def pre(voxels, preliminary):
        seen.append((len(voxels), voxels.batch, preliminary.T_placement.copy(), preliminary.iterations))
        return np.ones(len(voxels), dtype=bool)

    sol = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT, pre_filter=pre)
    plain = solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    assert len(seen) == 1
    n, batch, placement, steps = seen[0]
    assert batch is None and steps == 0 and np.array_equal(placement, T_INIT) and n > 50
    # a pre-filter that keeps every voxel changes nothing
    assert np.array_equal(sol.T, plain.T) and sol.iterations == plain.iterations
    assert not sol.pre_rejected.any() and plain.pre_rejected is None


def test_pre_filter_rejections_stay_out_and_the_voxel_filter_still_runs_at_its_iteration():
    pair = scan_pair(1, grid="cartesian")
    kf = keyframe_voxels(pair.points_ref, pair.voxelization)
    drop = np.flatnonzero(kf.L.any(axis=1))[::5]  # every fifth informative keyframe voxel, by id

    def pre(voxels, preliminary):
        # the voxels come in keyframe-id order of the shared ones; find them by their keyframe means
        ids = [int(np.flatnonzero((kf.mean == m).all(axis=1))[0]) for m in voxels.mean_ref]
        return ~np.isin(ids, drop)

    calls = []

    def late(voxels, preliminary):
        calls.append(preliminary.iterations)
        return np.ones(len(voxels), dtype=bool)

    sol = solve_scan_points(
        pair.points_ref, pair.points_new, pair.voxelization, T_INIT, pre_filter=pre, voxel_filter=late
    )
    assert calls == [7] and sol.filter_iteration == 7
    assert np.array_equal(np.flatnonzero(sol.pre_rejected), np.intersect1d(drop, np.flatnonzero(sol.pre_rejected)))
    assert sol.pre_rejected.sum() >= 0.8 * len(drop)  # the dropped voxels shared by both scans at T_init
    assert np.array_equal(sol.rejected, sol.pre_rejected) and not sol.kept[sol.pre_rejected].any()


def test_consensus_pre_filter_removes_the_moving_car_before_it_pulls_the_solution():
    from voxbench.scan.moving import ConsensusFilter

    pair, car = moving_car_pair()  # plain least squares: 29 mm off (above)
    sol, err = register_scan_pair(pair, pre_filter=ConsensusFilter(0.1))
    assert err.translation_m < 0.002
    rejected = np.flatnonzero(sol.pre_rejected)
    # half the car's voxels, and a few per cent of the static ones (clipped by the voxel bounds 25 cm off)
    assert np.isin(car, rejected).mean() >= 0.4
    assert np.setdiff1d(rejected, car).size < 0.05 * sol.kept.sum()


def test_runs_with_equal_pre_filters_share_their_steps_and_equal_their_solves_alone():
    from voxbench.scan.moving import ConsensusFilter
    from voxbench.scan.icet import solve_scan_variants

    pair, _ = moving_car_pair()
    args = (pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    variants = {
        "consensus": {"pre_filter": ConsensusFilter(0.1)},
        "consensus + 2-sigma": {"pre_filter": ConsensusFilter(0.1), "voxel_filter": sigma2_filter},
        "none": {},
    }
    together = solve_scan_variants(*args, variants)
    for name, options in variants.items():
        alone = solve_scan_points(*args, **options)
        assert np.array_equal(together[name].solution.T, alone.T), name
        assert together[name].solution.iterations == alone.iterations
    assert together["none"].solution.pre_rejected is None
    assert np.array_equal(
        together["consensus"].solution.pre_rejected, together["consensus + 2-sigma"].solution.pre_rejected
    )


def test_a_pre_filter_must_be_a_filter():
    pair = scan_pair(1, grid="cartesian")
    with pytest.raises(ValueError, match="pre_filter must be a voxel filter"):
        solve_scan_points(pair.points_ref, pair.points_new, pair.voxelization, T_INIT, pre_filter=0.1)


# --------------------------------------------------------------------------------------
# the information cap
# --------------------------------------------------------------------------------------


def test_information_cap_weights_by_hand():
    from voxbench.scan.solver import information_cap_weights

    # traces 1, 2, 4, 40 and 0: median of the positive ones 3; cap 2 -> limit 6: only the 40 is cut, to 6
    W = np.zeros((5, 3, 3))
    for j, diag in enumerate(([1, 0, 0], [1, 1, 0], [2, 1, 1], [20, 10, 10], [0, 0, 0])):
        W[j] = np.diag(diag)
    assert np.allclose(information_cap_weights(W, 2.0), [1, 1, 1, 6 / 40, 1])
    assert np.allclose(information_cap_weights(W, 100.0), 1.0)
    assert np.allclose(information_cap_weights(np.zeros((2, 3, 3)), 1.0), 1.0)


def test_a_wide_information_cap_changes_nothing_and_a_tight_one_weights_the_dense_voxels_down():
    pair, _ = moving_car_pair()
    args = (pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    plain = solve_scan_points(*args)
    wide = solve_scan_points(*args, information_cap=1e9)
    assert np.allclose(wide.T, plain.T, atol=1e-12) and wide.iterations == plain.iterations
    assert np.all(wide.weights[wide.kept] == 1.0) and plain.weights is None
    tight = solve_scan_points(*args, information_cap=1.0)
    used = tight.weights[tight.kept]
    assert used.max() == 1.0 and (used < 1.0).mean() == pytest.approx(0.5, abs=0.05)  # those above the median
    assert np.isfinite(tight.covariance).all() and translation_error_m(tight.T) < 0.05
    for bad in (0.5, 0.0, float("inf"), True, "3"):
        with pytest.raises(ValueError, match="information_cap must be a multiple >= 1"):
            solve_scan_points(*args, information_cap=bad)


def test_a_kernel_that_starts_wide_and_narrows_escapes_the_trap_of_a_narrow_one():
    from voxbench.scan.steps import _RunOptions
    from voxbench.scan.settings import SOLVE_OPTIONS

    pair, car = moving_car_pair()  # T_INIT 25 cm off: a 5 cm kernel alone is trapped (above)
    gm = {"robust_kernel": "geman-mcclure", "kernel_scale_m": 0.05}
    narrow, narrow_err = register_scan_pair(pair, **gm)
    graduated, graduated_err = register_scan_pair(pair, **gm, kernel_start_m=0.2)
    assert narrow_err.translation_m > 0.05 and graduated_err.translation_m < 0.002
    options = {**SOLVE_OPTIONS, **gm, "kernel_start_m": 0.4}
    o = _RunOptions.checked(frame=0, **options)
    assert [o.kernel_at(k) for k in range(5)] == [0.4, 0.2, 0.1, 0.05, 0.05]  # halved each step down to the scale
    args = (pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    for bad in ({**gm, "kernel_start_m": 0.01}, {"kernel_start_m": 0.2}, {**gm, "kernel_start_m": float("nan")}):
        with pytest.raises(ValueError, match="kernel_start_m must be a length >= kernel_scale_m"):
            solve_scan_points(*args, **bad)


def test_a_settings_object_is_the_same_solve_as_its_fields_given_as_keywords():
    from voxbench.scan.settings import SOLVE_OPTIONS, SolverSettings

    pair, car = moving_car_pair()
    args = (pair.points_ref, pair.points_new, pair.voxelization, T_INIT)
    settings = SolverSettings(remove_moving=True, moving_start_iteration=2, max_iterations=20)
    by_object = solve_scan_points(*args, settings)
    by_keywords = solve_scan_points(*args, remove_moving=True, moving_start_iteration=2, max_iterations=20)
    assert np.array_equal(by_object.T, by_keywords.T) and by_object.iterations == by_keywords.iterations
    assert np.array_equal(by_object.moving, by_keywords.moving)
    mixed = solve_scan_points(*args, SolverSettings(remove_moving=True), moving_start_iteration=2, max_iterations=20)
    assert np.array_equal(mixed.T, by_object.T)  # keywords replace the object's fields
    assert set(SolverSettings().options()) | {"voxel_filter", "pre_filter", "rng"} == set(SOLVE_OPTIONS)
    with pytest.raises(TypeError, match="unknown option 'moving'"):
        solve_scan_points(*args, settings, moving=True)
