"""Tests of baselines/mean_d2d: the D2D solver's own per-voxel estimate."""

from __future__ import annotations

import numpy as np
import pytest

from _baseline_data import write_dataset
from voxbench.data import open_dataset
from voxbench.data.schema import empty_tasks
from voxbench.estimators import TaskBatch, check_estimator, load, predict_split, synthetic_tasks
from voxbench.voxels import CartesianGrid, eigen_axes, voxel_statistics


def shifted_copy_tasks(rng, t, n_points=16):
    """Voxel tasks of a random cloud and its copy shifted by -t (same points, so the same voxels)."""
    ref = rng.uniform(-6, 6, (4000, 3))
    new = ref - t
    vox = CartesianGrid(2.0).fit(ref)
    s_ref = voxel_statistics(ref, vox.voxel_of, vox.n_voxels)
    s_new = voxel_statistics(new, vox.voxel_of, vox.n_voxels)  # the copy keeps each point's voxel
    keep = np.flatnonzero(s_ref.count >= n_points)
    V = len(keep)
    tasks = empty_tasks(V, n_points)
    # the first n_points of each voxel, for both scans (the same points)
    order = np.argsort(vox.voxel_of, kind="stable")
    starts = np.searchsorted(vox.voxel_of[order], keep)
    pick = order[starts[:, None] + np.arange(n_points)[None, :]]
    eigvals, U = eigen_axes(s_ref.cov[keep])
    tasks.update(
        points_ref=(ref[pick] - s_ref.mean[keep][:, None]).astype(np.float32),
        points_new=(new[pick] - s_ref.mean[keep][:, None]).astype(np.float32),
        U=U,
        eigvals=eigvals,
        L=np.ones((V, 3), bool),
        mean_ref=s_ref.mean[keep],
        mean_new=s_new.mean[keep],
        cov_ref=s_ref.cov[keep],
        cov_new=s_new.cov[keep],
        d2d_full=s_ref.mean[keep] - s_new.mean[keep],
        d2d_sampled=ref[pick].mean(1) - new[pick].mean(1),
        count_ref=s_ref.count[keep].astype(np.int32),
        count_new=s_new.count[keep].astype(np.int32),
        voxel=np.arange(V, dtype=np.int32),
    )
    return tasks


def test_mean_d2d_is_exact_on_a_shifted_copy():
    t = np.array([0.31, -0.12, 0.045])
    tasks = shifted_copy_tasks(np.random.default_rng(0), t)
    batch = TaskBatch.from_arrays(tasks)
    for source in ("d2d_full", "d2d_sampled"):
        pred = load("baselines/mean_d2d", source=source).predict(batch)
        np.testing.assert_allclose(pred.translation, np.broadcast_to(t, (len(batch), 3)), atol=1e-12)
        assert pred.bias_score is None


def test_mean_d2d_reports_the_configured_source_and_passes_the_contract():
    default = load("baselines/mean_d2d")
    sampled = load("baselines/mean_d2d", source="d2d_sampled")
    assert (default.name, default.source, sampled.name) == ("mean_d2d", "d2d_full", "mean_d2d_sampled")
    check_estimator(default)
    check_estimator(sampled)
    with pytest.raises(Exception, match="source must be one of"):
        load("baselines/mean_d2d", source="d2d_median")


def test_mean_d2d_over_a_dataset_split_equals_the_stored_field(tmp_path):
    tasks = synthetic_tasks(30, 3, np.random.default_rng(1), n_points=8, shadowed=True)
    write_dataset(tmp_path / "d.h5", {"test": tasks})
    split = open_dataset(tmp_path / "d.h5")["test"]
    pred = predict_split(load("baselines/mean_d2d"), split, batch_size=16)
    np.testing.assert_array_equal(pred.translation, tasks["d2d_full"])
