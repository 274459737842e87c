"""Tests of voxbench.scan: the ICET-style scan solver, its covariance, condition check and voxel filters."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from voxbench.evaluation import nees, pose_errors
from voxbench.scan.voxels import ScanSolution, ScanVoxels
from voxbench.scan.filters import combine_filters, monitor_filter, place_new_scan, sigma2_filter, sigma2_scores
from voxbench.d2d import monitor_statistic
from voxbench.scan.frames import register_frames
from voxbench.scan.solver import solve_scan, voxel_residuals

COUNT = 100  # points per voxel in the synthetic scans
T_TRUE_ROTVEC = np.array([0.01, -0.005, 0.02])  # rad, about 1.3 deg
T_TRUE_T = np.array([0.3, -0.1, 0.05])  # m


def transform(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


T_TRUE = transform(T_TRUE_ROTVEC, T_TRUE_T)


def random_rotations(rng, n) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    return q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]


def synthetic_voxels(
    rng, n=200, *, planar_share=0.5, T=T_TRUE, noise=False, noise_scale=1.0
) -> tuple[ScanVoxels, dict]:
    """A scan pair of n voxels: planes (one compact axis, the normal) and blobs (all compact).

    The keyframe means lie 5..30 m from the origin; the new means are the keyframe means
    moved by the inverse of T, so that T aligns the new scan with the keyframe. With
    ``noise`` both means get the noise of a mean of COUNT points (the solver's model), times
    ``noise_scale`` (1: the model holds exactly).
    """
    az = rng.uniform(-np.pi, np.pi, n)
    rng_m = rng.uniform(5.0, 30.0, n)
    mean_ref = np.c_[rng_m * np.cos(az), rng_m * np.sin(az), rng.uniform(-1.5, 3.0, n)]
    U = random_rotations(rng, n)
    planar = np.arange(n) < int(planar_share * n)
    eig = np.where(planar[:, None], [0.02**2, 0.3**2, 0.5**2], [0.05**2, 0.07**2, 0.1**2])
    L = np.where(planar[:, None], [True, False, False], [True, True, True])
    cov_ref = U @ (eig[:, :, None] * np.transpose(U, (0, 2, 1)))
    R = T[:3, :3]
    mean_new = (mean_ref - T[:3, 3]) @ R  # R^T (x - t)
    cov_new = R.T @ cov_ref @ R
    truth = {"mean_ref": mean_ref.copy(), "planar": planar}
    if noise:
        chol_ref = noise_scale * np.linalg.cholesky(cov_ref / COUNT)
        chol_new = noise_scale * np.linalg.cholesky(cov_new / COUNT)
        mean_ref = mean_ref + np.einsum("vij,vj->vi", chol_ref, rng.normal(size=(n, 3)))
        mean_new = mean_new + np.einsum("vij,vj->vi", chol_new, rng.normal(size=(n, 3)))
    counts = np.full(n, COUNT)
    return ScanVoxels(mean_ref, cov_ref, mean_new, cov_new, U, L, counts, counts), truth


def errors_of(solution: ScanSolution, T=T_TRUE) -> tuple[float, float]:
    """(translation error m, rotation error deg) of a solution."""
    e = pose_errors(solution.T[None], T[None])[0]
    return float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:])))


def test_solver_recovers_a_known_transform_exactly_without_noise():
    vox, _ = synthetic_voxels(np.random.default_rng(0))
    sol = solve_scan(vox)
    et, er = errors_of(sol)
    assert et < 1e-6 and er < 1e-5
    assert sol.converged and sol.iterations < 15
    assert sol.dropped_directions.shape == (6, 0)
    assert sol.kept.all() and np.allclose(sol.preliminary_T, sol.T)
    assert np.allclose(voxel_residuals(vox, sol.T), 0.0, atol=1e-6)


def test_solver_recovers_a_known_transform_under_noise_to_a_centimetre_and_005_deg():
    vox, _ = synthetic_voxels(np.random.default_rng(1), noise=True)
    sol = solve_scan(vox)
    et, er = errors_of(sol)
    assert et < 0.01 and er < 0.05
    # the predicted standard deviations are of the size of the error, millimetres
    sd = np.sqrt(np.diag(sol.covariance))
    assert np.all(sd[:3] < 0.01) and np.all(sd[:3] > 1e-5)


def test_solver_without_counts_uses_covariances_as_they_are():
    vox, _ = synthetic_voxels(np.random.default_rng(2))
    no_counts = ScanVoxels(vox.mean_ref, vox.cov_ref, vox.mean_new, vox.cov_new, vox.U, vox.L)
    a, b = solve_scan(vox), solve_scan(no_counts)
    assert np.allclose(a.T, b.T, atol=1e-9)
    # same estimate, covariance larger by the count (all voxels hold COUNT points)
    assert np.allclose(b.covariance, COUNT * a.covariance, rtol=1e-6, atol=1e-14)


def test_predicted_covariance_shrinks_as_voxels_are_added():
    vox, _ = synthetic_voxels(np.random.default_rng(3))
    traces = [np.trace(solve_scan(vox.take(np.arange(n))).covariance) for n in (50, 100, 200)]
    assert traces[0] > traces[1] > traces[2] > 0


def plant_bias(vox: ScanVoxels, group: np.ndarray, shift_m=(0.2, 0.0, 0.0)) -> ScanVoxels:
    mean_new = vox.mean_new.copy()
    mean_new[group] -= np.asarray(shift_m)  # the group's D2D estimate is 20 cm off in x
    return ScanVoxels(vox.mean_ref, vox.cov_ref, mean_new, vox.cov_new, vox.U, vox.L, vox.count_ref, vox.count_new)


def test_planted_bias_raises_error_and_sigma2_filter_removes_it():
    rng = np.random.default_rng(4)
    vox, truth = synthetic_voxels(rng, noise=True)
    clean_err, _ = errors_of(solve_scan(vox))
    group = np.flatnonzero(~truth["planar"])[:20]  # 20 blobs of 200: a small minority
    biased = plant_bias(vox, group)
    raw = solve_scan(biased)
    raw_err, _ = errors_of(raw)
    assert raw_err > 5 * clean_err
    scores = sigma2_scores(biased, raw)
    assert scores[group].min() > 2.0
    filtered = solve_scan(biased, voxel_filter=sigma2_filter)
    assert not filtered.kept[group].any()
    assert filtered.kept.sum() >= 175
    assert errors_of(filtered)[0] < 0.2 * raw_err
    assert np.allclose(filtered.preliminary_T, raw.T)


def test_oracle_filter_removes_a_large_biased_group_and_trace_grows():
    rng = np.random.default_rng(5)
    vox, truth = synthetic_voxels(rng, noise=True)
    group = np.flatnonzero(~truth["planar"])[:60]
    biased = plant_bias(vox, group)
    raw = solve_scan(biased)

    def oracle(voxels, preliminary):
        keep = np.ones(len(voxels), dtype=bool)
        keep[group] = False
        return keep

    fixed = solve_scan(biased, voxel_filter=oracle)
    assert errors_of(raw)[0] > 0.02
    # 2-sigma rejection fails here: the biased voxels are too many to stand out (the paper's point)
    assert solve_scan(biased, voxel_filter=sigma2_filter).kept[group].all()
    assert errors_of(fixed)[0] < 0.01
    assert np.array_equal(fixed.kept, oracle(biased, raw))
    # fewer voxels, less information: the predicted covariance grows
    assert np.trace(fixed.covariance) > np.trace(raw.covariance)


def test_combine_filters_is_the_logical_and():
    vox, _ = synthetic_voxels(np.random.default_rng(6), n=20)
    sol = solve_scan(vox)
    a = lambda v, s: np.arange(len(v)) % 2 == 0  # noqa: E731
    b = lambda v, s: np.arange(len(v)) < 10  # noqa: E731
    keep = combine_filters(a, b)(vox, sol)
    assert np.array_equal(keep, (np.arange(20) % 2 == 0) & (np.arange(20) < 10))
    k3 = functools.partial(sigma2_filter, k=3.0)
    assert np.array_equal(combine_filters(sigma2_filter, k3)(vox, sol), sigma2_filter(vox, sol))


def test_a_filter_returning_a_bad_mask_is_named_in_the_error():
    vox, _ = synthetic_voxels(np.random.default_rng(7), n=20)
    with pytest.raises(ValueError, match="keep mask has shape"):
        solve_scan(vox, voxel_filter=lambda v, s: np.ones(5, dtype=bool))
    with pytest.raises(ValueError, match="must be boolean"):
        solve_scan(vox, voxel_filter=lambda v, s: np.ones(20))


def test_degenerate_planar_scene_drops_directions_without_nans():
    rng = np.random.default_rng(8)
    n = 100
    mean_ref = np.c_[rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), np.full(n, -1.7)]  # the ground
    U = np.broadcast_to(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), (n, 3, 3))  # u0 = z
    L = np.broadcast_to([True, False, False], (n, 3))
    cov = np.broadcast_to(np.diag([0.3**2, 0.3**2, 0.01**2]), (n, 3, 3))
    T = transform([0.01, -0.01, 0.0], [0.3, 0.0, 0.05])  # tx is unobservable from the ground alone
    R = T[:3, :3]
    mean_new = (mean_ref - T[:3, 3]) @ R
    counts = np.full(n, COUNT)
    vox = ScanVoxels(mean_ref, cov, mean_new, R.T @ cov @ R, U, L, counts, counts)
    sol = solve_scan(vox)
    assert np.isfinite(sol.T).all() and np.isfinite(sol.covariance).all()
    D = sol.dropped_directions
    assert D.shape == (6, 3)
    expected = np.zeros((6, 3))
    expected[[0, 1, 5], [0, 1, 2]] = 1.0  # tx, ty, rz
    assert np.allclose(D @ D.T, expected @ expected.T, atol=1e-8)
    # no update along dropped directions; the observable ones are recovered
    assert abs(sol.T[0, 3]) < 1e-9 and abs(sol.T[1, 3]) < 1e-9
    assert abs(sol.T[2, 3] - 0.05) < 1e-6
    assert np.allclose(sol.T[2, :3], R[2], atol=1e-7)
    # the covariance carries nothing along the dropped directions
    assert np.allclose(sol.covariance @ D, 0.0, atol=1e-15)


def test_voxels_without_compact_axes_or_filters_keeping_nothing_do_not_break_the_solver():
    vox, _ = synthetic_voxels(np.random.default_rng(9), n=30)
    sol = solve_scan(vox, voxel_filter=lambda v, s: np.zeros(len(v), dtype=bool))
    assert np.allclose(sol.T, sol.preliminary_T)
    assert sol.dropped_directions.shape == (6, 6)
    assert not sol.converged and "kept 0 of 30 voxels" in sol.failure
    assert np.isnan(sol.covariance).all() and np.isnan(sol.covariance_sandwich).all()


def test_solver_covariance_is_consistent_nees_near_degrees_of_freedom():
    rng = np.random.default_rng(10)
    trials = 300
    T_est, covs = [], []
    for _ in range(trials):
        # a fresh draw of both scans' means, same geometry: the solver's noise model holds exactly
        vox, _ = synthetic_voxels(np.random.default_rng(rng.integers(1 << 62)), n=80, noise=True)
        sol = solve_scan(vox)
        T_est.append(sol.T)
        covs.append(sol.covariance)
    e = pose_errors(np.array(T_est), np.repeat(T_TRUE[None], trials, axis=0))
    n6, dof6 = nees(e, np.array(covs))
    n3, dof3 = nees(e[:, :3], np.array(covs)[:, :3, :3])
    assert np.all(dof6 == 6) and np.all(dof3 == 3)
    # mean of 300 chi-square(6) values: 6 +- 0.2 (one sd)
    assert abs(n6.mean() - 6.0) < 0.8
    assert abs(n3.mean() - 3.0) < 0.6


def nees_of_draws(rng, trials: int, noise_scale: float, n_voxels: int = 200):
    """Mean NEES (ICET, sandwich) over ``trials`` fresh draws, and the draws' mean covariances."""
    T_est, icet, sandwich = [], [], []
    for _ in range(trials):
        vox, _ = synthetic_voxels(
            np.random.default_rng(rng.integers(1 << 62)), n=n_voxels, noise=True, noise_scale=noise_scale
        )
        sol = solve_scan(vox)
        T_est.append(sol.T)
        icet.append(sol.covariance)
        sandwich.append(sol.covariance_sandwich)
    e = pose_errors(np.array(T_est), np.repeat(T_TRUE[None], trials, axis=0))
    return (
        nees(e, np.array(icet))[0].mean(),
        nees(e, np.array(sandwich))[0].mean(),
        np.mean(icet, 0),
        np.mean(sandwich, 0),
    )


def test_sandwich_covariance_equals_icets_when_the_residuals_follow_the_model():
    n_icet, n_sandwich, icet, sandwich = nees_of_draws(np.random.default_rng(20), 300, noise_scale=1.0)
    # on average the sandwich is ICET's covariance (standard deviations within 3 %)
    assert np.allclose(np.sqrt(np.diag(sandwich)), np.sqrt(np.diag(icet)), rtol=0.03)
    # both honest: the mean of 300 chi-square(6) is 6 +- 0.2. The sandwich is itself estimated from
    # the draw's residuals (~400 rows), and E[e^T S^-1 e] > 6 for a noisy S (Jensen): measured 7.0
    assert abs(n_icet - 6.0) < 0.8 and 5.5 < n_sandwich < 7.8


def test_sandwich_covariance_stays_honest_when_the_noise_is_twice_the_model():
    n_icet, n_sandwich, icet, sandwich = nees_of_draws(np.random.default_rng(21), 200, noise_scale=2.0)
    assert abs(n_icet - 24.0) < 4.0  # ICET's covariance is 4x too small: NEES 4 x 6
    assert 5.5 < n_sandwich < 7.8  # the residuals say how large the noise is: as honest as above
    assert np.allclose(np.sqrt(np.diag(sandwich)), 2 * np.sqrt(np.diag(icet)), rtol=0.03)


def visible_batch(vox: ScanVoxels, rng) -> SimpleNamespace:
    """A TaskBatch-like object for vox: points sampled around the means, voxel-local frame."""
    n = len(vox)
    pr = rng.normal(scale=0.05, size=(n, 16, 3))
    pn = rng.normal(scale=0.05, size=(n, 16, 3))
    pr -= pr.mean(axis=1, keepdims=True)
    pn -= pn.mean(axis=1, keepdims=True)
    pn += (vox.mean_new - vox.mean_ref)[:, None, :]
    return SimpleNamespace(
        points_ref=pr.astype(np.float32),
        points_new=pn.astype(np.float32),
        U=vox.U,
        L=vox.L,
        mean_ref=vox.mean_ref,
        mean_new=vox.mean_new,
        cov_ref=vox.cov_ref,
        cov_new=vox.cov_new,
        d2d_full=vox.mean_ref - vox.mean_new,
        d2d_sampled=(pr.mean(axis=1) - pn.mean(axis=1)),
        count_ref=vox.count_ref,
        count_new=vox.count_new,
        frame=np.zeros(n, dtype=np.int32),
    )


def test_place_new_scan_moves_points_and_recomputes_d2d():
    rng = np.random.default_rng(11)
    vox, _ = synthetic_voxels(rng, n=12)
    batch = visible_batch(vox, rng)
    moved = place_new_scan(batch, T_TRUE)
    # T_TRUE aligns the means exactly: d2d_full becomes 0, and d2d_sampled ~ 0 (points centred)
    assert np.allclose(moved.d2d_full, 0.0, atol=1e-9)
    assert np.allclose(moved.d2d_sampled, 0.0, atol=1e-5)
    assert moved.points_new.dtype == np.float32
    assert np.allclose(batch.d2d_full, vox.mean_ref - vox.mean_new)  # the input is untouched


def test_monitor_filter_rejects_voxels_where_the_estimator_disagrees():
    rng = np.random.default_rng(12)
    vox, truth = synthetic_voxels(rng, noise=True)
    group = np.flatnonzero(~truth["planar"])[:60]
    biased = plant_bias(vox, group)
    voxels = ScanVoxels.from_batch(visible_batch(biased, rng))
    planted = np.zeros((len(voxels), 3))
    planted[group, 0] = 0.2

    # an estimator that sees through the planted bias (an ideal DNN): D2D minus the plant;
    # it is an object with predict(batch) -> Prediction-like, as estimators are
    ideal = SimpleNamespace(predict=lambda b: SimpleNamespace(translation=b.d2d_full - planted, bias_score=None))
    raw = solve_scan(voxels)
    fixed = solve_scan(voxels, voxel_filter=monitor_filter(ideal, threshold_m=0.05))
    assert not fixed.kept[group].any() and fixed.kept.sum() == len(voxels) - len(group)
    assert errors_of(fixed)[0] < 0.01 < errors_of(raw)[0]
    # a plain callable works too, and combines with the 2-sigma filter
    both = combine_filters(sigma2_filter, monitor_filter(lambda b: b.d2d_full - planted, 0.05))
    assert not solve_scan(voxels, voxel_filter=both).kept[group].any()


def test_monitor_statistic_counts_compact_axes_only():
    U = np.eye(3)[None].repeat(2, 0)
    L = np.array([[True, False, False], [True, False, False]])
    stat = monitor_statistic(np.zeros((2, 3)), np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]), U, L)
    assert np.allclose(stat, [0.1, 0.0])


def test_register_frames_solves_each_frame():
    rng = np.random.default_rng(13)
    a, _ = synthetic_voxels(rng, n=60)
    T2 = transform([0.0, 0.0, -0.01], [0.5, 0.1, 0.0])
    b, _ = synthetic_voxels(rng, n=60, T=T2)
    ba, bb = visible_batch(a, rng), visible_batch(b, rng)
    bb.frame[:] = 7
    both = SimpleNamespace(**{k: np.concatenate([getattr(bb, k), getattr(ba, k)]) for k in vars(ba)})
    out = register_frames(both)
    assert list(out.frame) == [0, 7]
    assert np.allclose(out.T[0], T_TRUE, atol=1e-7) and np.allclose(out.T[1], T2, atol=1e-7)
    assert list(out.n_kept) == [60, 60] and out.covariance.shape == (2, 6, 6)


def test_scan_voxels_names_the_bad_field():
    vox, _ = synthetic_voxels(np.random.default_rng(14), n=5)
    with pytest.raises(ValueError, match="'cov_new'"):
        ScanVoxels(vox.mean_ref, vox.cov_ref, vox.mean_new, vox.cov_new[:, :2], vox.U, vox.L)
    with pytest.raises(ValueError, match="'count_new'"):
        ScanVoxels(vox.mean_ref, vox.cov_ref, vox.mean_new, vox.cov_new, vox.U, vox.L, np.ones(5), np.zeros(5))
