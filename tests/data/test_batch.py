"""TaskBatch and Prediction: construction, validation naming the field, take, torch conversion."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from voxbench.data import Prediction, TaskBatch
from voxbench.data.schema import VISIBLE_FIELDS

from ._helpers import make_tasks


@pytest.fixture
def arrays():
    return make_tasks(np.random.default_rng(0), 6, 2)


def test_from_arrays_keeps_visible_fields_and_drops_truth(arrays):
    b = TaskBatch.from_arrays(arrays)
    assert len(b) == 6 and b.n_points == 8
    assert list(b.as_dict()) == list(VISIBLE_FIELDS)
    assert not hasattr(b, "t_true")
    assert b.points_ref is arrays["points_ref"]  # no copy


@pytest.mark.parametrize(
    "field,bad,message",
    [
        ("U", lambda a: a[:, :2], r"'U' has per-task shape \(2, 3\), expected \(3, 3\)"),
        ("eigvals", lambda a: a.astype(np.float32), r"'eigvals' has dtype float32, expected float64"),
        ("L", lambda a: a.astype(np.int8), r"'L' has dtype int8, expected bool"),
        ("points_new", lambda a: a[:, :5], r"'points_new' has 5 points per voxel, points_ref has 8"),
        ("mean_new", lambda a: a[:4], r"'mean_new' has 4 tasks, points_ref has 6"),
        ("count_ref", lambda a: a[:, None], r"'count_ref' has shape \(6, 1\)"),
        ("voxel", lambda a: a.tolist(), r"'voxel' has dtype int64, expected int32"),
    ],
)
def test_validation_error_names_the_field(arrays, field, bad, message):
    arrays[field] = bad(arrays[field])
    with pytest.raises(ValueError, match=message):
        TaskBatch.from_arrays(arrays)


def test_missing_or_unknown_fields_are_named(arrays):
    with pytest.raises(ValueError, match=r"missing fields \['cov_new'\]"):
        TaskBatch.from_arrays({k: v for k, v in arrays.items() if k != "cov_new"})
    with pytest.raises(ValueError, match=r"unknown fields \['colour'\]"):
        TaskBatch.from_arrays({**arrays, "colour": np.zeros(6)})
    with pytest.raises(TypeError, match="'frame' must be a numpy array"):
        TaskBatch(**{**{k: arrays[k] for k in VISIBLE_FIELDS}, "frame": [0] * 6})


def test_cast_converts_same_kind_dtypes_only(arrays):
    arrays["points_ref"] = arrays["points_ref"].astype(np.float64)
    b = TaskBatch.from_arrays(arrays, cast=True)
    assert b.points_ref.dtype == np.float32
    arrays["count_ref"] = arrays["count_ref"].astype(np.float64)
    with pytest.raises(ValueError, match="'count_ref': cannot cast float64 to int32"):
        TaskBatch.from_arrays(arrays, cast=True)


def test_take_selects_tasks_and_keeps_the_leading_dim(arrays):
    b = TaskBatch.from_arrays(arrays)
    one = b.take(4)
    assert len(one) == 1 and one.U.shape == (1, 3, 3)
    np.testing.assert_array_equal(one.U[0], arrays["U"][4])
    sub = b.take(np.array([5, 0, 5]))
    np.testing.assert_array_equal(sub.voxel, arrays["voxel"][[5, 0, 5]])
    mask = np.array([1, 0, 0, 1, 0, 0], bool)
    np.testing.assert_array_equal(b.take(mask).center, arrays["center"][[0, 3]])
    assert len(b.take(slice(1, 3))) == 2 and len(b.take(-1)) == 1
    with pytest.raises(IndexError, match="out of range for 6 tasks"):
        b.take(6)


def test_to_torch_keeps_dtypes(arrays):
    t = TaskBatch.from_arrays(arrays).to_torch()
    assert t["points_ref"].dtype == torch.float32 and t["U"].dtype == torch.float64
    assert t["L"].dtype == torch.bool and t["frame"].dtype == torch.int32
    assert tuple(t["points_new"].shape) == (6, 8, 3)
    np.testing.assert_array_equal(t["cov_ref"].numpy(), arrays["cov_ref"])


def test_prediction_converts_and_validates():
    p = Prediction(translation=np.zeros((4, 3), np.float32), bias_score=[0.1, 2, np.inf, -1])
    assert p.translation.dtype == np.float64 and p.bias_score.dtype == np.float64 and len(p) == 4
    assert len(Prediction(bias_score=np.ones(2))) == 2 and Prediction(translation=np.ones((1, 3))).bias_score is None
    with pytest.raises(ValueError, match="neither"):
        Prediction()
    with pytest.raises(ValueError, match=r"translation has shape \(4,\), expected \(B, 3\)"):
        Prediction(translation=np.zeros(4))
    with pytest.raises(ValueError, match=r"bias_score has shape \(4, 1\), expected \(B,\)"):
        Prediction(bias_score=np.zeros((4, 1)))
    with pytest.raises(ValueError, match="translation has 2 tasks, bias_score has 3"):
        Prediction(translation=np.zeros((2, 3)), bias_score=np.zeros(3))
    with pytest.raises(ValueError, match="translation is not finite at task 1"):
        Prediction(translation=[[0, 0, 0], [0, np.nan, 0]])
    with pytest.raises(ValueError, match="bias_score is NaN at task 2"):
        Prediction(bias_score=[0, 1, np.nan])
    with pytest.raises(ValueError, match="bias_score must be real numbers"):
        Prediction(bias_score=np.array(["a", "b"]))
    with pytest.raises(ValueError, match="returned a Prediction for 2 tasks, the batch has 3"):
        Prediction(bias_score=np.zeros(2)).check_length(3)
