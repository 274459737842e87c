"""The consensus moving-voxel detector (voxbench.scan.moving) on frames whose answer is known by hand."""

from pathlib import Path

import numpy as np
import pytest

from voxbench.scan.moving import (
    ConsensusFilter,
    consensus_fit,
    frame_consensus_scores,
    moving_detection_metrics,
    moving_point_iou,
)


def _frame(n=400, seed=0, rotvec=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0), noise_m=0.0):
    """n voxels with random eigen frames and every axis compact; the votes are the motion ``w x m + t`` exactly (plus
    ``noise_m`` of Gaussian noise)."""
    rng = np.random.default_rng(seed)
    mean_new = rng.uniform(-30, 30, (n, 3))
    U = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    L = np.ones((n, 3), dtype=bool)
    motion = np.cross(np.asarray(rotvec), mean_new) + np.asarray(translation)
    mean_ref = mean_new + motion + noise_m * rng.normal(size=(n, 3))
    return mean_ref, mean_new, U, L


def test_the_fit_recovers_a_small_rigid_motion_that_every_voxel_votes_for():
    mean_ref, mean_new, U, L = _frame(rotvec=(0.0, 0.0, np.radians(0.5)), translation=(0.2, -0.1, 0.05))
    fit = consensus_fit(mean_ref, mean_new, U, L)
    assert fit.translation == pytest.approx([0.2, -0.1, 0.05], abs=1e-9)
    assert fit.rotvec == pytest.approx([0.0, 0.0, np.radians(0.5)], abs=1e-12)
    assert fit.residual_m.max() < 1e-9 and fit.scale_m == 0.02  # the floor: every vote agrees


def test_one_vote_per_voxel_a_tenth_that_moved_a_metre_does_not_move_the_fit():
    mean_ref, mean_new, U, L = _frame(translation=(0.2, 0.0, 0.0), noise_m=0.005)
    mover = np.arange(0, 400, 10)  # 40 voxels on a car that moved 1 m forward between the scans
    mean_ref[mover, 0] += 1.0
    fit = consensus_fit(mean_ref, mean_new, U, L)
    assert fit.translation == pytest.approx([0.2, 0.0, 0.0], abs=3e-3)  # least squares would be pulled 10 cm
    assert np.all(fit.residual_m[mover] > 0.9) and np.median(np.delete(fit.residual_m, mover)) < 0.02
    assert fit.weight[mover].max() < 0.01
    plain = np.linalg.lstsq(np.tile(np.eye(3), (400, 1)), (mean_ref - mean_new).reshape(-1), rcond=None)[0]
    assert plain[0] == pytest.approx(0.3, abs=3e-3)  # the same votes averaged: pulled by the car


def test_a_voxel_votes_only_on_its_compact_axes():
    mean_ref, mean_new, U, L = _frame(n=200, translation=(0.1, 0.0, 0.0))
    U[:] = np.eye(3)
    L[:] = [False, False, True]  # every voxel compact in z only: the forward motion is not in the votes
    mean_ref[:5, 0] += 2.0  # nor is a forward mover: nothing to see
    fit = consensus_fit(mean_ref, mean_new, U, L)
    assert fit.residual_m.max() < 1e-9 and abs(fit.translation[2]) < 1e-12
    L[7] = False  # a voxel without a compact axis votes nothing
    fit = consensus_fit(mean_ref, mean_new, U, L)
    assert fit.residual_m[7] == 0 and fit.weight[7] == 0
    with pytest.raises(ValueError, match="U has shape"):
        consensus_fit(mean_ref, mean_new, U[:3], L)


def test_frames_are_fitted_apart():
    a = _frame(n=100, seed=1, translation=(0.3, 0.0, 0.0))
    b = _frame(n=100, seed=2, translation=(-0.3, 0.0, 0.0))

    order = np.random.default_rng(3).permutation(200)  # the two frames' tasks interleaved

    class Batch:
        mean_ref, mean_new, U, L = (np.concatenate([x, y])[order] for x, y in zip(a, b))

    scores = frame_consensus_scores(Batch, np.repeat([9, 4], 100)[order])
    assert scores.max() < 1e-9  # each frame's own motion, not their average
    mixed = frame_consensus_scores(Batch, np.zeros(200, dtype=int))
    assert np.median(mixed) > 0.05  # one fit of both frames: half the voxels disagree by 60 cm
    assert frame_consensus_scores(Batch, np.zeros(0, dtype=int)).shape == (0,)


def test_moving_point_iou_by_hand():
    # flagged: voxel 0 (10 returns, all moving: TP 10) and voxel 2 (10 returns, none moving: FP 10);
    # voxel 1 (half of its 10 returns moving) is missed: FN 5. IoU = 10 / 25.
    assert moving_point_iou([True, False, True], [1.0, 0.5, 0.0], [10, 10, 10]) == pytest.approx(0.4)
    assert np.isnan(moving_point_iou([False], [0.0], [10]))


def test_moving_detection_metrics_of_a_perfect_and_of_a_blind_score():
    share = np.r_[np.ones(10), np.zeros(90)]
    n = np.full(100, 20)
    perfect = moving_detection_metrics(share + 0.01, share, n, threshold_m=0.5)
    assert perfect["auc"] == 1 and perfect["tpr_at_fpr_0.01"] == 1 and perfect["iou_at_threshold"] == 1
    assert perfect["false_alarm_rate_at_threshold"] == 0 and perfect["detection_rate_at_threshold"] == 1
    blind = moving_detection_metrics(np.zeros(100), share, n)
    assert blind["auc"] == 0.5


def test_the_consensus_filter_keeps_the_voxels_that_agree():
    from voxbench.scan.voxels import ScanVoxels

    mean_ref, mean_new, U, L = _frame(n=100, translation=(0.2, 0.0, 0.0))
    mean_ref[:3] += 0.5
    cov = np.tile(np.eye(3) * 0.01, (100, 1, 1))
    keep = ConsensusFilter(0.1)(ScanVoxels(mean_ref, cov, mean_new, cov, U, L), None)
    assert not keep[:3].any() and keep[3:].all()
    for bad in (0.0, -0.1, float("nan"), True, "0.1"):
        with pytest.raises(ValueError, match="threshold_m must be a positive length"):
            ConsensusFilter(bad)
    assert ConsensusFilter(0.1) == ConsensusFilter(0.1) and hash(ConsensusFilter(0.1)) == hash(ConsensusFilter(0.1))


def test_placement_scores_are_the_largest_compact_residual_by_hand():
    from voxbench.scan.moving import placement_scores

    U = np.tile(np.eye(3), (2, 1, 1))
    L = np.array([[True, False, True], [False, False, False]])
    d = np.array([[0.1, -0.5, -0.3], [1.0, 1.0, 1.0]])
    assert np.allclose(placement_scores(d, np.zeros((2, 3)), U, L), [0.3, 0.0])  # y ignored; no compact axis: 0


def test_the_weighted_roc_equals_the_metrics_of_the_repeated_voxels():
    from voxbench.scan.moving import _WeightedROC

    rng = np.random.default_rng(3)
    score = np.round(rng.normal(size=300), 1)  # ties
    share = np.clip(rng.uniform(-0.5, 1.2, size=300), 0, 1)
    label, n = share >= 0.5, rng.integers(1, 50, size=300).astype(float)
    w = rng.integers(0, 3, size=300)
    rep = np.repeat(np.arange(300), w)
    direct = moving_detection_metrics(score[rep], share[rep], n[rep])
    weighted = _WeightedROC(score, label, share, n).metrics(w)
    for key, value in weighted.items():
        assert value == pytest.approx(direct[key], abs=1e-12), key


def test_detection_rows_of_a_perfect_consensus_and_its_blind_floor():
    from voxbench.scan.moving import CONSENSUS_SCORE, PLACEMENT_SCORE, detection_rows

    # 10 frames of 100 voxels, all placed 0.3 m off along x; in each, 10 moving voxels 0.5 m further off along their
    # first axis. The consensus removes the common 0.3 m and sees only the movers; the floor (no fit) sees both.
    frames = []
    for f in range(10):
        mean_ref, mean_new, U, L = _frame(n=100, translation=(0.3, 0.0, 0.0), seed=f)
        mean_ref[:10] += 0.5 * U[:10, :, 0]  # the moving ones: 0.5 m more along their first axis
        frames.append((mean_ref, mean_new, U, L, np.full(100, f), np.r_[np.ones(10), np.zeros(90)]))
    tasks = {
        k: np.concatenate([fr[i] for fr in frames])
        for i, k in enumerate(("mean_ref", "mean_new", "U", "L", "frame", "moving_share"))
    }
    tasks["count_ref"] = tasks["count_new"] = np.full(1000, 20)
    rows = {r["score"]: r for r in detection_rows(tasks, n_resamples=50)}
    consensus, floor = rows[CONSENSUS_SCORE], rows[PLACEMENT_SCORE]
    assert consensus["auc"] == 1.0 and consensus["auc_low"] == 1.0 and consensus["tpr_at_fpr_0.01"] == 1.0
    assert consensus["frames"] == 10 and consensus["moving"] == 100
    # at the 5 % false-alarm threshold it flags the 100 movers and 45 of the 900 static voxels (same returns each)
    assert consensus["iou_at_fa_0.05"] == pytest.approx(100 / 145)
    assert floor["auc"] < consensus["auc"] and consensus["auc_minus_floor"] > 0
    with pytest.raises(ValueError, match="0 of 1000 voxels are moving"):
        detection_rows({**tasks, "moving_share": np.zeros(1000)})


def test_detection_rows_of_one_scan_pair_have_no_intervals():
    from voxbench.scan.moving import CONSENSUS_SCORE, detection_rows

    mean_ref, mean_new, U, L = _frame(n=100, translation=(0.3, 0.0, 0.0))
    mean_ref[:10] += 0.5 * U[:10, :, 0]
    tasks = dict(mean_ref=mean_ref, mean_new=mean_new, U=U, L=L, frame=np.zeros(100, dtype=int))
    tasks.update(moving_share=np.r_[np.ones(10), np.zeros(90)], count_ref=np.full(100, 20), count_new=np.full(100, 20))
    rows = {r["score"]: r for r in detection_rows(tasks)}
    consensus = rows[CONSENSUS_SCORE]
    assert consensus["auc"] == 1.0 and np.isnan(consensus["auc_low"]) and np.isnan(consensus["auc_minus_floor_low"])
    assert consensus["auc_minus_floor"] > 0


def test_extra_scores_are_rows_of_their_own_with_their_gain_over_the_floor():
    from voxbench.scan.moving import CONSENSUS_SCORE, PLACEMENT_SCORE, detection_rows

    frames = []
    for f in range(6):
        mean_ref, mean_new, U, L = _frame(n=50, translation=(0.3, 0.0, 0.0), seed=f)
        mean_ref[:5] += 0.5 * U[:5, :, 0]
        frames.append((mean_ref, mean_new, U, L, np.full(50, f), np.r_[np.ones(5), np.zeros(45)]))
    tasks = {
        k: np.concatenate([fr[i] for fr in frames])
        for i, k in enumerate(("mean_ref", "mean_new", "U", "L", "frame", "moving_share"))
    }
    tasks["count_ref"] = tasks["count_new"] = np.full(300, 20)
    blind = np.zeros(300)  # scores nothing: AUC 0.5, below the floor
    rows = {r["score"]: r for r in detection_rows(tasks, n_resamples=20, extra_scores={"blind": blind})}
    assert list(rows) == [CONSENSUS_SCORE, PLACEMENT_SCORE, "blind"]
    assert rows["blind"]["auc"] == 0.5 and rows["blind"]["auc_minus_floor"] < 0
    assert "auc_minus_floor" not in rows[PLACEMENT_SCORE]
    with pytest.raises(ValueError, match="score 'short'"):
        detection_rows(tasks, extra_scores={"short": np.zeros(3)})


def test_the_moving_task_of_a_city_scores_the_scan_track_beside_the_consensus(tmp_path):
    import re

    from voxbench.generate import generate
    from voxbench.leaderboard.table_ii import moving_detection
    from voxbench.recipes import load_recipe

    root = Path(__file__).resolve().parents[1]
    text = (root / "generators" / "city-mini.toml").read_text()
    for key, value in dict(train=0, val=0, test=2, shard_size=1, frames_per_sequence=2).items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    (tmp_path / "city.toml").write_text(text)
    generate(load_recipe(tmp_path / "city.toml"), tmp_path / "city.h5", progress=False)
    df = moving_detection(tmp_path / "city.h5", "test", [0, 1])
    assert df is not None, "the tiny city has moving voxels"
    scores = df["score"].tolist()
    assert [s for s in scores if "scan track" in s] == [
        "sigma2 (scan track's bias score)",
        "frame_solve (scan track's bias score)",
    ]
    assert np.isfinite(df["auc"]).all() and df.set_index("score").loc[scores[-1], "auc_minus_floor"] == pytest.approx(
        df.set_index("score").loc[scores[-1], "auc"] - df.set_index("score").loc[scores[1], "auc"], abs=1e-9
    )
