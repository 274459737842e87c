"""Tests of baselines/hybrid_filter: the monitor statistic |L U^T (x_PointNet - d2d_full)|, the threshold, the voxel filter."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from _baseline_data import shadowed_dataset
from voxbench.scan.solver import solve_scan
from voxbench.scan.filters import place_new_scan
from voxbench.scan.voxels import ScanVoxels
from voxbench.estimators import TaskBatch, baseline_module, check_estimator, check_tasks, load, predict_split

hf = baseline_module("baselines/hybrid_filter")


@pytest.fixture(autouse=True)
def _quiet_untrained():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*untrained")
        yield


def test_pick_threshold_gives_the_target_false_alarm_rate_on_unbiased_voxels():
    scores = np.r_[np.arange(100.0), [1000.0, 2000.0]]
    labels = np.r_[np.zeros(100, bool), [True, True]]
    assert hf.pick_threshold(scores, labels, 0.05) == 94.0  # rejects 95..99: 5 of 100
    assert hf.pick_threshold(scores, labels, 0.0) == 99.0  # rejects none of the unbiased
    assert hf.pick_threshold(scores, labels, 0.011) == 98.0  # floor(1.1) = 1 false alarm allowed
    with pytest.raises(ValueError, match="no unbiased voxels"):
        hf.pick_threshold(scores[100:], labels[100:])
    with pytest.raises(ValueError, match="target_fpr must be in"):
        hf.pick_threshold(scores, labels, 1.5)


def test_bias_score_is_the_compact_norm_of_the_disagreement():
    # any translation estimator can stand in for the network: here the sampled-point D2D
    tasks = check_tasks(0)
    B = len(tasks["t_true"])
    tasks["U"][:] = np.eye(3)
    tasks["L"][:] = [True, True, False]
    tasks["d2d_full"][:] = 0.0
    tasks["d2d_sampled"][:] = [0.03, 0.04, 5.0]  # the masked third axis must not count
    est = hf.HybridFilter(load("baselines/mean_d2d", source="d2d_sampled"), threshold_m=0.049)
    pred = est.predict(TaskBatch.from_arrays(tasks))
    np.testing.assert_allclose(pred.bias_score, np.full(B, 0.05))
    np.testing.assert_array_equal(pred.translation, tasks["d2d_sampled"])
    assert est.reject(pred).all()
    est.threshold_m = 0.051
    assert not est.reject(pred).any()


def test_default_filter_runs_the_pointnet_and_passes_the_contract():
    est = load("baselines/hybrid_filter")
    assert (est.name, est.pointnet.name, est.threshold_m, est.target_fpr) == (
        "hybrid_filter",
        "pointnet-small",
        0.05,
        0.05,
    )
    check_estimator(est)
    batch = TaskBatch.from_arrays(check_tasks(1))
    pred = est.predict(batch)
    np.testing.assert_array_equal(pred.translation, est.pointnet.predict(batch).translation)
    U, L = batch.U, batch.L
    want = np.linalg.norm(np.einsum("bji,bj->bi", U, pred.translation - batch.d2d_full) * L, axis=1)
    np.testing.assert_allclose(pred.bias_score, want, atol=1e-12)


def test_as_voxel_filter_keeps_the_voxels_the_estimator_does_not_reject():
    est = load("baselines/hybrid_filter")
    tasks = check_tasks(2)
    one_frame = TaskBatch.from_arrays(tasks).take(tasks["frame"] == 4)
    voxels = ScanVoxels.from_batch(one_frame)
    preliminary = solve_scan(voxels)
    placed = place_new_scan(one_frame, preliminary.T)  # the network sees the scan at the preliminary solution
    score = est.predict(placed).bias_score
    T = float(np.median(score))
    keep = est.as_voxel_filter(T)(voxels, preliminary)
    np.testing.assert_array_equal(keep, score <= T)
    assert 0 < keep.sum() < len(keep)


def test_fit_trains_the_network_and_picks_the_threshold_on_validation(tmp_path):
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=300, n_val=200, n_test=10, seed=6, shadowed_share=0.5)
    est = load("baselines/hybrid_filter")
    card = est.fit(ds["train"], seed=0, val=ds["val"], train_network=True, epochs=2, batch_size=64, progress=False)
    assert est.trained and card["network"]["epochs_run"] == 2
    scores = predict_split(est, ds["val"]).bias_score
    labels = ds["val"].arrays(["bias_label"])["bias_label"]
    assert est.threshold_m == hf.pick_threshold(scores, labels, 0.05)
    assert card["val_false_alarm_rate"] <= 0.05 and card["threshold_m"] == est.threshold_m
    files = est.save(tmp_path / "out")
    assert [p.name for p in files] == ["weights-small.pt", "card-small.json", "hybrid.json"]
    again = load("baselines/hybrid_filter", state=str(files[2]), weights=str(tmp_path / "out" / "weights-{variant}.pt"))
    assert again.threshold_m == est.threshold_m and again.trained
    batch = ds["test"].batch()
    np.testing.assert_array_equal(again.predict(batch).bias_score, est.predict(batch).bias_score)


def test_fit_without_a_validation_split_holds_out_part_of_train(tmp_path):
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=200, n_val=10, n_test=10, seed=7, shadowed_share=0.5)
    est = load("baselines/hybrid_filter")
    card = est.fit(ds["train"], seed=0, train_network=True, epochs=1, val_fraction=0.25, progress=False)
    assert card["val_tasks"] == 50 and card["network"]["train_tasks"] == 150 and card["network"]["val_tasks"] == 50
