"""Tests of voxbench.training: the compact L1 loss, the step schedule, validation hold-out, Subset, the fit loop.

The synthetic datasets come from tests/baselines/_baseline_data.py, shared with the baselines' tests.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent / "baselines"))  # the baselines' test data helpers

from _baseline_data import shadowed_dataset  # noqa: E402
from voxbench import training  # noqa: E402
from voxbench.training import loop  # noqa: E402
from voxbench.estimators import baseline_module  # noqa: E402


def test_compact_l1_loss_counts_only_compact_axes_in_the_eigen_frame():
    pred = torch.tensor([[0.1, -0.2, 5.0]])
    t = torch.zeros(1, 3)
    L = torch.tensor([[True, True, False]])
    assert float(training.compact_l1_loss(pred, t, torch.eye(3)[None], L)) == pytest.approx(0.15)
    # eigen frame rotated 90 deg about z: axis 0 is y, axis 1 is -x, axis 2 is z
    U = torch.tensor(Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix(), dtype=torch.float32)[None]
    pred = torch.tensor([[0.0, 0.3, 0.0]])  # along y: all on eigen axis 0
    assert float(training.compact_l1_loss(pred, t, U, torch.tensor([[True, False, False]]))) == pytest.approx(0.3)
    assert float(training.compact_l1_loss(pred, t, U, torch.tensor([[False, True, True]]))) == pytest.approx(
        0.0, abs=1e-7
    )
    assert float(training.compact_l1_loss(pred, t, U, torch.zeros(1, 3, dtype=torch.bool))) == 0.0


def test_step_schedule_steps_through_the_rates_over_equal_parts():
    rates = (5e-4, 1e-4, 5e-5, 1e-5)
    assert [training.step_learning_rate(e, 8, rates) for e in range(8)] == [
        5e-4,
        5e-4,
        1e-4,
        1e-4,
        5e-5,
        5e-5,
        1e-5,
        1e-5,
    ]
    assert [training.step_learning_rate(e, 3, rates) for e in range(3)] == [5e-4, 1e-4, 5e-5]
    assert training.step_learning_rate(0, 1, rates) == 5e-4


def test_split_validation_is_disjoint_complete_and_seeded():
    tr, va = training.split_validation(50, 0.1, np.random.default_rng(0))
    assert len(va) == 5 and len(tr) == 45 and sorted(np.r_[tr, va].tolist()) == list(range(50))
    tr2, va2 = training.split_validation(50, 0.1, np.random.default_rng(0))
    assert va.tolist() == va2.tolist()
    assert len(training.split_validation(3, 0.01, np.random.default_rng(0))[1]) == 1
    assert len(training.split_validation(3, 0.0, np.random.default_rng(0))[1]) == 0


def test_settings_are_validated_with_the_field_named():
    with pytest.raises(ValueError, match="TrainSettings.epochs"):
        training.TrainSettings(epochs=0)
    with pytest.raises(ValueError, match="TrainSettings.learning_rates"):
        training.TrainSettings(learning_rates=(1e-3, -1.0))
    with pytest.raises(ValueError, match="TrainSettings.device"):
        training.TrainSettings(device="tpu")
    assert training.TrainSettings().replace(epochs=3, patience=None).epochs == 3


def test_subset_reads_its_rows_of_the_parent_split(tmp_path):
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=30, n_val=5, n_test=5, seed=0)
    idx = np.array([3, 7, 11, 20])
    sub = training.Subset(ds["train"], idx)
    assert len(sub) == 4 and sub.dataset is ds
    np.testing.assert_array_equal(sub.arrays(["t_true"])["t_true"], ds["train"].arrays(["t_true"], idx)["t_true"])
    np.testing.assert_array_equal(sub.batch(np.array([1, 2])).points_new, ds["train"].batch(idx[1:3]).points_new)
    np.testing.assert_array_equal(sub.truth(np.array([0]))["t_true"], ds["train"].truth(idx[:1])["t_true"])
    assert training.dataset_info(sub)["dataset_id"] == "voxbench/estimator-test-v1"


def test_fit_keeps_the_best_validation_state_and_stops_on_its_time_budget(tmp_path):
    pn = baseline_module("baselines/pointnet")
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=200, n_val=50, n_test=5, seed=3)
    net = pn.build_network(pn.NetworkConfig(), seed=0)
    settings = training.TrainSettings(epochs=4, batch_size=50, learning_rates=(3e-3,), patience=0)
    result = training.fit_translation_network(
        net, ds["train"], seed=0, settings=settings, val_split=ds["val"], progress=False
    )
    card = result.card
    assert card["epochs_run"] == 4 and card["stopped"] == "epochs"
    best = int(np.argmin([h["val_mae_compact_m"] for h in card["history"]]))
    assert card["best_epoch"] == best
    # the model holds the best state: re-evaluating it gives the best validation error
    val = loop._to_tensors(training.training_arrays(ds["val"]), "cpu")
    assert loop._evaluate(net, val, 1024)["mae_compact_m"] == pytest.approx(card["val_mae_compact_m"], rel=1e-6)
    assert [h["lr"] for h in card["history"]] == [3e-3] * 4
    quick = training.fit_translation_network(
        pn.build_network(pn.NetworkConfig(), seed=0),
        ds["train"],
        seed=0,
        settings=settings.replace(max_seconds=0.0),
        val_split=ds["val"],
        progress=False,
    )
    assert quick.card["epochs_run"] == 1 and quick.card["stopped"] == "max_seconds"


def test_train_refuses_estimators_without_fit(tmp_path):
    shadowed_dataset(tmp_path / "d.h5", n_train=10, n_val=5, n_test=5)
    with pytest.raises(ValueError, match="estimator 'mean_d2d' .* has no fit method"):
        training.train("baselines/mean_d2d", tmp_path / "d.h5")


def test_train_fits_the_prior_and_writes_its_state(tmp_path):
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=40, n_val=5, n_test=5)
    card = training.train("baselines/prior", tmp_path / "d.h5", seed=0, out=tmp_path / "prior")
    assert card["content_hash"] == ds.content_hash and card["files"] == [str(tmp_path / "prior" / "prior.json")]
    np.testing.assert_allclose(card["mean_translation_m"], ds["train"].arrays(["t_true"])["t_true"].mean(0))


def test_bfloat16_mixed_precision_training_learns(tmp_path):
    pn = baseline_module("baselines/pointnet")
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=300, n_val=100, n_test=5, seed=8)
    net = pn.build_network(pn.NetworkConfig(), seed=0)
    val = loop._to_tensors(training.training_arrays(ds["val"]), "cpu")
    before = loop._evaluate(net, val, 1024)["mae_compact_m"]
    settings = training.TrainSettings(epochs=3, batch_size=50, learning_rates=(3e-3,), patience=0, precision="bfloat16")
    card = training.fit_translation_network(
        net, ds["train"], seed=0, settings=settings, val_split=ds["val"], progress=False
    ).card
    assert card["settings"]["precision"] == "bfloat16"
    assert card["val_mae_compact_m"] < 0.8 * before
    assert all(p.dtype == torch.float32 for p in net.parameters())  # float32 master weights


def test_augmentation_maps_are_yaw_turns_and_mirrors_that_leave_the_compact_loss_unchanged():
    rng = np.random.default_rng(0)
    R = training.augmentation_rotations(64, "yaw-mirror", rng)
    np.testing.assert_allclose(R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)
    np.testing.assert_allclose(R[:, 2], np.broadcast_to([0, 0, 1], (64, 3)), atol=0)  # z is kept
    det = np.linalg.det(R)
    assert set(np.round(det).astype(int)) == {-1, 1}  # mirrors among them
    assert np.all(np.round(np.linalg.det(training.augmentation_rotations(32, "yaw", rng))) == 1)
    # a quarter turn by hand: x -> y
    quarter = torch.tensor([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    p = torch.tensor([[[1.0, 0.0, 0.5]]])
    out = training.augment_tasks(quarter, p, p, torch.tensor([[1.0, 0.0, 0.0]]), torch.eye(3)[None])
    np.testing.assert_allclose(out[0].numpy(), [[[0.0, 1.0, 0.5]]], atol=1e-7)
    np.testing.assert_allclose(out[2].numpy(), [[0.0, 1.0, 0.0]], atol=1e-7)
    # the compact error of a prediction mapped alike is unchanged
    Rt = torch.from_numpy(R)
    pred, t = torch.randn(64, 3), torch.randn(64, 3)
    U = torch.from_numpy(Rotation.random(64, random_state=1).as_matrix().astype(np.float32))
    L = torch.from_numpy(rng.random((64, 3)) < 0.7)
    _, _, t_aug, U_aug = training.augment_tasks(Rt, torch.zeros(64, 1, 3), torch.zeros(64, 1, 3), t, U)
    pred_aug = torch.einsum("bij,bj->bi", Rt, pred)
    assert float(training.compact_l1_loss(pred_aug, t_aug, U_aug, L)) == pytest.approx(
        float(training.compact_l1_loss(pred, t, U, L)), rel=1e-5
    )
    with pytest.raises(ValueError, match="augment"):
        training.TrainSettings(augment="spin")


def test_gradient_clipping_bounds_each_step(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="max_grad_norm"):
        training.TrainSettings(max_grad_norm=0.0)
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=64, n_val=16, n_test=4, seed=3)
    pn = baseline_module("baselines/pointnet")
    norms = []
    step = torch.optim.Adam.step

    def recording_step(self, *args, **kwargs):  # the gradient's global norm as the optimiser sees it
        grads = [p.grad.norm() for g in self.param_groups for p in g["params"] if p.grad is not None]
        norms.append(float(torch.linalg.vector_norm(torch.stack(grads))))
        return step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    seen = {}
    for clip in (None, 1e-3):
        norms.clear()
        net = pn.build_network(pn.NetworkConfig(), seed=0)
        settings = training.TrainSettings(
            epochs=1, batch_size=16, learning_rates=[1e-3], patience=0, max_grad_norm=clip
        )
        training.fit_translation_network(
            net, ds["train"], seed=0, settings=settings, val_split=ds["val"], progress=False
        )
        seen[clip] = max(norms)
    assert seen[None] > 1e-3  # unclipped gradients are larger than the bound...
    assert seen[1e-3] <= 1e-3 * (1 + 1e-4)  # ...and clipped ones never exceed it
