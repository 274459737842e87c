"""Tests of voxbench.evaluation against hand-computed answers: translation error, detection ROC, pose error, NEES."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from voxbench import evaluation as ev
from voxbench.evaluation import (
    Evaluator,
    GroupBins,
    bootstrap_rms_ratio,
    detection_metrics,
    evaluate_prediction,
    false_alarm_tradeoff,
    frame_error_table,
    group_metrics,
    nees,
    pose_errors,
    roc_table,
    sequence_metrics,
    tpr_at_fpr,
    trajectory_metrics,
    translation_error_table,
    translation_metrics,
)

# four voxels: errors e = prediction - truth, hand-picked
E = np.array([[0.03, 0.04, 0.0], [0.0, 0.0, 0.0], [-0.03, 0.0, 0.04], [0.0, 0.04, 0.0]])
T_TRUE_VOX = np.array([[1.0, 2.0, 3.0], [0.1, 0.0, 0.0], [0.0, -1.0, 0.5], [2.0, 2.0, 2.0]])
U_ID = np.repeat(np.eye(3)[None], 4, axis=0)
L4 = np.array([[True, False, False], [True, True, True], [False, False, True], [False, False, False]])


def test_translation_metrics_match_hand_computed_rms_median_p95():
    m = translation_metrics(T_TRUE_VOX + E, T_TRUE_VOX, U_ID, L4)
    assert m["n"] == 4
    assert m["rms_full_x_m"] == pytest.approx(np.sqrt((0.03**2 * 2) / 4))
    assert m["rms_full_y_m"] == pytest.approx(np.sqrt((0.04**2 * 2) / 4))
    assert m["rms_full_z_m"] == pytest.approx(0.02)
    assert m["rms_full_xy_m"] == pytest.approx(
        np.sqrt((0.05**2 + 0.03**2 + 0.04**2) / 4)
    )  # horizontal norms 0.05, 0, 0.03, 0.04
    assert m["rms_full_m"] == pytest.approx(np.sqrt((0.05**2 * 2 + 0.04**2) / 4))
    assert m["rms_full_m"] ** 2 == pytest.approx(
        m["rms_full_x_m"] ** 2 + m["rms_full_y_m"] ** 2 + m["rms_full_z_m"] ** 2
    )
    assert m["median_full_m"] == pytest.approx(0.045)  # norms 0, 0.04, 0.05, 0.05
    assert m["p95_full_m"] == pytest.approx(0.05)
    # compact: |L U^T e| = 0.03, 0, 0.04, 0
    assert m["rms_compact_m"] == pytest.approx(0.025)
    assert m["median_compact_m"] == pytest.approx(0.015)
    assert m["p95_compact_m"] == pytest.approx(0.04 - 0.15 * 0.01)  # between 0.03 and 0.04 at 2.85 of 3


def test_compact_error_uses_the_eigen_frame():
    U = np.array([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])  # u0 = y, u1 = -x
    table = translation_error_table(
        np.array([[0.03, 0.04, 0.0]]), np.zeros((1, 3)), U, np.array([[True, False, False]])
    )
    assert table["err_compact_0_m"].iloc[0] == pytest.approx(0.04)
    assert table["err_compact_1_m"].iloc[0] == 0.0
    assert table["err_compact_m"].iloc[0] == pytest.approx(0.04)
    assert table["err_full_m"].iloc[0] == pytest.approx(0.05)


def test_translation_inputs_are_checked_by_name():
    with pytest.raises(ValueError, match="'t_true' has shape"):
        translation_metrics(E, E[:, :2], U_ID, L4)
    with pytest.raises(ValueError, match="different lengths"):
        translation_metrics(E, E[:3], U_ID, L4)
    bad = E.copy()
    bad[1, 1] = np.nan
    with pytest.raises(ValueError, match="'translation' has non-finite values in 1 of 4"):
        translation_metrics(bad, E, U_ID, L4)


def make_meta() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "class_id": np.array([3, 3, 5, 5], dtype=np.int16),
            "range_m": np.array([5.0, 15.0, 15.0, 50.0], dtype=np.float32),
            "moving_share": np.array([0.0, 0.2, 0.0, 0.0], dtype=np.float32),
            "overlap": np.array([0.9, 0.5, 0.95, 0.7], dtype=np.float32),
            "foliage_share": np.array([0.0, 0.0, 0.6, 1.0], dtype=np.float32),
        }
    )


def test_group_metrics_is_a_tidy_table_per_grouping_and_level():
    score = np.array([0.1, 0.9, 0.2, 0.8])
    label = np.array([False, True, False, True])
    g = group_metrics(make_meta(), T_TRUE_VOX + E, T_TRUE_VOX, U_ID, L4, bias_score=score, bias_label=label)
    assert list(g.columns[:3]) == ["grouping", "level", "n"]
    assert set(g["grouping"]) == {
        "all",
        "class_id",
        "range_band_m",
        "moving_share>0",
        "overlap<0.8",
        "foliage_share>0.5",
    }
    row = lambda grouping, level: g[(g.grouping == grouping) & (g.level == level)].iloc[0]  # noqa: E731
    assert row("all", "all")["n"] == 4
    assert row("all", "all")["rms_full_m"] == pytest.approx(
        translation_metrics(T_TRUE_VOX + E, T_TRUE_VOX, U_ID, L4)["rms_full_m"]
    )
    # class 5 holds voxels 2 and 3: errors (-0.03, 0, 0.04) and (0, 0.04, 0)
    assert row("class_id", "5")["n"] == 2
    assert row("class_id", "5")["rms_full_x_m"] == pytest.approx(np.sqrt(0.03**2 / 2))
    assert row("class_id", "5")["auc"] == 1.0
    # range bands [0, 10), [10, 20), [40, inf): 1, 2, 1 voxels
    bands = g[g.grouping == "range_band_m"].set_index("level")["n"].to_dict()
    assert bands == {"[0.0, 10.0)": 1, "[10.0, 20.0)": 2, "[40.0, inf)": 1}
    assert row("moving_share>0", "True")["n"] == 1
    assert row("overlap<0.8", "True")["n"] == 2
    assert row("foliage_share>0.5", "True")["n_biased"] == 1
    assert np.isnan(row("moving_share>0", "True")["auc"])  # one class only: no AUC, no error


def test_group_metrics_bins_are_configurable_and_inputs_checked():
    g = group_metrics(make_meta(), bias_score=np.arange(4.0), bias_label=[0, 1, 0, 1], bins=GroupBins(overlap_lt=0.6))
    assert g[(g.grouping == "overlap<0.6") & (g.level == "True")]["n"].iloc[0] == 1
    assert "rms_full_m" not in g
    with pytest.raises(ValueError, match="meta has 3 rows"):
        group_metrics(make_meta().iloc[:3], bias_score=np.arange(4.0), bias_label=[0, 1, 0, 1])
    with pytest.raises(ValueError, match="give all of translation"):
        group_metrics(make_meta(), T_TRUE_VOX, T_TRUE_VOX)


def test_bootstrap_ratio_of_identical_classes_has_a_zero_width_interval():
    # every class has the same errors: every resample gives the same ratio, 2 / 1
    groups = np.repeat(np.arange(5), 3)
    a = np.tile([[0.2, 0.0], [0.0, 0.4], [0.2, 0.2]], (5, 1))
    r = bootstrap_rms_ratio(a, a / 2, groups, np.random.default_rng(0))
    assert r["ratio"] == pytest.approx(2.0) and r["low"] == pytest.approx(2.0) and r["high"] == pytest.approx(2.0)
    assert (r["n_groups"], r["n_resamples"], r["confidence"]) == (5, 2000, 0.95)


def test_bootstrap_ratio_of_two_classes_spans_the_single_class_ratios():
    # class 7: |e_a|^2 = 1 + 1, |e_b|^2 = 2 + 2 (ratio sqrt(1/2)); class 3: 9 and 1 (ratio 3).
    # Drawing 2 of 2 classes gives {7, 7} (p 1/4, ratio 0.707), {7, 3} (1/2, sqrt(11/5) = 1.483), {3, 3} (1/4, 3):
    # the 2.5 % and 97.5 % percentiles are the single-class ratios, and the point ratio is sqrt(11/5)
    a = np.array([1.0, -1.0, 3.0])
    b = np.array([np.sqrt(2.0), np.sqrt(2.0), 1.0])
    groups = np.array([7, 7, 3])
    r = bootstrap_rms_ratio(a, b, groups, np.random.default_rng(1), n_resamples=4000)
    assert r["ratio"] == pytest.approx(np.sqrt(11 / 5))
    assert r["low"] == pytest.approx(np.sqrt(0.5)) and r["high"] == pytest.approx(3.0)
    narrow = bootstrap_rms_ratio(a, b, groups, np.random.default_rng(1), n_resamples=4000, confidence=0.4)
    assert narrow["low"] == narrow["high"] == pytest.approx(np.sqrt(11 / 5))  # the middle half is {7, 3}
    # seeded: the same generator state gives the same interval
    again = bootstrap_rms_ratio(a, b, groups, np.random.default_rng(1), n_resamples=4000, confidence=0.4)
    assert again == narrow


def test_bootstrap_ratio_inputs_are_checked():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="at least 2 groups"):
        bootstrap_rms_ratio(np.ones(3), np.ones(3), np.zeros(3), rng)
    with pytest.raises(ValueError, match="different lengths"):
        bootstrap_rms_ratio(np.ones(3), np.ones(2), np.arange(3), rng)
    with pytest.raises(ValueError, match="errors_b are all zero"):
        bootstrap_rms_ratio(np.ones(3), np.zeros(3), np.arange(3), rng)
    with pytest.raises(ValueError, match="'errors_a' has non-finite"):
        bootstrap_rms_ratio(np.array([1.0, np.nan]), np.ones(2), np.arange(2), rng)


def test_perfect_score_gives_auc_one_and_no_missed_detections():
    label = np.array([False] * 50 + [True] * 50)
    m = detection_metrics(label.astype(float), label)
    assert m["auc"] == 1.0 and m["ap"] == 1.0
    assert m["tpr_at_fpr_0.01"] == 1.0 and m["tpr_at_fpr_0.05"] == 1.0
    assert m["missed_detection_at_fa_0.05"] == 0.0 and m["false_alarm_rate_at_fa_0.05"] == 0.0
    assert m["n"] == 100 and m["n_biased"] == 50


def test_tpr_and_threshold_at_five_percent_false_alarms_on_a_constructed_case():
    neg = np.arange(100) / 100.0  # 0.00 .. 0.99: 5 of them are >= 0.95
    pos = np.array([2.0] * 8 + [0.945] * 2 + [0.3] * 10)
    score = np.r_[neg, pos]
    label = np.r_[np.zeros(100, bool), np.ones(20, bool)]
    m = detection_metrics(score, label)
    assert m["tpr_at_fpr_0.05"] == pytest.approx(0.5)  # 10 of 20 positives score >= 0.945
    assert m["tpr_at_fpr_0.01"] == pytest.approx(0.4)  # only the 8 at 2.0 beat the top negative
    assert m["threshold_at_fa_0.05"] == pytest.approx(0.945)
    assert m["false_alarm_rate_at_fa_0.05"] == pytest.approx(0.05)
    assert m["missed_detection_at_fa_0.05"] == pytest.approx(0.5)
    t = false_alarm_tradeoff(score, label, 0.05)
    assert np.mean(neg >= t["threshold"]) == pytest.approx(t["false_alarm_rate"])
    assert np.mean(pos < t["threshold"]) == pytest.approx(t["missed_detection_rate"])


def test_tpr_at_fpr_interpolates_along_a_tied_segment():
    # the tie at 0.5 makes a diagonal ROC segment from (0, 0.5) to (0.25, 1.0)
    score = np.array([0.1, 0.2, 0.3, 0.5, 0.5, 0.7])
    label = np.array([False, False, False, False, True, True])
    roc = roc_table(score, label)
    assert tpr_at_fpr(roc.fpr, roc.tpr, 0.05) == pytest.approx(0.6)
    assert tpr_at_fpr(roc.fpr, roc.tpr, 0.01) == pytest.approx(0.52)
    m = detection_metrics(score, label)
    assert m["auc"] == pytest.approx(7.5 / 8)  # 0.7 beats 4, 0.5 beats 3 and ties 1
    assert m["tpr_at_fpr_0.05"] == pytest.approx(0.6)
    assert np.isinf(roc.threshold.iloc[0]) and roc.fpr.iloc[-1] == 1.0
    assert np.allclose(roc.missed, 1 - roc.tpr)
    # vertical segments take their top: at fpr 0 the 0.7 positive is already found
    assert tpr_at_fpr([0.0, 0.0, 0.5, 1.0], [0.0, 0.5, 0.5, 1.0], 0.0) == 0.5


def test_one_class_raises_a_clear_error_with_counts():
    with pytest.raises(ValueError, match=r"2 biased \(True\) and 0 unbiased \(False\)"):
        detection_metrics([0.1, 0.2], [True, True])
    with pytest.raises(ValueError, match=r"0 biased \(True\) and 3 unbiased \(False\)"):
        Evaluator("detection").eval({"bias_score": [0.1, 0.2, 0.3], "bias_label": [False] * 3})


def rot(rotvec) -> np.ndarray:
    return Rotation.from_rotvec(rotvec).as_matrix()


def poses(R, t) -> np.ndarray:
    T = np.repeat(np.eye(4)[None], len(t), axis=0)
    T[:, :3, :3], T[:, :3, 3] = R, t
    return T


def test_pose_errors_forward_rms_and_rotation_angle_by_hand():
    R_true = rot([[0.0, 0.0, 0.3], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    t_true = np.array([[1.0, 0.0, 0.0], [0.5, 0.2, 0.0], [2.0, 0.0, 0.1]])
    d = np.array([[0.1, 0.0, 0.0], [-0.2, 0.0, 0.0], [0.0, 0.03, 0.04]])
    R_err = rot([[0.0, 0.0, 0.01], [0.0, 0.0, 0.0], [0.0, 0.02, 0.0]])
    T_est, T_true = poses(R_err @ R_true, t_true + d), poses(R_true, t_true)
    e = pose_errors(T_est, T_true)
    assert np.allclose(e[:, :3], d) and np.allclose(e[:, 3:], [[0, 0, 0.01], [0, 0, 0], [0, 0.02, 0]])
    m = trajectory_metrics(T_est, T_true)
    assert m["rms_forward_m"] == pytest.approx(np.sqrt((0.01 + 0.04) / 3))
    assert m["mean_abs_forward_m"] == pytest.approx(0.1)
    assert m["rms_translation_m"] == pytest.approx(np.sqrt((0.01 + 0.04 + 0.0025) / 3))
    assert m["median_translation_m"] == pytest.approx(0.1)
    assert m["rms_rotation_rad"] == pytest.approx(np.sqrt((0.01**2 + 0.02**2) / 3))
    table = frame_error_table(T_est, T_true)
    assert np.allclose(table["rotation_err_rad"], [0.01, 0.0, 0.02])
    assert "nees" not in table


def test_nees_by_hand_and_on_a_rank_deficient_covariance():
    P = np.diag([0.01**2, 0.02**2, 1.0, 1.0, 1.0, 1.0])[None]
    n, dof = nees(np.array([[0.02, 0.02, 0, 0, 0, 0]]), P)
    assert n[0] == pytest.approx(4.0 + 1.0) and dof[0] == 6
    n, dof = nees(np.array([[1.0, 1.0, 5.0]]), np.diag([1.0, 4.0, 0.0])[None])
    assert n[0] == pytest.approx(1.25) and dof[0] == 2  # the unpredicted axis is left out


def test_monte_carlo_nees_is_near_the_degrees_of_freedom_and_two_sigma_share_near_95_percent():
    rng = np.random.default_rng(0)
    F = 4000
    A = rng.normal(size=(F, 6, 6)) * np.r_[0.02, 0.02, 0.01, 0.001, 0.001, 0.002]
    P = A @ np.transpose(A, (0, 2, 1)) + 1e-8 * np.eye(6)
    e = np.einsum("fij,fj->fi", np.linalg.cholesky(P), rng.normal(size=(F, 6)))
    R_true = rot(rng.normal(scale=0.1, size=(F, 3)))
    t_true = rng.normal(size=(F, 3))
    T_true = poses(R_true, t_true)
    T_est = poses(rot(e[:, 3:]) @ R_true, t_true + e[:, :3])
    m = Evaluator("registration").eval({"T_est": T_est, "T_true": T_true, "covariance": P})
    assert m["mean_nees_dof"] == 6 and m["mean_nees_translation_dof"] == 3
    assert m["mean_nees"] == pytest.approx(6.0, abs=0.25)  # sd of the mean: sqrt(12 / 4000) = 0.055
    assert m["mean_nees_translation"] == pytest.approx(3.0, abs=0.2)
    assert m["share_within_bound_x"] == pytest.approx(0.9545, abs=0.015)
    assert m["share_within_bound"] == pytest.approx(0.9545, abs=0.015)
    # an over-confident covariance (4x too small) is caught
    m_bad = trajectory_metrics(T_est, T_true, P / 4)
    assert m_bad["mean_nees"] == pytest.approx(24.0, rel=0.05) and m_bad["share_within_bound_x"] < 0.8


def test_sequence_metrics_has_one_row_per_sequence_and_all():
    T_true = poses(rot(np.zeros((4, 3))), np.zeros((4, 3)))
    T_est = poses(rot(np.zeros((4, 3))), np.array([[0.1, 0, 0], [0.1, 0, 0], [0.3, 0, 0], [0.0, 0, 0]]))
    s = sequence_metrics(T_est, T_true, np.array([0, 0, 1, 1]))
    assert list(s["sequence"]) == ["0", "1", "all"]
    assert s["rms_forward_m"].tolist() == pytest.approx([0.1, np.sqrt(0.09 / 2), np.sqrt(0.11 / 4)])


def test_evaluator_states_its_input_and_names_missing_keys():
    ev = Evaluator("translation")
    assert "'t_true': (B, 3)" in ev.expected_input_format
    with pytest.raises(ValueError, match=r"missing keys \['U', 'L'\]"):
        ev.eval({"translation": E, "t_true": E})
    with pytest.raises(ValueError, match="unknown task 'roc'"):
        Evaluator("roc")
    out = ev.eval({"translation": T_TRUE_VOX + E, "t_true": T_TRUE_VOX, "U": U_ID, "L": L4})
    assert out == translation_metrics(T_TRUE_VOX + E, T_TRUE_VOX, U_ID, L4)
    assert all(isinstance(v, (int, float)) for v in out.values())


def test_evaluate_prediction_scores_what_the_estimator_predicts():
    truth = {"t_true": T_TRUE_VOX, "U": U_ID, "L": L4, "bias_label": np.array([False, True, False, True])}
    both = evaluate_prediction(
        SimpleNamespace(translation=T_TRUE_VOX + E, bias_score=np.array([0.0, 1.0, 0.0, 1.0])), truth
    )
    assert both["auc"] == 1.0 and both["rms_full_z_m"] == pytest.approx(0.02)
    only_score = evaluate_prediction(
        SimpleNamespace(translation=None, bias_score=np.array([1.0, 0.0, 1.0, 0.0])), truth
    )
    assert only_score["auc"] == 0.0 and "rms_full_m" not in only_score
    with pytest.raises(ValueError, match="neither translation nor bias_score"):
        evaluate_prediction(SimpleNamespace(translation=None, bias_score=None), truth)


# --------------------------------------------------------------------------------------
# gains over the floor: paired AUC differences, per band
# --------------------------------------------------------------------------------------


def test_auc_difference_is_sklearns_and_its_interval_resamples_groups_for_both_detectors_alike():
    from sklearn.metrics import roc_auc_score

    rng = np.random.default_rng(1)
    n = 3000
    y = rng.random(n) < 0.2
    a, b = y + rng.normal(0, 1, n), y + rng.normal(0, 2, n)
    b[:200] = 0.25  # ties count one half
    g = rng.integers(0, 40, n)
    r = ev.bootstrap_auc_difference(a, b, y, g, np.random.default_rng(0), n_resamples=500)
    assert r["auc_a"] == pytest.approx(roc_auc_score(y, a), abs=1e-12)
    assert r["auc_b"] == pytest.approx(roc_auc_score(y, b), abs=1e-12)
    assert r["low"] < r["difference"] < r["high"] and r["n_groups"] == 40
    # the same detector twice: every resample's difference is exactly 0
    same = ev.bootstrap_auc_difference(a, a, y, g, np.random.default_rng(0), n_resamples=50)
    assert same["difference"] == same["low"] == same["high"] == 0.0
    # a resample is the groups drawn with replacement: a group drawn twice counts its tasks twice
    draws = np.random.default_rng(0).multinomial(40, np.full(40, 1 / 40), size=1)[0]
    w = draws[np.unique(g, return_inverse=True)[1]]
    first = ev.bootstrap_auc_difference(a, b, y, g, np.random.default_rng(0), n_resamples=1)
    expect = roc_auc_score(y, a, sample_weight=w) - roc_auc_score(y, b, sample_weight=w)
    assert first["low"] == pytest.approx(expect, abs=1e-12)


def test_auc_difference_refuses_one_class_or_one_group():
    y = np.array([True, False, True, False])
    with pytest.raises(ValueError, match="one class"):
        ev.bootstrap_auc_difference(np.ones(4), np.ones(4), np.ones(4, bool), [0, 0, 1, 1], np.random.default_rng(0))
    with pytest.raises(ValueError, match="at least 2 groups"):
        ev.bootstrap_auc_difference(np.arange(4.0), np.ones(4), y, [0, 0, 0, 0], np.random.default_rng(0))


def test_band_scores_put_each_row_against_the_floor_in_each_placement_band():
    from voxbench.estimators import Prediction
    from voxbench.leaderboard.scoring import band_scores

    rng = np.random.default_rng(0)
    frames = np.repeat(np.arange(12), 50)
    sigma = np.repeat(np.r_[np.full(4, 0.01), np.full(4, 0.05), np.full(4, 0.15)], 50)
    n = len(frames)
    t_true = rng.normal(size=(n, 3)) * sigma[:, None]
    d2d = t_true + rng.normal(size=(n, 3)) * 0.01
    d2d[::7] += 0.2  # biased voxels
    U, L = np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.ones((n, 3), bool)
    label = np.linalg.norm(d2d - t_true, axis=1) > 0.05
    truth = {
        "t_true": t_true,
        "U": U,
        "L": L,
        "bias_label": label,
        "frame": frames,
        "class_id": np.zeros(n, int),
        "placement_sigma_m": sigma,
        "d2d_full": d2d,
    }
    exact = t_true + rng.normal(size=(n, 3)) * 0.001
    preds = {
        "zero": Prediction(translation=np.zeros((n, 3)), bias_score=np.linalg.norm(d2d, axis=1)),
        "pointnet": Prediction(translation=exact),
        "hybrid_filter": Prediction(bias_score=np.linalg.norm(d2d - exact, axis=1)),
    }
    out = band_scores(preds, truth, np.random.default_rng(0), n_resamples=200)
    assert list(out) == ["all", "converged", "middle", "far"]
    far = out["far"]
    assert far["n"] == 200 and far["groups"] == 4
    # the floor's RMS is the truth's; the near-exact estimator clears it by a wide margin, most in the far band
    rms_truth = np.sqrt(np.mean(np.sum(t_true[sigma == 0.15] ** 2, axis=1)))
    assert far["translation"]["zero"]["rms_compact_m"] == pytest.approx(rms_truth, rel=1e-12)
    assert far["gain"]["pointnet"]["low"] > out["converged"]["gain"]["pointnet"]["high"] > 1
    # the detector with an estimator beats the one without, where the truth is far from zero
    assert far["auc_gain"]["hybrid_filter"]["low"] > 0
    assert far["detection"]["zero"]["auc"] < far["detection"]["hybrid_filter"]["auc"] == 1.0


def _straight(n: int, step_m: float = 1.0, scale: float = 1.0) -> np.ndarray:
    """n poses along x, ``step_m`` apart, translations times ``scale``."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = scale * step_m * np.arange(n)
    return T


def test_odometry_errors_of_a_perfect_run_are_zero_and_a_short_path_has_no_kitti_segment():
    from voxbench.evaluation import odometry_errors

    e = odometry_errors(_straight(151), _straight(151))
    assert e["ape_rms_m"] == 0 and e["rpe_rms_m"] == 0 and e["rte_percent"] == 0
    # segments of 100 m start at scans 0, 10, ..., 40: from scan 50 on no scan lies more than 100 m further
    assert e["rte_segments"] == 5 and e["path_m"] == pytest.approx(150.0)
    short = odometry_errors(_straight(50), _straight(50))
    assert np.isnan(short["rte_percent"]) and short["rte_segments"] == 0


def test_odometry_errors_of_a_one_percent_scale_error_by_hand():
    from voxbench.evaluation import odometry_errors

    e = odometry_errors(_straight(151, scale=1.01), _straight(151))
    k = np.arange(151)
    assert e["ape_rms_m"] == pytest.approx(0.01 * np.sqrt(np.mean(k**2)))  # |0.01 k| at scan k
    assert e["rpe_rms_m"] == pytest.approx(0.01)  # every one-metre step 1 cm long
    # each segment ends at the first scan beyond 100 m, 101 m on: 1.01 m of error over 100 m
    assert e["rte_percent"] == pytest.approx(1.01)
    # re-expressed from their first poses: a trajectory that starts elsewhere has the same errors
    offset = np.eye(4)
    offset[:3, 3] = (5.0, -2.0, 1.0)
    assert odometry_errors(offset @ _straight(151, scale=1.01), _straight(151))["rte_percent"] == pytest.approx(1.01)


def test_odometry_summary_pools_sequences_as_the_definitions_do():
    from voxbench.scan.summary import odometry_summary

    rows = [
        {
            "dataset": "d",
            "method": "m",
            "sequence": 0,
            "scans": 3,
            "path_m": 2.0,
            "ape_rms_m": 0.3,
            "rpe_rms_m": 0.1,
            "rte_percent": np.nan,
            "rte_segments": 0,
            "rte_error_sum": 0.0,
        },
        {
            "dataset": "d",
            "method": "m",
            "sequence": 1,
            "scans": 5,
            "path_m": 120.0,
            "ape_rms_m": 0.5,
            "rpe_rms_m": 0.2,
            "rte_percent": 2.0,
            "rte_segments": 2,
            "rte_error_sum": 0.04,
        },
    ]
    (s,) = odometry_summary(rows).to_dict("records")
    assert s["sequences"] == 2 and s["scans"] == 8 and s["path_m"] == pytest.approx(122.0)
    assert s["ape_rms_m"] == pytest.approx(np.sqrt((3 * 0.09 + 5 * 0.25) / 8))
    assert s["rpe_rms_m"] == pytest.approx(np.sqrt((2 * 0.01 + 4 * 0.04) / 6))
    assert s["rte_percent"] == pytest.approx(2.0) and s["rte_segments"] == 2
    assert odometry_summary([]).empty
