"""Tests of baselines/frame_solve: the scan track's floor, each voxel's translation from the frame's rigid solve."""

from __future__ import annotations

import numpy as np
from test_sigma2 import frame_with_one_outlier

from voxbench.estimators import TaskBatch, check_estimator, load


def test_a_frame_moved_by_t_gives_every_voxel_t_and_the_outlier_its_own_offset_as_score():
    # every voxel's new mean is its keyframe mean minus t (the outlier 0.5 m further, with a 100x wider covariance,
    # so it barely pulls the solve): the frame solve is the translation t, each voxel's translation is t, and the
    # bias score |L U^T (d2d_full - t)| is 0 except the outlier's, |(-0.3, 0.4, 0)| = 0.5 m; the outlier still pulls
    # the solve by at most its relative weight (1e-4) times its offset (0.5 m): 5e-5 m
    rng = np.random.default_rng(0)
    n = 25
    t0, t1 = np.array([0.2, -0.1, 0.03]), np.array([-0.3, 0.05, 0.0])
    a = frame_with_one_outlier(rng, n, outlier=4, t=t0, frame_id=0)
    b = frame_with_one_outlier(rng, n, outlier=17, t=t1, frame_id=1)
    batch = TaskBatch.from_arrays({k: np.concatenate([a[k], b[k]]) for k in a})
    pred = load("baselines/frame_solve").predict(batch)
    want = np.concatenate([np.broadcast_to(t0, (n, 3)), np.broadcast_to(t1, (n, 3))])
    pull = 1e-4 * 0.5
    np.testing.assert_allclose(pred.translation, want, rtol=0, atol=pull)
    score = np.zeros(2 * n)
    score[[4, n + 17]] = 0.5
    np.testing.assert_allclose(pred.bias_score, score, rtol=0, atol=pull)
    assert (pred.bias_score[[4, n + 17]] > 100 * pull).all()  # the outlier, and only it, stands out


def test_frame_solve_keeps_the_contract_as_a_scan_estimator():
    est = load("baselines/frame_solve")
    assert est.context == "scan" and any("context 'scan'" in line for line in check_estimator(est))
