"""Tests of baselines/oracle: the ground truth looked up by (frame, voxel)."""

from __future__ import annotations

import numpy as np
import pytest

from _baseline_data import write_dataset
from voxbench.data import open_dataset
from voxbench.estimators import (
    EstimatorLoadError,
    baseline_module,
    TaskBatch,
    check_estimator,
    check_tasks,
    load,
    predict_split,
)


def oracle_class():
    return baseline_module("baselines/oracle").Oracle


def test_oracle_returns_the_truth_and_a_score_that_reproduces_the_label():
    tasks = check_tasks(3)
    oracle = oracle_class().from_arrays(tasks)
    check_estimator(oracle, tasks=tasks)
    perm = np.random.default_rng(0).permutation(len(tasks["t_true"]))
    pred = oracle.predict(TaskBatch.from_arrays(tasks).take(perm))
    np.testing.assert_array_equal(pred.translation, tasks["t_true"][perm])
    np.testing.assert_allclose(pred.bias_score, np.linalg.norm(tasks["err_full_compact"][perm], axis=1))
    np.testing.assert_array_equal(pred.bias_score > 0.05, tasks["bias_label"][perm])


def test_oracle_refuses_tasks_it_does_not_know_and_duplicate_keys():
    tasks = check_tasks(3)
    Oracle = oracle_class()
    oracle = Oracle.from_arrays({k: v[:10] for k, v in tasks.items()})
    with pytest.raises(KeyError, match=r"oracle: task \(frame 1, voxel 2\) is not in the split"):
        oracle.predict(TaskBatch.from_arrays(tasks).take(np.array([0, 10])))
    dup = {k: np.concatenate([v[:3], v[:1]]) for k, v in tasks.items()}
    with pytest.raises(ValueError, match=r"oracle: task key \(frame 0, voxel 0\) occurs twice"):
        Oracle.from_arrays(dup)


def test_oracle_loads_from_a_dataset_split(tmp_path):
    tasks = check_tasks(4)
    write_dataset(tmp_path / "d.h5", {"test": tasks})
    est = load("baselines/oracle", data=str(tmp_path / "d.h5"), split="test")
    pred = predict_split(est, open_dataset(tmp_path / "d.h5")["test"], batch_size=7)
    np.testing.assert_array_equal(pred.translation, tasks["t_true"])
    with pytest.raises(EstimatorLoadError, match="oracle: give the dataset it answers for"):
        load("baselines/oracle")
