"""Tests of baselines/prior: the training set's mean translation."""

from __future__ import annotations

import numpy as np
import pytest

from _baseline_data import write_dataset
from voxbench.data import open_dataset
from voxbench.estimators import baseline_module, check_estimator, load, predict_split, synthetic_tasks


def test_prior_predicts_the_train_mean_and_survives_save_and_load(tmp_path):
    rng = np.random.default_rng(2)
    train = synthetic_tasks(40, 2, rng, n_points=8)
    write_dataset(tmp_path / "d.h5", {"train": train, "test": synthetic_tasks(5, 2, rng, n_points=8)})
    ds = open_dataset(tmp_path / "d.h5")
    est = load("baselines/prior", state=str(tmp_path / "none.json"))  # unfitted
    with pytest.raises(Exception, match="prior: not fitted"):
        est.predict(ds["test"].batch())
    card = est.fit(ds["train"], seed=0)
    want = train["t_true"].mean(axis=0)
    np.testing.assert_allclose(est.mean_translation_m, want, atol=1e-15)
    assert card["train_tasks"] == 80
    pred = predict_split(est, ds["test"])
    np.testing.assert_allclose(pred.translation, np.broadcast_to(want, (10, 3)))
    check_estimator(est)
    (path,) = est.save(tmp_path / "out")
    again = load("baselines/prior", state=str(path))
    np.testing.assert_array_equal(again.predict(ds["test"].batch()).translation, pred.translation)


def test_prior_rejects_a_malformed_mean():
    Prior = baseline_module("baselines/prior").Prior
    with pytest.raises(ValueError, match=r"mean_translation_m must have shape \(3,\)"):
        Prior([1.0, 2.0])
