"""Tests of baselines/sigma2: Magnusson's residual z-score after a preliminary scan solve, per frame."""

from __future__ import annotations

import numpy as np

from _baseline_data import write_dataset
from voxbench.scan.solver import solve_scan
from voxbench.scan.voxels import ScanVoxels
from voxbench.data import open_dataset
from voxbench.estimators import TaskBatch, check_estimator, load, predict_split, synthetic_tasks
from voxbench.voxels import eigen_axes


def frame_with_one_outlier(rng, n: int, outlier: int, t: np.ndarray, frame_id: int) -> dict:
    """n voxels whose new means are the keyframe means minus t exactly, except ``outlier``: 0.5 m off
    and with a 100x wider covariance (so it barely pulls the solution)."""
    tasks = synthetic_tasks(1, n, rng, n_points=8)
    direction = rng.normal(size=(n, 3))
    mean_ref = direction / np.linalg.norm(direction, axis=1, keepdims=True) * rng.uniform(5, 20, (n, 1))
    cov = np.broadcast_to(np.diag([1e-4, 2e-4, 3e-4]), (n, 3, 3)).copy()
    cov[outlier] *= 1e4
    mean_new = mean_ref - t
    mean_new[outlier] += np.array([0.3, -0.4, 0.0])
    eigvals, U = eigen_axes(cov)
    tasks.update(
        mean_ref=mean_ref,
        mean_new=mean_new,
        cov_ref=cov,
        cov_new=cov.copy(),
        U=U,
        eigvals=eigvals,
        L=np.ones((n, 3), bool),
        d2d_full=mean_ref - mean_new,
        count_ref=np.full(n, 100, np.int32),
        count_new=np.full(n, 100, np.int32),
        frame=np.full(n, frame_id, np.int32),
    )
    return tasks


def test_sigma2_scores_a_lone_outlier_sqrt_n_minus_1_sigmas_above_the_mean():
    # residuals [a, 0, ..., 0] over n voxels: mean a/n, std a sqrt(n-1)/n, so the outlier's
    # z-score is sqrt(n-1) and every other voxel's is -1/sqrt(n-1)
    rng = np.random.default_rng(0)
    n = 25
    a = frame_with_one_outlier(rng, n, outlier=4, t=np.array([0.2, -0.1, 0.03]), frame_id=0)
    b = frame_with_one_outlier(rng, n, outlier=17, t=np.array([-0.3, 0.05, 0.0]), frame_id=1)
    batch = TaskBatch.from_arrays({k: np.concatenate([a[k], b[k]]) for k in a})
    est = load("baselines/sigma2")
    score = est.predict(batch).bias_score
    want = np.full(2 * n, -1 / np.sqrt(n - 1))
    want[[4, n + 17]] = np.sqrt(n - 1)
    np.testing.assert_allclose(score, want, atol=1e-3)
    np.testing.assert_array_equal(est.reject(est.predict(batch)), want > 2)
    # the same test as a solve_scan voxel filter: only the outlier is dropped
    frame0 = ScanVoxels.from_batch(batch.take(np.arange(n)))
    sol = solve_scan(frame0, voxel_filter=est.as_voxel_filter())
    assert np.flatnonzero(~sol.kept).tolist() == [4]
    np.testing.assert_allclose(sol.translation, [0.2, -0.1, 0.03], atol=1e-9)


def test_sigma2_passes_the_contract_and_is_a_scan_estimator():
    est = load("baselines/sigma2")
    assert est.context == "scan" and est.k == 2.0
    check_estimator(est)


def test_sigma2_over_a_split_groups_whole_frames(tmp_path):
    tasks = synthetic_tasks(9, 7, np.random.default_rng(5), n_points=8, shadowed=True)
    write_dataset(tmp_path / "d.h5", {"test": tasks})
    split = open_dataset(tmp_path / "d.h5")["test"]
    est = load("baselines/sigma2")
    chunked = predict_split(est, split, batch_size=10)  # 10 is not a multiple of 7: chunks must still be whole frames
    whole = est.predict(split.batch())
    np.testing.assert_allclose(chunked.bias_score, whole.bias_score, atol=1e-9)
