"""The scan-level benchmark (voxbench.scan.table) on a tiny forest recipe, and its summary on hand-made frames."""

import re
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from voxbench.scan.voxels import ScanVoxels
from voxbench.scan.covariance import pair_errors, solution_nees
from voxbench.scan.frames import register_scan_pair
from voxbench.scan.names import COLUMNS, D2D_KERNEL, D2D_NONE, D2D_ORACLE
from voxbench.regeneration import RegenerationError, StoredSplit, check_pair
from voxbench.scan.summary import missing_peers, summarize
from voxbench.scan.filters import oracle_filter, standard_filters
from voxbench.scan.table import run_scan_table

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """forest-mini on a small stretch of forest, a test split of 2 pairs, generated into a temporary folder."""
    from tiny_forest import generate_tiny_forest

    return generate_tiny_forest(
        tmp_path_factory.mktemp("scan-table"), train=0, val=0, test=2, shard_size=1, frames_per_sequence=2
    )


def test_two_frames_give_finite_errors_in_the_stated_columns_equal_to_a_direct_solve(tiny):
    from voxbench.tasks import scan_pair

    recipe, path = tiny
    df = run_scan_table(recipe, filters={D2D_NONE: None}, peers=("small_gicp-gicp",), dataset=path, progress=False)
    assert list(df.columns) == list(COLUMNS)
    assert len(df) == 4 and list(df["method"]) == [D2D_NONE, "small_gicp-gicp"] * 2
    assert df["frame"].tolist() == [0, 0, 1, 1] and df["regeneration_checked"].all()
    for col in ("forward_m", "lateral_m", "vertical_m", "translation_m", "rotation_rad", "ms"):
        assert np.isfinite(df[col].to_numpy(dtype=float)).all(), col
    d2d = df[df["method"] == D2D_NONE]
    assert (d2d["n_voxels"] > 100).all() and not d2d["failure"].any()
    assert np.isfinite(d2d[["nees_icet", "nees_sandwich"]].to_numpy(dtype=float)).all()
    assert df[df["kind"] == "peer"]["nees_icet"].isna().all()
    # the row is the solve of the regenerated pair from its T_init, scored against T_key_new
    pair = scan_pair(recipe, "test", 1)
    sol, err = register_scan_pair(pair, frame=1)
    row = d2d[d2d["frame"] == 1].iloc[0]
    assert row["forward_m"] == pytest.approx(err.forward_m, abs=1e-12)
    assert row["rotation_rad"] == pytest.approx(err.rotation_rad, abs=1e-12)
    assert row["nees_sandwich"] == pytest.approx(solution_nees(sol, pair.T_key_new, covariance="sandwich")[0])
    assert abs(row["forward_m"]) < 0.05  # converged from a 20 cm start


def test_a_subset_of_frames_and_the_cap(tiny):
    recipe, path = tiny
    df = run_scan_table(recipe, filters={D2D_NONE: None}, peers=(), frames=[1], dataset=path, progress=False)
    assert df["frame"].tolist() == [1]
    df = run_scan_table(recipe, filters={D2D_NONE: None}, peers=(), max_frames=1, dataset=path, progress=False)
    assert df["frame"].tolist() == [0]
    with pytest.raises(ValueError, match="unknown peer method 'gicp'"):
        run_scan_table(recipe, filters={}, peers=("gicp",), dataset=path, progress=False)


def test_the_regeneration_check_catches_a_tampered_frames_table(tiny, tmp_path):
    import h5py

    from voxbench.tasks import scan_pair

    recipe, path = tiny
    stored = StoredSplit.load(path, "test")
    pair = scan_pair(recipe, "test", 0)
    check_pair(pair, stored, min_points=recipe.grid.min_points)  # the stored frame itself passes
    stored.frames["T_world_new"] = stored.frames["T_world_new"].copy()
    stored.frames["T_world_new"][0, 0, 3] += 1e-6  # a micrometre along x
    with pytest.raises(
        RegenerationError, match=r"forest-mini-v3 \(.*tiny-forest\.h5\), split 'test', frame 0: .*T_key_new"
    ):
        check_pair(pair, stored, min_points=recipe.grid.min_points)
    # a file whose frame 1 was edited is refused by the table, naming the dataset and the frame
    bad = tmp_path / "tampered.h5"
    shutil.copy(path, bad)
    with h5py.File(bad, "r+") as f:
        f["test/frames/T_perturbation"][1, 1, 3] += 0.01
    with pytest.raises(RegenerationError, match=r"tampered\.h5\), split 'test', frame 1: .*T_init"):
        run_scan_table(recipe, filters={D2D_NONE: None}, peers=(), dataset=bad, progress=False)
    # the tasks are checked too: a voxel mean moved by a millimetre
    stored = StoredSplit.load(path, "test")
    stored.tasks["mean_new"][stored.rows_of[0][3], 2] += 1e-3
    with pytest.raises(RegenerationError, match="frame 0: the regenerated pair's mean_new differs by 0.001 m"):
        check_pair(pair, stored, min_points=recipe.grid.min_points)


def test_a_missing_peer_is_reported_not_raised(tiny, monkeypatch):
    recipe, path = tiny
    monkeypatch.setitem(sys.modules, "small_gicp", None)  # what an interpreter without the package sees
    df = run_scan_table(
        recipe, filters={D2D_NONE: None}, peers=("small_gicp-vgicp",), frames=[0], dataset=path, progress=False
    )
    assert df["method"].tolist() == [D2D_NONE]
    message = missing_peers(df)["small_gicp-vgicp"]
    assert "small-gicp" in message and 'pip install -e ".[peers]"' in message
    summary = summarize(df, n_resamples=50)
    note = summary.set_index("method").loc["small_gicp-vgicp"]
    assert note["frames"] == 0 and note["note"] == message and np.isnan(note["rms_forward_m"])


def test_a_missing_named_odometry_row_is_summarised_as_an_odometry():
    df = pd.DataFrame(columns=list(COLUMNS))
    df.attrs["missing_peers"] = {"kiss-icp-odometry (defaults)": "needs kiss-icp", "small_gicp-gicp (defaults)": "x"}
    kinds = summarize(df).set_index("method")["kind"]
    assert kinds["kiss-icp-odometry (defaults)"] == "odometry" and kinds["small_gicp-gicp (defaults)"] == "peer"


def test_oracle_filter_rejects_the_voxels_biased_at_the_placement_by_hand():
    # truth: the new sensor 0.1 m ahead of where the filter's voxels are placed (identity placement)
    T_key_new = np.eye(4)
    T_key_new[0, 3] = 0.1
    mean_ref = np.array([[5.0, 0, 0], [5.0, 2, 0], [5.0, 4, 0], [5.0, 6, 0]])
    d2d = np.array([[0.1, 0, 0], [0.2, 0, 0], [0.1, 0.04, 0], [0.3, 0, 0]])  # t_true is (0.1, 0, 0) for all
    L = np.array([[1, 1, 1], [1, 1, 1], [1, 1, 1], [0, 1, 1]], bool)  # the last voxel's x is ambiguous
    U = np.repeat(np.eye(3)[None], 4, axis=0)
    cov = np.repeat(0.01 * np.eye(3)[None], 4, axis=0)
    voxels = ScanVoxels(mean_ref, cov, mean_ref - d2d, cov, U, L)
    preliminary = SimpleNamespace(T_placement=np.eye(4))
    assert oracle_filter(T_key_new)(voxels, preliminary).tolist() == [True, False, True, True]
    assert oracle_filter(T_key_new, threshold_m=0.15)(voxels, preliminary).tolist() == [True, True, True, True]
    with pytest.raises(ValueError, match="no T_placement"):
        oracle_filter(T_key_new)(voxels, SimpleNamespace(T_placement=None))


def test_oracle_row_is_no_worse_than_no_rejection_and_reports_rejections(tiny):
    recipe, path = tiny
    df = run_scan_table(recipe, filters=standard_filters(), peers=(), dataset=path, progress=False)
    assert set(df["method"]) == {
        D2D_NONE,
        "D2D 2-sigma",
        "D2D 2-sigma @ iteration 2",
        "D2D 2-sigma @ iteration 4",
        "D2D ICET moving + 2-sigma",
        D2D_KERNEL,
        "D2D consensus",
        "D2D consensus + 2-sigma",
        "D2D consensus + Geman-McClure",
        D2D_ORACLE,
    }  # no DNN given: no DNN row (nor its consensus twin)
    early = df[df["method"] == "D2D 2-sigma @ iteration 2"]
    assert (early["n_rejected"] >= 0).all() and np.isfinite(early["forward_m"]).all()
    kernel = df[df["method"] == D2D_KERNEL]
    assert (kernel["n_rejected"] == 0).all() and np.isfinite(kernel["forward_m"]).all()
    # the consensus rows: only the pre-filter's rejections (alone), those and 2-sigma's after
    alone, both = (df[df["method"] == m].set_index("frame") for m in ("D2D consensus", "D2D consensus + 2-sigma"))
    assert (alone["n_rejected"] == alone["n_pre_rejected"]).all() and (alone["n_pre_rejected"] > 0).all()
    assert (both["n_pre_rejected"] == alone["n_pre_rejected"]).all() and (
        both["n_rejected"] >= both["n_pre_rejected"]
    ).all()
    assert (df.loc[df["method"] == D2D_NONE, "n_pre_rejected"] == 0).all()
    oracle = df[df["method"] == D2D_ORACLE]
    assert (oracle["n_rejected"] > 0).all()
    summary = summarize(df, n_resamples=100).set_index("method")
    assert summary.loc[D2D_ORACLE, "rms_forward_m"] <= summary.loc[D2D_NONE, "rms_forward_m"]


def _frames(values: dict) -> pd.DataFrame:
    n = len(next(iter(values.values())))
    base = {c: [np.nan] * n for c in COLUMNS}
    base.update(dataset=["d"] * n, compensation=["ego"] * n, method=["m"] * n, kind=["d2d"] * n, failure=[False] * n)
    base.update(values)
    return pd.DataFrame(base)


def test_summarize_gives_bootstrap_intervals_over_frames_by_hand():
    # two frames: forward errors 0 and 0.2 m. A resample draws (0, 0), (0, 0.2) or (0.2, 0.2), with
    # probabilities 1/4, 1/2, 1/4: RMS 0, 0.1414, 0.2, so the 95% interval is [0, 0.2] around sqrt(0.02)
    df = _frames(
        {
            "forward_m": [0.0, 0.2],
            "lateral_m": [0.0, 0.0],
            "vertical_m": [0.0, 0.0],
            "rotation_rad": [0.01, 0.01],
            "ms": [10.0, 30.0],
            "nees_icet": [2.0, 4.0],
            "nees_sandwich": [6.0, np.nan],
            "dof_sandwich": [6, np.nan],
        }
    )
    row = summarize(df, n_resamples=4000).iloc[0]
    assert row["frames"] == 2 and row["failures"] == 0
    assert row["rms_forward_m"] == pytest.approx(np.sqrt(0.02))
    assert (row["rms_forward_m_low"], row["rms_forward_m_high"]) == (0.0, pytest.approx(0.2))
    assert row["rms_translation_m"] == pytest.approx(np.sqrt(0.02))
    assert (row["rms_rotation_rad"], row["rms_rotation_rad_low"], row["rms_rotation_rad_high"]) == pytest.approx(
        (0.01,) * 3
    )
    assert (row["median_ms"], row["median_ms_low"], row["median_ms_high"]) == pytest.approx((20.0, 10.0, 30.0))
    assert (row["mean_nees_icet"], row["mean_nees_icet_low"], row["mean_nees_icet_high"]) == pytest.approx(
        (3.0, 2.0, 4.0)
    )
    # the NaN NEES (a failed frame) is left out of the mean, not counted as zero
    assert row["mean_nees_sandwich"] == 6.0 and row["nees_frames"] == 1


def test_bootstrap_frames_refuses_what_it_cannot_resample():
    from voxbench.evaluation import bootstrap_frames

    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="statistic must be one of"):
        bootstrap_frames([1.0, 2.0], "max", rng)
    with pytest.raises(ValueError, match="non-finite"):
        bootstrap_frames([1.0, np.nan], "mean", rng)
    with pytest.raises(ValueError, match="one value per frame"):
        bootstrap_frames(np.ones((3, 2)), "median", rng)
    same = [bootstrap_frames([0.0, 1.0, 3.0], "rms", np.random.default_rng(5), n_resamples=200) for _ in range(2)]
    assert same[0] == same[1]  # randomness only from the generator


def test_pair_errors_of_the_peer_rows_are_the_peers_pose_against_the_truth(tiny):
    from voxbench.scan import peers
    from voxbench.tasks import scan_pair

    recipe, path = tiny
    df = run_scan_table(recipe, filters={}, peers=("small_gicp-gicp",), frames=[0], dataset=path, progress=False)
    pair = scan_pair(recipe, "test", 0)
    res = peers.register_pair("small_gicp-gicp", pair.points_ref, pair.points_new, pair.T_init)
    assert df["forward_m"].item() == pytest.approx(pair_errors(res.T, pair.T_key_new).forward_m, abs=1e-9)


def test_kiss_icp_odometry_rows_are_its_relative_pose_over_each_pair(tiny):
    from voxbench.scan import peers
    from voxbench.tasks import scan_pair

    recipe, path = tiny
    df = run_scan_table(recipe, filters={}, peers=("kiss-icp-odometry",), dataset=path, progress=False)
    assert df["frame"].tolist() == [0, 1] and set(df["kind"]) == {"odometry"}
    pairs = [scan_pair(recipe, "test", i) for i in range(2)]
    scans = [pairs[0].points_ref, pairs[0].points_new, pairs[1].points_new]  # scans 0, 1, 2 of the sequence
    poses = peers.odometry("kiss-icp", scans, initial_motion=pairs[0].T_init)
    T = np.linalg.inv(poses[1]) @ poses[2]
    assert df["forward_m"].iloc[1] == pytest.approx(pair_errors(T, pairs[1].T_key_new).forward_m, abs=1e-9)
    assert np.isfinite(df["ms"]).all()


def test_odometry_runs_per_sequence_and_the_check_can_be_skipped(tiny, tmp_path, monkeypatch):
    from voxbench.scan import peers
    from voxbench.recipes import parse_recipe
    from voxbench.tasks import scan_pair

    recipe, _ = tiny
    text = re.sub(r"(?m)^frames_per_sequence = .*$", "frames_per_sequence = 1", recipe.text)
    one_each = parse_recipe(text, path="one-pair-sequences.toml")  # two sequences of one pair: no dataset made
    df = run_scan_table(one_each, filters={}, peers=("kiss-icp-odometry",), check_regeneration=False, progress=False)
    assert df["sequence"].tolist() == [0, 1] and not df["regeneration_checked"].any()
    pair = scan_pair(one_each, "test", 1)
    poses = peers.odometry("kiss-icp", [pair.points_ref, pair.points_new], initial_motion=pair.T_init)
    assert df["forward_m"].iloc[1] == pytest.approx(pair_errors(poses[1], pair.T_key_new).forward_m, abs=1e-9)
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path))  # an empty dataset folder
    with pytest.raises(FileNotFoundError, match="no dataset of one-pair-sequences.toml"):
        run_scan_table(one_each, filters={}, peers=(), progress=False)


def test_a_row_with_its_own_solver_options_is_that_solve(tiny):
    """``(factory, options)`` rows: ICET's moving-object rejection + 2-sigma equals the direct solve with them."""
    from voxbench.scan.filters import sigma2_filter
    from voxbench.scan.names import D2D_MOVING
    from voxbench.tasks import scan_pair

    recipe, path = tiny
    filters = standard_filters(bias_threshold_m=recipe.dataset.bias_threshold_m)
    assert isinstance(filters[D2D_MOVING], tuple) and filters[D2D_MOVING][1] == {"remove_moving": True}
    df = run_scan_table(
        recipe, filters={D2D_MOVING: filters[D2D_MOVING]}, peers=(), dataset=path, frames=[1], progress=False
    )
    pair = scan_pair(recipe, "test", 1)
    sol, err = register_scan_pair(
        pair,
        voxel_filter=sigma2_filter,
        remove_moving=True,
        frame=1,
        rng=np.random.default_rng(np.random.SeedSequence(0, spawn_key=(1,))),
    )
    assert df["forward_m"].iloc[0] == pytest.approx(err.forward_m, abs=1e-12)
    assert df["n_rejected"].iloc[0] == int(sol.rejected.sum())


def test_kiss_icps_own_pipeline_rows_run_on_the_split_exported_in_the_kitti_layout(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path))  # no stored dataset: nothing to check against
    pytest.importorskip("kiss_icp", reason='KISS-ICP is the peers extra: pip install -e ".[peers]"')
    from voxbench.scan.peers import KISS_PIPELINE_ROW
    from voxbench.scan.names import COLUMNS
    from voxbench.scan.table import scene_kiss_pipeline_rows

    df = scene_kiss_pipeline_rows(Path(__file__).parents[1] / "generators" / "forest-mini.toml", max_frames=2)
    assert list(df.columns) == list(COLUMNS) and list(df["frame"]) == [0, 1]
    assert set(df["method"]) == {KISS_PIPELINE_ROW} and set(df["kind"]) == {"odometry"}
    assert (df["translation_m"] < 0.10).all() and set(df["compensation"]) == {"ego"}


def test_workers_give_the_rows_of_one_process_in_its_order(tiny, monkeypatch):
    """Two worker processes, one pair per call (the sequence's odometry waiting on both), a plug-in's estimator
    as the DNN filter: every row and column equals the serial run's, the times apart."""
    pytest.importorskip("small_gicp", reason='small_gicp is the peers extra: pip install -e ".[peers]"')
    pytest.importorskip("kiss_icp", reason='KISS-ICP is the peers extra: pip install -e ".[peers]"')
    from voxbench import estimators
    from voxbench.scan.names import PEERS

    recipe, path = tiny
    monkeypatch.setattr("voxbench.scan.table.FRAMES_PER_CALL", 1)
    dnn = estimators.load("baselines/mean_d2d")  # an estimator from a folder: its module must reach the workers
    filters = standard_filters(dnn, bias_threshold_m=recipe.dataset.bias_threshold_m)
    kwargs = dict(filters=filters, dataset=path, kiss_pipeline=True, progress=False)
    serial = run_scan_table(recipe, workers=1, **kwargs)
    spread = run_scan_table(recipe, workers=2, **kwargs)
    assert len(serial) == 2 * (len(filters) + len(PEERS) + 1)
    assert serial["frame"].is_monotonic_increasing is False  # the odometry and pipeline rows follow the pairs'
    timeless = [c for c in COLUMNS if c != "ms"]
    pd.testing.assert_frame_equal(spread[timeless], serial[timeless], check_exact=True)
    assert np.isfinite(spread["ms"]).all() and spread.attrs["missing_peers"] == serial.attrs["missing_peers"] == {}


def test_workers_refuse_a_filter_that_cannot_reach_them_by_name(tiny):
    recipe, path = tiny
    with pytest.raises(ValueError, match="the filter 'mine' cannot be sent to a worker"):
        run_scan_table(recipe, filters={"mine": lambda pair: None}, peers=(), dataset=path, workers=2, progress=False)


def test_the_filters_also_run_at_the_early_iterations_with_the_same_test():
    from voxbench import estimators
    from voxbench.scan.names import D2D_DNN, D2D_SIGMA2, EARLY_FILTER_ITERATIONS, at_iteration

    dnn = estimators.load("baselines/mean_d2d")
    filters = standard_filters(dnn)
    assert EARLY_FILTER_ITERATIONS == (2, 4)
    for k in EARLY_FILTER_ITERATIONS:
        factory, options = filters[at_iteration(D2D_SIGMA2, k)]
        assert options == {"filter_iteration": k} and factory.voxel_filter is filters[D2D_SIGMA2].voxel_filter
        factory, options = filters[at_iteration(D2D_DNN, k)]
        assert options == {"filter_iteration": k} and factory.dnn is dnn
    assert at_iteration(D2D_DNN, 2) == "D2D 2-sigma + DNN @ iteration 2"
    assert set(standard_filters(early_iterations=())) == {
        D2D_NONE,
        D2D_SIGMA2,
        "D2D ICET moving + 2-sigma",
        D2D_KERNEL,
        "D2D consensus",
        "D2D consensus + 2-sigma",
        "D2D consensus + Geman-McClure",
        D2D_ORACLE,
    }


def test_the_consensus_rows_take_their_parts_settings():
    from voxbench import estimators
    from voxbench.scan.names import (
        CONSENSUS_OPTION,
        D2D_CONSENSUS,
        D2D_CONSENSUS_DNN,
        D2D_CONSENSUS_KERNEL,
        D2D_CONSENSUS_SIGMA2,
        D2D_DNN,
        D2D_SIGMA2,
    )

    dnn = estimators.load("baselines/mean_d2d")
    options = {
        D2D_CONSENSUS: {CONSENSUS_OPTION: 0.2},
        D2D_SIGMA2: {"filter_iteration": 2},
        D2D_DNN: {"filter_iteration": 4},
        D2D_KERNEL: {"kernel_scale_m": 0.1},
    }
    filters = standard_filters(dnn, options=options)
    assert filters[D2D_CONSENSUS] == (None, {CONSENSUS_OPTION: 0.2})
    factory, o = filters[D2D_CONSENSUS_SIGMA2]
    assert (
        o == {CONSENSUS_OPTION: 0.2, "filter_iteration": 2}
        and factory.voxel_filter is filters[D2D_SIGMA2][0].voxel_filter
    )
    factory, o = filters[D2D_CONSENSUS_DNN]
    assert o == {CONSENSUS_OPTION: 0.2, "filter_iteration": 4} and factory.dnn is dnn
    assert filters[D2D_CONSENSUS_KERNEL] == (
        None,
        {CONSENSUS_OPTION: 0.2, "robust_kernel": "geman-mcclure", "kernel_scale_m": 0.1},
    )
    assert standard_filters()[D2D_CONSENSUS] == (None, {CONSENSUS_OPTION: 0.1})  # the default threshold
    with pytest.raises(ValueError, match="tunable rows"):
        standard_filters(options={"D2D consensus + 2-sigma": {CONSENSUS_OPTION: 0.2}})


def test_the_floor_row_is_the_initial_estimate(tiny):
    from voxbench.scan.covariance import pair_errors
    from voxbench.scan.names import INIT_ROW
    from voxbench.tasks import scan_pair

    recipe, path = tiny
    df = run_scan_table(recipe, filters={D2D_NONE: None}, peers=(), dataset=path, floor=True, progress=False)
    floor = df[df["method"] == INIT_ROW]
    assert list(floor["kind"].unique()) == ["floor"] and len(floor) == df["frame"].nunique()
    pair = scan_pair(recipe, "test", int(floor["frame"].iloc[0]))
    assert floor["forward_m"].iloc[0] == pytest.approx(pair_errors(pair.T_init, pair.T_key_new).forward_m, abs=1e-12)
    assert INIT_ROW not in set(
        run_scan_table(recipe, filters={D2D_NONE: None}, peers=(), dataset=path, progress=False)["method"]
    )
