"""Tests for voxbench.d2d: the D2D estimate, the compact projection L U^T v, the bias label, the monitor statistic."""

import numpy as np
import pytest

from voxbench import d2d
from voxbench.d2d import DEFAULT_BIAS_THRESHOLD_M, bias_label, compact, compact_norm, d2d_estimate, monitor_statistic
from voxbench.voxels import SphericalGrid, voxel_statistics


def rot_z(deg):
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_default_threshold_is_5_cm():
    assert DEFAULT_BIAS_THRESHOLD_M == 0.05


def test_d2d_is_exact_for_a_shifted_copy():
    rng = np.random.default_rng(0)
    n = 5000
    az, el = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.2, 0.2, n)
    r = rng.uniform(4.0, 6.0, n)
    x_ref = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], axis=1)
    vox = SphericalGrid(fid=24, elevation_span_rad=(-0.2, 0.2), min_range_m=1.0, min_points=10).fit(x_ref)
    t_true = np.array([0.31, -0.12, 0.05])
    x_new = x_ref - t_true  # adding t_true to the new points gives the keyframe back
    ref = voxel_statistics(x_ref, vox.voxel_of, vox.n_voxels)
    new = voxel_statistics(x_new, vox.voxel_of, vox.n_voxels)
    est = d2d_estimate(ref.mean, new.mean)
    assert est.shape == (vox.n_voxels, 3)
    np.testing.assert_allclose(est, np.broadcast_to(t_true, est.shape), atol=1e-12)
    np.testing.assert_allclose(d2d_estimate([1.0, 2.0, 3.0], [0.5, 0.5, 0.5]), [0.5, 1.5, 2.5])


def test_compact_projection_by_hand_for_a_rotated_U():
    U = rot_z(30.0)  # columns (c, s, 0), (-s, c, 0), (0, 0, 1)
    c, s = np.sqrt(3) / 2, 0.5
    v = np.array([1.0, 2.0, 3.0])
    L = np.array([True, False, True])
    expect = np.array([c * 1 + s * 2, 0.0, 3.0])  # (u0 . v, masked, u2 . v)
    np.testing.assert_allclose(compact(v, U, L), expect, atol=1e-12)
    np.testing.assert_allclose(compact_norm(v, U, L), np.hypot(c + 2 * s, 3.0), atol=1e-12)
    full = compact(v, U, np.ones(3, bool))
    np.testing.assert_allclose(full, [c + 2 * s, -s + 2 * c, 3.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(full), np.linalg.norm(v))  # U is orthogonal
    # Batched, with a per-voxel U and L, and 0/1 masks accepted.
    Ub = np.stack([U, np.eye(3)])
    Lb = np.array([[1, 0, 1], [0, 1, 0]])
    vb = np.stack([v, v])
    np.testing.assert_allclose(compact(vb, Ub, Lb), [expect, [0.0, 2.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(compact_norm(vb, Ub, Lb), [np.linalg.norm(expect), 2.0], atol=1e-12)


def test_single_arguments_broadcast_over_a_batch():
    U = np.stack([np.eye(3), rot_z(90.0)])
    L = np.array([[True, True, False], [True, False, False]])
    out = compact([1.0, 0.0, 0.0], U, L)  # one vector for both voxels
    np.testing.assert_allclose(out, [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], atol=1e-12)
    assert np.ndim(compact_norm([1.0, 0.0, 0.0], np.eye(3), [True, True, True])) == 0


def test_bias_label_just_above_and_below_the_threshold():
    U = np.eye(3)
    L = np.array([True, False, True])
    t_true = np.zeros(3)
    # The masked axis carries 1 m of error that must not count.
    below = np.array([0.03, 1.0, 0.039])  # |(0.03, 0.039)| = 0.04920
    above = np.array([0.03, 1.0, 0.041])  # |(0.03, 0.041)| = 0.05080
    assert not bias_label(below, t_true, U, L)
    assert bias_label(above, t_true, U, L)
    labels = bias_label(np.stack([below, above]), t_true, U, L)
    np.testing.assert_array_equal(labels, [False, True])
    assert labels.dtype == np.bool_
    # Strict inequality, a custom threshold, and an error measured against a non-zero truth.
    assert not bias_label([0.05, 0.0, 0.0], [0.0, 0.0, 0.0], U, [True] * 3)
    assert bias_label([0.05, 0.0, 0.0], [0.0, 0.0, 0.0], U, [True] * 3, threshold_m=0.049)
    assert not bias_label([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], U, [True] * 3)
    # Rotated U: error (0.04, 0.04, 0) lies along u0 of rot_z(45) with length 0.0566.
    R = rot_z(45.0)
    err = np.array([0.04, 0.04, 0.0])
    assert bias_label(err, np.zeros(3), R, [True, False, False])
    assert not bias_label(err, np.zeros(3), R, [False, True, True])


def test_monitor_statistic_is_the_compact_disagreement():
    U = rot_z(30.0)
    L = np.array([[True, False, True]])
    x_dnn = np.array([[1.0, 2.0, 3.0]])
    d2d_full = np.array([[0.0, 0.0, 1.0]])
    c, s = np.sqrt(3) / 2, 0.5
    np.testing.assert_allclose(monitor_statistic(x_dnn, d2d_full, U, L), [np.hypot(c + 2 * s, 2.0)], atol=1e-12)


def test_nan_inputs_give_nan_norms_and_false_labels():
    v = np.array([[np.nan, 0.0, 0.0], [0.1, 0.0, 0.0]])
    assert np.isnan(compact_norm(v, np.eye(3), [True] * 3)[0])
    np.testing.assert_array_equal(bias_label(v, np.zeros(3), np.eye(3), [True] * 3), [False, True])


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: compact(np.zeros((4, 2)), np.eye(3), [True] * 3), "v"),
        (lambda: compact(np.zeros(3), np.eye(2), [True] * 3), "U"),
        (lambda: compact(np.zeros(3), np.eye(3), [True, False]), "L"),
        (lambda: compact(np.zeros(3), np.eye(3), [2, 0, 1]), "L"),
        (lambda: compact(np.zeros((4, 3)), np.zeros((5, 3, 3)), [True] * 3), "v has 4, U has 5"),
        (lambda: d2d_estimate(np.zeros((2, 3)), np.zeros((3, 3))), "mean_new"),
        (lambda: d2d_estimate(np.zeros(4), np.zeros(3)), "mean_ref"),
        (lambda: bias_label(np.zeros(3), np.zeros(2), np.eye(3), [True] * 3), "t_true"),
        (lambda: bias_label(np.zeros(3), np.zeros(3), np.eye(3), [True] * 3, threshold_m=-1), "threshold_m"),
        (lambda: monitor_statistic(np.zeros((3, 3, 3)), np.zeros(3), np.eye(3), [True] * 3), "x_dnn"),
    ],
)
def test_bad_shapes_raise_errors_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_module_exports():
    assert set(d2d.__all__) >= {"d2d_estimate", "compact", "compact_norm", "bias_label", "monitor_statistic"}
