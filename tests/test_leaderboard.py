"""The leaderboard end to end on tiny data, and submissions re-scored from their predictions."""

import json
import re
from types import SimpleNamespace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from voxbench.data import open_dataset
from voxbench.leaderboard import (
    SubmissionError,
    evaluate_submission,
    rescore_submission,
    rescore_submissions,
    run_leaderboard,
    table_i,
    trained_pointnet,
)

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


def _shrink(text: str, **values) -> str:
    for key, value in values.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    return text


@pytest.fixture(scope="module")
def tiny_recipes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recipes")
    objects = dict(train=24, val=12, test=12, shard_size=12)
    scenes = dict(train=2, val=2, test=2, shard_size=1, frames_per_sequence=2)
    control = dict(test=2, shard_size=1, frames_per_sequence=2)
    for name, values in (
        ("modelnet40-uniform-mini", objects),
        ("modelnet40-lidar-mini", objects),
        ("forest-mini", scenes),
        ("control-static-mini", control),
    ):
        text = _shrink((GENERATORS / f"{name}.toml").read_text(), **values)
        text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
        text = text.replace("length_m = 120.0,", "length_m = 60.0,")
        (folder / f"{name}.toml").write_text(text)
    return folder


@pytest.fixture(scope="module")
def quick_run(tiny_recipes, tmp_path_factory):
    import os

    data = tmp_path_factory.mktemp("data")
    old = os.environ.get("VOXBENCH_DATA_DIR")
    os.environ["VOXBENCH_DATA_DIR"] = str(data)
    out = tmp_path_factory.mktemp("leaderboard")
    try:
        readme = run_leaderboard(
            quick=True,
            out=out,
            recipe_dir=tiny_recipes,
            progress=False,
            datasets=("modelnet40-uniform", "modelnet40-lidar", "forest"),
        )
        yield readme, out, data
    finally:
        if old is None:
            os.environ.pop("VOXBENCH_DATA_DIR", None)
        else:
            os.environ["VOXBENCH_DATA_DIR"] = old


def test_quick_leaderboard_writes_tables_csv_and_plots(quick_run, tiny_recipes):
    readme, out, _ = quick_run
    text = readme.read_text()
    for heading in ("Table I analog", "Bias detection", "Table II analog", "Plots"):
        assert heading in text
    for plot in ("roc.png", "monitor-vs-error.png", "error-histograms.png", "flagged-forest-mini.png"):
        assert (out / "plots" / plot).stat().st_size > 10_000
    df = pd.read_csv(out / "results.csv")
    assert set(df["dataset"]) == {
        "modelnet40-uniform-mini",
        "modelnet40-lidar-mini",
        "forest-mini",
        "control-static-mini",
    }
    assert set(df[df.dataset == "control-static-mini"]["kind"]) == {"scan_table"}  # Table II only: a test split
    oracle = df[(df.estimator == "oracle") & (df.metric == "rms_full_m")]
    assert np.allclose(oracle["value"], 0.0)  # the ground truth has no error
    methods = set(df[(df.kind == "scan_table") & (df.dataset == "forest-mini")]["estimator"])
    # the rows follow the tuning chosen on forest-mini's val split (the quick run's two frames of each sequence)
    chosen = json.loads((out / "tuning" / "forest-mini.json").read_text())["chosen"]
    at = {row: chosen.get(row, {}).get("filter_iteration", 7) for row in ("D2D 2-sigma", "D2D 2-sigma + DNN")}
    expected = {
        "D2D no rejection",
        "D2D 2-sigma",
        "D2D 2-sigma + DNN",
        "D2D ICET moving + 2-sigma",
        "D2D Geman-McClure",
        "D2D consensus",
        "D2D consensus + 2-sigma",
        "D2D consensus + 2-sigma + DNN",
        "D2D consensus + Geman-McClure",
        "D2D oracle",
        "T_init (no registration)",  # the floor
        "small_gicp-gicp",
        "small_gicp-vgicp",
        "kiss-icp-odometry (first 10 frames)",  # two frames a sequence: all of them warm-up
        "KISS-ICP pipeline (exported sequence)",
    }
    assert "kiss-icp" not in methods  # KISS-ICP on one pair is not a Table II row
    assert methods == expected  # the ablation rows (@ iteration k, (defaults)) only with --ablations
    ablation = _table_rows(tiny_recipes, chosen, ablations=True)
    assert ablation - _table_rows(tiny_recipes, chosen, ablations=False) == {
        *(f"{row} @ iteration {k}" for row, own in at.items() for k in (2, 4, 7) if k != own),
        *(f"{peer} (defaults)" for peer in ("small_gicp-gicp", "small_gicp-vgicp") if peer in chosen),
    }
    control = set(df[(df.kind == "scan_table") & (df.dataset == "control-static-mini")]["estimator"])
    assert {"D2D no rejection", "D2D oracle", "small_gicp-gicp"} <= control
    assert (out / "plots" / "scan-table.png").stat().st_size > 10_000


def test_quick_table_ii_runs_on_the_regenerated_scan_pairs_with_the_peers_and_the_control(quick_run, tiny_recipes):
    from voxbench.scan.frames import register_scan_pair
    from voxbench.recipes import load_recipe
    from voxbench.tasks import scan_pair

    readme, out, _ = quick_run
    text = readme.read_text()
    frames = pd.read_csv(out / "scan_table.csv")
    assert set(frames["dataset"]) == {"forest-mini", "control-static-mini"}
    assert frames["regeneration_checked"].all() and set(frames["compensation"]) == {"ego"}
    # the no-rejection row of a frame is the re-binning solve of the regenerated pair
    _, err = register_scan_pair(scan_pair(load_recipe(tiny_recipes / "forest-mini.toml"), "test", 1), frame=1)
    row = frames[(frames.dataset == "forest-mini") & (frames.frame == 1) & (frames.method == "D2D no rejection")]
    assert row["forward_m"].item() == pytest.approx(err.forward_m, abs=1e-12)
    df = pd.read_csv(out / "results.csv")
    rms = df[(df.kind == "scan_table") & (df.metric == "rms_forward_m")]
    assert (rms["ci_low"] <= rms["value"] + 1e-12).all() and (rms["value"] <= rms["ci_high"] + 1e-12).all()
    for phrase in (
        "Table II analog: scan registration with voxel rejection, beside the peers",
        "motion compensation",
        "| ego ",
        "small_gicp-gicp",
        "kiss-icp-odometry",
        "mean NEES, sandwich",
        "**Control** (`voxbench/control-static-mini-v3`",
        "Table II's DNN filter: the hybrid filter of voxbench/forest-mini-v3's PointNet",
    ):
        assert phrase in text, phrase


def _table_rows(recipe_dir: Path, chosen: dict, *, ablations: bool) -> set:
    """The D2D and pair-peer row names Table II runs on forest-mini with the choices ``chosen``."""
    from voxbench.leaderboard.table_ii import _table
    from voxbench.recipes import load_recipe
    from voxbench.scan.tuning import Tuning

    tuning = Tuning("forest-mini", "", "", "val", 2, "rms_translation_m", chosen, pd.DataFrame())
    hybrid = SimpleNamespace(as_voxel_filter=lambda threshold_m=None: None)  # a DNN filter, never run here
    table = _table(load_recipe(recipe_dir / "forest-mini.toml"), Path("unused.h5"), hybrid, 2, tuning, ablations)
    return set(table["filters"]) | {p.name for p in table["peers"]}


def _dataset_file(data: Path, name: str) -> Path:
    """The file the quick run generated for a recipe name (whatever its version)."""
    (path,) = sorted((data / "voxbench").glob(f"{name}-v*.h5"))
    return path


def test_results_match_a_direct_computation(quick_run):
    _, out, data = quick_run
    df = pd.read_csv(out / "results.csv")
    with open_dataset(_dataset_file(data, "modelnet40-lidar-mini")) as ds:
        a = ds["test"].arrays(["d2d_full", "t_true"])
    rms = np.sqrt(np.mean(np.sum((a["d2d_full"] - a["t_true"]) ** 2, axis=1)))
    row = df[
        (df.dataset == "modelnet40-lidar-mini")
        & (df.kind == "translation")
        & (df.estimator == "mean_d2d")
        & (df.metric == "rms_full_m")
    ]
    assert row["value"].item() == pytest.approx(rms)
    band = df[(df.dataset == "modelnet40-lidar-mini") & (df.kind == "band:all") & (df.estimator == "mean_d2d")]
    assert band[band.metric == "rms_full_m"]["value"].item() == pytest.approx(rms)  # the band "all" is Table I


def test_submission_is_rescored_and_bad_ones_are_rejected_with_a_reason(quick_run, tmp_path):
    _, _, data = quick_run
    path = _dataset_file(data, "modelnet40-lidar-mini")
    record = evaluate_submission(str(GENERATORS.parent / "baselines" / "mean_d2d"), path, out=tmp_path / "good")
    datasets = {"modelnet40-lidar-mini": path}
    scored = rescore_submission(tmp_path / "good", datasets)
    assert scored["metrics"]["rms_full_m"] == pytest.approx(record["metrics"]["rms_full_m"])
    # a reported number is never trusted: editing it does not change the score
    edited = json.loads((tmp_path / "good" / "record.json").read_text())
    edited["metrics"]["rms_full_m"] = 0.0
    (tmp_path / "good" / "record.json").write_text(json.dumps(edited))
    assert rescore_submission(tmp_path / "good", datasets)["metrics"]["rms_full_m"] == pytest.approx(
        record["metrics"]["rms_full_m"]
    )
    # mismatched content hash
    (tmp_path / "stale").mkdir()
    stale = dict(edited, content_hash="0" * 64)
    (tmp_path / "stale" / "record.json").write_text(json.dumps(stale))
    (tmp_path / "stale" / "predictions.npz").write_bytes((tmp_path / "good" / "predictions.npz").read_bytes())
    with pytest.raises(SubmissionError, match="content hash"):
        rescore_submission(tmp_path / "stale", datasets)
    # wrong number of rows
    (tmp_path / "short").mkdir()
    (tmp_path / "short" / "record.json").write_text(json.dumps(edited))
    np.savez(tmp_path / "short" / "predictions.npz", translation=np.zeros((3, 3)))
    with pytest.raises(SubmissionError, match="3 rows"):
        rescore_submission(tmp_path / "short", datasets)
    accepted, rejected = rescore_submissions(tmp_path, datasets)
    assert [s["name"] for s in accepted] == [record["name"]]
    assert len(rejected) == 2 and all(r.startswith(("short", "stale")) for r in rejected)


def test_quick_run_trains_missing_checkpoints_keeps_them_with_a_card_and_loads_them_by_dataset(quick_run):
    readme, out, data = quick_run
    text = readme.read_text()
    checkpoints = out / "checkpoints" / "pointnet"
    for name in ("modelnet40-uniform-mini", "modelnet40-lidar-mini", "forest-mini"):
        card_path = checkpoints / name / "card-small.json"
        card = json.loads(card_path.read_text())
        with open_dataset(_dataset_file(data, name)) as ds:
            assert (card["dataset_id"], card["content_hash"]) == (ds.metadata["dataset_id"], ds.content_hash)
            assert f"trained here on {ds.metadata['dataset_id']} for 8 epochs" in text
            net, provenance = trained_pointnet(ds, checkpoints=checkpoints, train_missing=False)  # a second run
        assert net.trained and net.checkpoint == card_path and provenance.startswith("checkpoint `")
    assert "loaded back by dataset" in text


def test_without_train_missing_the_leaderboard_refuses_datasets_no_checkpoint_names(quick_run, tmp_path):
    from voxbench.estimators import CheckpointNotFound
    from voxbench.leaderboard import check_checkpoints

    _, _, data = quick_run
    paths = {name: _dataset_file(data, name) for name in ("modelnet40-lidar-mini", "forest-mini")}
    with pytest.raises(CheckpointNotFound) as info:
        check_checkpoints(paths, tmp_path / "empty")
    message = str(info.value)
    assert message.startswith("2 of 2 datasets have no PointNet checkpoint")
    for name, path in paths.items():
        with open_dataset(path) as ds:
            dataset_id = ds.metadata["dataset_id"]
            assert (
                f"voxbench train baselines/pointnet --data {dataset_id} --out baselines/pointnet/weights/{name}"
                in message
            )
            net, provenance = trained_pointnet(
                ds, checkpoints=tmp_path / "empty", train_missing=False, allow_untrained=True
            )
        assert not net.trained and provenance.startswith("**untrained**")


def test_quick_run_reports_axes_class_intervals_and_the_findings(quick_run):
    readme, out, _ = quick_run
    text = readme.read_text()
    df = pd.read_csv(out / "results.csv")
    xy = df[(df.metric == "rms_full_xy_m") & (df.estimator == "mean_d2d")]
    assert set(xy["dataset"]) == {"modelnet40-uniform-mini", "modelnet40-lidar-mini", "forest-mini"}
    ratios = df[df.kind == "class_bootstrap"]
    assert set(ratios["dataset"]) == {"modelnet40-uniform-mini", "modelnet40-lidar-mini"}  # object datasets only
    assert set(ratios["metric"]) == {"rms_ratio_norm", "rms_ratio_horizontal"}
    assert set(ratios["estimator"]) == {"mean_d2d_sampled / pointnet", "mean_d2d / pointnet"}
    assert (ratios["ci_low"] <= ratios["value"] + 1e-12).all() and (ratios["value"] <= ratios["ci_high"] + 1e-12).all()
    for dataset, d2d in (("modelnet40-lidar-mini", "mean_d2d_sampled"), ("modelnet40-uniform-mini", "mean_d2d")):
        rms = {
            e: df[
                (df.dataset == dataset) & (df.kind == "translation") & (df.estimator == e) & (df.metric == "rms_full_m")
            ]["value"].item()
            for e in (d2d, "pointnet")
        }
        row = ratios[
            (ratios.dataset == dataset)
            & (ratios.estimator == f"{d2d} / pointnet")
            & (ratios.metric == "rms_ratio_norm")
        ]
        assert row["value"].item() == pytest.approx(rms[d2d] / rms["pointnet"])
    for heading in (
        "RMS horizontal (x, y)",
        "RMS z",
        "D2D / PointNet on the object datasets",
        "Finding (a), on uniform samples",
        "Finding (b), on shadowed objects the DNN beats D2D",
    ):
        assert heading in text


def _object_results(family: str, low: float, high: float):
    from voxbench.leaderboard import DatasetResults, RATIO_AXES, RATIO_D2D

    r = DatasetResults("objects", "voxbench/objects-v0", "h", 10, 0.1, family=family)
    r.ratios = {
        (d, a): {
            "ratio": (low + high) / 2,
            "low": low,
            "high": high,
            "n_groups": 4,
            "n_resamples": 2000,
            "confidence": 0.95,
            "rms_d2d_m": 0.2,
            "rms_pointnet_m": 0.1,
        }
        for d in RATIO_D2D
        for a in RATIO_AXES
    }
    return r


def test_finding_sentences_are_decided_by_the_class_intervals():
    from voxbench.leaderboard import finding_sentences

    (b_holds,) = finding_sentences([_object_results("modelnet-lidar", 1.2, 1.5)])
    assert b_holds.startswith(
        "Finding (b), on shadowed objects the DNN beats D2D (paper: DNN 5.82 vs D2D 15.29 cm, "
        "D2D / DNN 2.63), on objects (4 classes)"
    )
    assert "1.35 (95% interval 1.20 - 1.50) on the norm error: **holds**" in b_holds and "does not hold" not in b_holds
    (b_fails,) = finding_sentences([_object_results("modelnet-lidar", 0.95, 1.5)])
    assert b_fails.count("**does not hold**") == 4 and "**holds**" not in b_fails
    (a_holds,) = finding_sentences([_object_results("modelnet-uniform", 0.95, 1.5)])  # D2D not clearly worse
    assert a_holds.startswith("Finding (a)") and a_holds.count("**holds**") == 4
    (a_fails,) = finding_sentences([_object_results("modelnet-uniform", 1.05, 1.5)])  # the DNN clearly better
    assert a_fails.count("**does not hold**") == 4
    assert finding_sentences([_object_results("scene", 1.2, 1.5)]) == []


def test_class_ratios_compare_d2d_and_pointnet_errors_on_the_norm_and_horizontally():
    from voxbench.estimators import Prediction
    from voxbench.leaderboard import class_ratios

    t = np.zeros((4, 3))
    net = Prediction(translation=np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.3]]))
    d2d = Prediction(translation=np.array([[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.2, 0.0, 0.0], [0.0, 0.2, 0.0]]))
    preds = {"pointnet": net, "mean_d2d": d2d, "mean_d2d_sampled": d2d}
    out = class_ratios(
        preds, {"t_true": t, "class_id": np.array([0, 0, 1, 1])}, np.random.default_rng(0), n_resamples=500
    )
    norm, horizontal = out[("mean_d2d", "norm")], out[("mean_d2d_sampled", "horizontal")]
    assert norm["ratio"] == pytest.approx(np.sqrt(0.16 / 0.12)) and norm["rms_pointnet_m"] == pytest.approx(
        np.sqrt(0.12 / 4)
    )
    assert horizontal["ratio"] == pytest.approx(np.sqrt(0.16 / 0.03))  # the z error of the network does not count
    # class 0 alone: ratio 2 on both; class 1 alone: sqrt(0.08 / 0.1) on the norm, sqrt(0.08 / 0.01) horizontally
    assert norm["low"] == pytest.approx(np.sqrt(0.8)) and norm["high"] == pytest.approx(2.0)
    assert horizontal["low"] == pytest.approx(2.0) and horizontal["high"] == pytest.approx(np.sqrt(8.0))


def test_table_i_axes_gives_norm_horizontal_and_per_axis_rms_per_dataset_and_estimator():
    from voxbench.evaluation import translation_metrics
    from voxbench.leaderboard import DatasetResults, table_i_axes

    e = np.array([[0.03, 0.04, 0.12], [0.0, 0.0, 0.0]])
    U, L = np.repeat(np.eye(3)[None], 2, axis=0), np.ones((2, 3), bool)
    r = DatasetResults("d", "voxbench/d-v0", "h", 2, 0.0)
    r.translation = {
        "mean_d2d": translation_metrics(e, np.zeros((2, 3)), U, L),
        "oracle": translation_metrics(np.zeros((2, 3)), np.zeros((2, 3)), U, L),
    }
    table = table_i_axes([r], []).set_index("estimator")
    row = table.loc["mean_d2d"]
    assert row["RMS norm"] == pytest.approx(100 * 0.13 / np.sqrt(2), abs=0.005)
    assert row["RMS horizontal (x, y)"] == pytest.approx(100 * 0.05 / np.sqrt(2), abs=0.005)
    assert row["RMS z"] == pytest.approx(100 * 0.12 / np.sqrt(2), abs=0.005)
    assert list(table.index) == ["mean_d2d", "oracle (not ranked)"] and table.loc["oracle (not ranked)", "RMS x"] == 0.0


def test_table_i_puts_the_oracle_apart():
    from voxbench.leaderboard import DatasetResults

    r = DatasetResults("d", "voxbench/d-v0", "h", 10, 0.1)
    r.translation = {"mean_d2d": {"rms_full_m": 0.1234}, "oracle": {"rms_full_m": 0.0}}
    table = table_i([r], [], "rms_full_m")
    assert table.loc["mean_d2d", "d"] == 12.34
    assert list(table.index)[-1] == "oracle (not ranked)"


def _scan_results(name: str, rows: list[dict], control: bool = False):
    from voxbench.leaderboard import ScanTableResults
    from voxbench.scan.summary import summarize

    summary = summarize(pd.DataFrame(rows))
    return ScanTableResults(name, f"voxbench/{name}-v1", "h", "ego", pd.DataFrame(rows), summary, control=control)


def _rows(method: str, forward, nees=(np.nan, np.nan), kind: str = "d2d") -> list[dict]:
    from voxbench.scan.names import COLUMNS

    return [
        {
            **{c: np.nan for c in COLUMNS},
            "dataset": "s",
            "compensation": "ego",
            "method": method,
            "kind": kind,
            "frame": i,
            "forward_m": f,
            "lateral_m": 0.0,
            "vertical_m": 0.0,
            "rotation_rad": 0.0,
            "ms": 10.0,
            "failure": False,
            "nees_icet": 10 * n,
            "nees_sandwich": n,
            "dof_sandwich": 6,
        }
        for i, (f, n) in enumerate(zip(forward, nees))
    ]


def test_table_ii_section_names_missing_peers_and_judges_the_controls_covariances():
    from voxbench.leaderboard import table_ii, table_ii_section

    rows = (
        _rows("D2D no rejection", [0.02, 0.04], (8.0, 10.0))
        + _rows("D2D oracle", [0.01, 0.01], (5.0, 7.0))
        + _rows("small_gicp-gicp", [0.02, 0.02], kind="peer")
    )
    sr = _scan_results("s", rows, control=True)
    sr.summary.loc[len(sr.summary)] = {
        "dataset": "s",
        "method": "kiss-icp",
        "kind": "peer",
        "frames": 0,
        "note": "peer method 'kiss-icp' needs the Python package 'kiss-icp'",
    }
    table = table_ii([sr]).set_index("method")
    assert list(table.index) == ["D2D no rejection", "D2D oracle", "small_gicp-gicp"]  # the missing peer has no row
    assert table.loc["D2D no rejection", "RMS forward (cm)"].startswith(f"{100 * np.sqrt(0.001):.2f} (")
    assert table.loc["small_gicp-gicp", "mean NEES, ICET"] == "-"
    text = "\n".join(table_ii_section([sr]))
    assert "- `kiss-icp` is not in the table: peer method 'kiss-icp' needs the Python package 'kiss-icp'" in text
    # oracle: sandwich mean 6.0 (honest), ICET mean 60 (not)
    assert (
        "ICET's covariance 60.0 (50.0 - 70.0): **not honest**; the sandwich covariance 6.0 (5.0 - 7.0): **honest**"
        in text
    )
    # the best D2D row against the best peer, paired over the 2 frames: RMS 3.16 / 2.00 cm, and the resamples
    # (frame 0 twice: ratio 1, frame 1 twice: 2, one of each: 1.58) bound the interval by hand
    assert (
        "`s`: the best D2D row, D2D no rejection (none), 3.16 cm RMS forward; the best peer (peers.toml, not tuned), "
        "small_gicp-gicp, 2.00 cm: D2D / peer 1.58 [1.00, 2.00] over 2 frames; within 2x: **holds**"
    ) in text
    assert table.loc["small_gicp-gicp", "setting"] == "peers.toml, not tuned"
    assert table.loc["D2D oracle", "setting"] == "the truth (a bound)"


def test_the_sweeps_section_embeds_what_voxbench_sweep_wrote(tmp_path):
    from voxbench.leaderboard import sweeps_section

    assert sweeps_section(tmp_path) == []
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "speed.md").write_text("### Speed sweep\n\n| a |\n\n![Speed sweep](speed.png)\n")
    lines = sweeps_section(tmp_path)
    text = "\n".join(lines)
    assert "### Speed sweep" in text and "](sweeps/speed.png)" in text and "Foliage sweep" not in text


def test_the_kitti_section_says_how_to_get_kitti_when_a_run_has_none():
    from voxbench.leaderboard import KITTI_URL, kitti_section

    text = "\n".join(kitti_section([]))
    assert KITTI_URL in text and "voxbench leaderboard --kitti DIR" in text and "11-21" in text


def test_kitti_recipe_reads_the_folder_given_and_refuses_one_without_sequences(tmp_path):
    from voxbench.kitti import KittiFormatError
    from voxbench.leaderboard import kitti_recipe
    from voxbench.recipes import load_recipe

    with pytest.raises(KittiFormatError, match="no sequences/ folder.*cvlibs"):
        kitti_recipe(tmp_path, tmp_path / "out", quick=False)
    (tmp_path / "kitti" / "sequences").mkdir(parents=True)
    recipe = load_recipe(kitti_recipe(tmp_path / "kitti", tmp_path / "out", quick=False, sequences=("4", "07")))
    assert recipe.source.path == str((tmp_path / "kitti").resolve()) and recipe.source.sequences == ("04", "07")
    assert recipe.splits.test == 2 * recipe.source.frames_per_sequence and recipe.dataset_id == "voxbench/kitti-v3"
    assert (
        load_recipe(kitti_recipe(tmp_path / "kitti", tmp_path / "out", quick=True)).dataset_id
        == "voxbench/kitti-mini-v3"
    )


def test_run_kitti_adds_a_table_i_dataset_and_a_table_ii_scene_from_a_kitti_folder(tmp_path, monkeypatch):
    """An export of forest-mini's test split stands in for KITTI: one pair in each split (the same one)."""
    from voxbench.kitti import export_kitti
    from voxbench.leaderboard import kitti_section, run_kitti, table_ii

    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))
    export_kitti(GENERATORS / "forest-mini.toml", tmp_path / "kitti")
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    text = _shrink(
        (GENERATORS / "kitti-mini.toml").read_text(),
        train=1,
        val=1,
        test=1,
        frames_per_sequence=1,
        sequences='["00"]',
        train_sequences='["00"]',
        val_sequences='["00"]',
    )
    (recipes / "kitti-mini.toml").write_text(text)
    result, scans = run_kitti(
        tmp_path / "kitti",
        tmp_path / "out",
        quick=True,
        checkpoints=tmp_path / "checkpoints",
        train_missing=False,
        allow_untrained=True,
        recipe_dir=recipes,
        progress=False,
    )
    assert result.family == "kitti" and result.n_test > 100 and "sigma2" in result.detection
    methods = set(table_ii([scans])["method"])
    assert {"D2D no rejection", "D2D 2-sigma", "D2D 2-sigma + DNN", "D2D oracle"} <= methods
    if "KISS-ICP pipeline (exported sequence)" not in scans.frames.attrs["missing_peers"]:
        assert "KISS-ICP pipeline (exported sequence)" in methods
    d2d = scans.frames[scans.frames["method"] == "D2D no rejection"]
    assert len(d2d) == 1 and d2d["translation_m"].iloc[0] < 0.05
    assert "was cut from a KITTI odometry folder" in "\n".join(kitti_section([result]))


# --------------------------------------------------------------------------------------
# canonical releases: the test split scored from a fetched release of the same definition
# --------------------------------------------------------------------------------------

DIGEST, OTHER_DIGEST = "d" * 64, "e" * 64


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    """HOME, the data folder and the cache inside this test's folder."""
    for name in ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR"):
        (tmp_path / name).mkdir()
        monkeypatch.setenv(name, str(tmp_path / name))
    return tmp_path / "VOXBENCH_DATA_DIR"


def _defined_dataset(path: Path, name: str, digest: str, seed: int, n_test: int) -> Path:
    """A small object dataset (train, val, test) of id ``voxbench/<name>-v1`` whose metadata names ``digest``."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent / "baselines"))
    from _baseline_data import write_dataset

    from voxbench.estimators import synthetic_tasks

    rng = np.random.default_rng(seed)
    splits = {}
    for split, n in (("train", 16), ("val", 8), ("test", n_test)):
        half = [
            synthetic_tasks(m, 1, rng, n_points=16, shadowed=sh, t_sigma_m=0.25)
            for m, sh in ((n // 2, False), (n - n // 2, True))
        ]
        tasks = {f: np.concatenate([h[f] for h in half]) for f in half[0]}  # fully seen, then shadowed objects
        tasks["frame"] = np.arange(n, dtype=np.int32)
        splits[split] = tasks
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_dataset(path, splits, name=name, definition_digest=digest, generator_version=2)


def _fetched_release(tmp_path: Path, source: Path) -> dict:
    """``source``'s test and val published into a release folder and fetched into the data folder: the entry."""
    from voxbench.data.release import fetch, publish

    entry = publish(source, tmp_path / f"release-{source.stem}")
    fetch(tmp_path / f"release-{source.stem}", progress=False)
    return entry


def _rms_d2d(split) -> float:
    a = split.arrays(["d2d_full", "t_true"])
    return float(np.sqrt(np.mean(np.sum((a["d2d_full"] - a["t_true"]) ** 2, axis=1))))


def test_table_i_scores_the_test_split_of_a_fetched_release_of_the_same_definition(tmp_path, data_dir):
    from voxbench.data.release import release_path
    from voxbench.leaderboard import dataset_rows, score_dataset

    generated = _defined_dataset(data_dir / "voxbench" / "ranked-v1.h5", "ranked", DIGEST, seed=3, n_test=6)
    # the canonical release: the same definition, made on another machine (here: other draws), test and val only
    entry = _fetched_release(tmp_path, _defined_dataset(tmp_path / "lab.h5", "ranked", DIGEST, seed=7, n_test=10))
    fetched = release_path("voxbench/ranked-v1")
    before = fetched.read_bytes()
    options = dict(quick=True, checkpoints=tmp_path / "ckpt", train_missing=False, allow_untrained=True, progress=False)
    with pytest.warns(UserWarning, match="untrained"):
        res = score_dataset("ranked", generated, **options)
    assert res.release["entry"] == entry and res.test_file == str(fetched) and res.release_note == ""
    assert (res.n_test, res.content_hash) == (10, entry["content_hash"])
    with open_dataset(fetched) as rel, open_dataset(generated) as ds:
        assert rel.splits == ("test", "val")
        assert res.translation["mean_d2d"]["rms_full_m"] == pytest.approx(_rms_d2d(rel["test"]))
        assert _rms_d2d(rel["test"]) != pytest.approx(_rms_d2d(ds["test"]))
        oracle = res.arrays["preds"]["oracle"].translation
        assert np.array_equal(oracle, rel["test"].arrays(["t_true"])["t_true"])  # the release's truth
        # the train-dependent baselines fitted on the generated dataset's train split, which the release lacks
        prior = res.arrays["preds"]["prior"].translation
        assert prior.shape == (10, 3) and np.allclose(prior, ds["train"].arrays(["t_true"])["t_true"].mean(axis=0))
    assert "pointnet" in res.translation and "hybrid_filter" in res.detection
    assert list(dataset_rows([res])["data"]) == [f"canonical release {entry['sha256'][:12]}"]
    assert fetched.read_bytes() == before


def test_a_release_of_another_definition_is_not_used_and_the_datasets_table_says_so(tmp_path, data_dir):
    from voxbench.data.release import release_path
    from voxbench.leaderboard import dataset_rows, evaluation_file, score_dataset

    generated = _defined_dataset(data_dir / "voxbench" / "ranked-v1.h5", "ranked", DIGEST, seed=3, n_test=6)
    entry = _fetched_release(tmp_path, _defined_dataset(tmp_path / "lab.h5", "ranked", OTHER_DIGEST, seed=7, n_test=10))
    with open_dataset(generated) as ds:
        chosen = evaluation_file(ds)
    assert chosen.path == generated and chosen.release is None
    assert (
        chosen.note
        == f"release {entry['sha256'][:12]} not used: its definition {'e' * 12} is not the regenerated dataset's {'d' * 12}"
    )
    options = dict(quick=True, checkpoints=tmp_path / "ckpt", train_missing=False, allow_untrained=True, progress=False)
    with pytest.warns(UserWarning, match="untrained"):
        res = score_dataset("ranked", generated, **options)
    with open_dataset(generated) as ds:
        assert (res.n_test, res.content_hash, res.test_file) == (6, ds.content_hash, str(generated))
        assert res.translation["mean_d2d"]["rms_full_m"] == pytest.approx(_rms_d2d(ds["test"]))
    from voxbench.data.task_digests import cpu_kind

    where = f"regenerated on {cpu_kind().split(' (')[0]}"  # the CPU kind the writer recorded
    assert res.release is None and list(dataset_rows([res])["data"]) == [f"{where} ({chosen.note})"]
    # a release scored in place of the full dataset: refused, naming what to score instead
    with pytest.raises(ValueError, match=r"no train split \(test, val\).*it is a release of voxbench/ranked-v1"):
        score_dataset("ranked", release_path("voxbench/ranked-v1"), **options)


def test_ensure_dataset_never_writes_over_a_fetched_release(tmp_path, data_dir):
    from voxbench.data.release import ReleaseError, canonical_release, release_path
    from voxbench.leaderboard import ensure_dataset, evaluation_file

    recipe = tmp_path / "tiny.toml"
    recipe.write_text(
        _shrink((GENERATORS / "modelnet40-uniform-mini.toml").read_text(), train=8, val=4, test=4, shard_size=4)
    )
    generated = ensure_dataset(recipe, progress=False)
    assert generated == data_dir / "voxbench" / "modelnet40-uniform-mini-v2.h5"
    entry = _fetched_release(tmp_path, generated)
    fetched = release_path("voxbench/modelnet40-uniform-mini-v2")
    before = fetched.read_bytes()

    def scored_from() -> Path:
        with open_dataset(generated) as ds:
            return evaluation_file(ds).path

    assert scored_from() == fetched
    # an edited recipe text (a comment: the same definition) regenerates the full dataset, beside the release
    recipe.write_text(recipe.read_text() + "# edited\n")
    with open_dataset(generated) as ds:
        old_created = ds.metadata["created"], ds.metadata["recipe"]
    assert ensure_dataset(recipe, progress=False) == generated
    with open_dataset(generated) as ds:
        assert (
            ds.metadata["recipe"].endswith("# edited\n")
            and (ds.metadata["created"], ds.metadata["recipe"]) != old_created
        )
    assert fetched.read_bytes() == before and canonical_release("voxbench/modelnet40-uniform-mini-v2")["entry"] == entry
    assert scored_from() == fetched
    # another definition (another seed): regenerated, the release kept but no longer scored
    recipe.write_text(re.sub(r"(?m)^seed = .*$", "seed = 2", recipe.read_text()))
    ensure_dataset(recipe, progress=False)
    assert fetched.read_bytes() == before and scored_from() == generated
    # a release where the full dataset goes (as fetched before releases/ existed): refused, not generated over
    generated.write_bytes(before)
    with pytest.raises(ReleaseError, match=rf"is a release of .*splits test, val.*{re.escape(str(fetched))}"):
        ensure_dataset(recipe, progress=False)
    assert generated.read_bytes() == before == fetched.read_bytes()


def _scene_bands(floor_rms: float, best_rms: float, floor_auc: float, gain=(1.5, 2.5), auc_gain=(0.01, 0.05)):
    from voxbench.leaderboard import DatasetResults

    r = DatasetResults("forest", "voxbench/forest-v3", "h", 100, 0.1, family="scene")
    rec = {
        "n": 100,
        "biased_share": 0.1,
        "groups": 8,
        "translation": {
            "zero": {"rms_compact_m": floor_rms, "rms_full_m": floor_rms},
            "pointnet": {"rms_compact_m": best_rms, "rms_full_m": best_rms},
        },
        "gain": {"pointnet": {"ratio": floor_rms / best_rms, "low": gain[0], "high": gain[1]}},
        "detection": {
            "zero": {"auc": floor_auc, "tpr_at_fpr_0.05": 0.5},
            "hybrid_filter": {"auc": floor_auc + 0.03, "tpr_at_fpr_0.05": 0.6},
        },
        "auc_gain": {"hybrid_filter": {"difference": 0.03, "low": auc_gain[0], "high": auc_gain[1]}},
    }
    r.bands = {"all": rec, "far": rec}
    return r


def test_floor_tables_judge_each_row_by_its_interval_against_the_floor():
    from voxbench.leaderboard.tables import floor_detection_rows, floor_translation_rows

    t = floor_translation_rows([_scene_bands(0.09, 0.03, 0.8)]).set_index(["band", "estimator"])
    assert t.loc[("far", "zero"), "verdict"] == "the floor" and t.loc[("far", "zero"), "RMS compact (cm)"] == 9.0
    assert (
        t.loc[("far", "pointnet"), "floor / row"] == "3.00"
        and t.loc[("far", "pointnet"), "95% interval"] == "1.50 - 2.50"
    )
    assert t.loc[("far", "pointnet"), "verdict"] == "**above the floor**"
    within = floor_translation_rows([_scene_bands(0.09, 0.08, 0.8, gain=(0.9, 1.3))]).set_index(["band", "estimator"])
    assert within.loc[("far", "pointnet"), "verdict"] == "within the floor's interval"
    d = floor_detection_rows([_scene_bands(0.09, 0.03, 0.8, auc_gain=(-0.02, 0.04))]).set_index(["band", "detector"])
    assert d.loc[("far", "hybrid_filter"), "AUC - floor"] == "+0.030"
    assert d.loc[("far", "hybrid_filter"), "verdict"] == "within the floor's interval"
    assert d.loc[("far", "zero"), "verdict"] == "the floor"


def test_separation_sentences_hold_only_when_the_far_band_clears_both_bars():
    from voxbench.leaderboard.tables import separation_sentences

    (good,) = separation_sentences([_scene_bands(0.09, 0.03, 0.80)])
    assert "3.00x the best row's (pointnet, 3.0 cm; at least 3x: **holds**)" in good
    assert "AUC 0.800 (at most 0.85: **holds**)" in good
    (bad,) = separation_sentences([_scene_bands(0.09, 0.04, 0.90)])
    assert bad.count("**does not hold**") == 2


def test_seed_rows_give_mean_and_standard_deviation_over_the_training_seeds():
    from voxbench.leaderboard import DatasetResults
    from voxbench.leaderboard.tables import seed_rows

    r = DatasetResults("forest", "voxbench/forest-v3", "h", 100, 0.1, family="scene")
    r.seeds = [
        {
            "seed": s,
            "rms_compact_m": v,
            "rms_full_m": 2 * v,
            "auc": a,
            "train_tasks": 40000,
            "epochs_run": 10,
            "best_epoch": 9,
        }
        for s, v, a in ((0, 0.01, 0.90), (1, 0.02, 0.92), (2, 0.03, 0.94))
    ]
    (row,) = seed_rows([r]).to_dict("records")
    assert row["seeds"] == "0, 1, 2" and row["PointNet RMS compact (cm)"] == "2.00 ± 1.00"
    assert row["hybrid filter AUC"] == "0.920 ± 0.020" and row["training budget"] == "40,000 tasks"


def test_table_ii_findings_judge_the_dnn_against_2_sigma_on_the_same_frames():
    from voxbench.leaderboard.table_ii import ScanTableResults
    from voxbench.leaderboard.scan_tables import table_ii_findings

    rng = np.random.default_rng(0)
    base = rng.normal(0, 0.01, 40)

    def scene(name, dnn_scale):
        rows = [{"frame": f, "method": "D2D 2-sigma", "forward_m": base[f]} for f in range(40)]
        rows += [{"frame": f, "method": "D2D 2-sigma + DNN", "forward_m": dnn_scale * base[f]} for f in range(40)]
        return ScanTableResults(name, f"voxbench/{name}-v3", "h", "ego", pd.DataFrame(rows), pd.DataFrame())

    c, d = table_ii_findings([scene("forest", 0.8), scene("city", 1.0)])
    assert (
        c.startswith("Finding (c)")
        and "forest (both filters at iteration 7): 0.80 (0.80 - 0.80, 40 frames) **holds**" in c
    )
    assert d.startswith("Finding (d)") and "1.00 (1.00 - 1.00, 40 frames) **holds**" in d
    (c_fails,) = table_ii_findings([scene("forest", 1.2)])
    assert "**does not hold**" in c_fails
    # tuned on val: 2-sigma runs at iteration 2 and the DNN row at 7; each pair compares one iteration
    from types import SimpleNamespace

    rows = [{"frame": f, "method": "D2D 2-sigma", "forward_m": base[f]} for f in range(40)]  # at 2
    rows += [{"frame": f, "method": "D2D 2-sigma @ iteration 7", "forward_m": 2 * base[f]} for f in range(40)]
    rows += [{"frame": f, "method": "D2D 2-sigma + DNN", "forward_m": base[f]} for f in range(40)]  # at 7
    rows += [{"frame": f, "method": "D2D 2-sigma + DNN @ iteration 2", "forward_m": 0.5 * base[f]} for f in range(40)]
    tuned = ScanTableResults("forest", "voxbench/forest-v3", "h", "ego", pd.DataFrame(rows), pd.DataFrame())
    tuned.tuning = SimpleNamespace(
        chosen={"D2D 2-sigma": {"filter_iteration": 2}, "D2D 2-sigma + DNN": {"filter_iteration": 7}}
    )
    (c,) = table_ii_findings([tuned])
    assert "forest (both filters at iteration 7): 0.50 (0.50 - 0.50, 40 frames) **holds**" in c
    assert "forest (both filters at iteration 2): 0.50 (0.50 - 0.50, 40 frames) **holds**" in c
    assert "forest (each at its val iteration, 2-sigma at 2, 2-sigma + DNN at 7): 1.00 (1.00 - 1.00" in c
    sweep = pd.DataFrame(
        {
            "method": ["2sigma+dnn"] * 2,
            "value": [5.0, 30.0],
            "frames": [100, 100],
            "ratio_to_2sigma": [0.99, 0.74],
            "ratio_to_2sigma_low": [0.95, 0.62],
            "ratio_to_2sigma_high": [1.01, 0.91],
        }
    )
    (e,) = table_ii_findings([], {"speed": sweep})
    assert "0.74 (0.62 - 0.91) at 30: **holds**" in e


def test_consensus_rows_rank_with_their_parts_settings_and_the_floor_does_not():
    from types import SimpleNamespace

    from voxbench.leaderboard.scan_tables import ranked_rows, row_setting

    rows = []
    for method, scale in (
        ("D2D no rejection", 3.0),
        ("D2D consensus", 2.0),
        ("D2D consensus + Geman-McClure", 1.0),
        ("T_init (no registration)", 10.0),
        ("small_gicp-gicp", 1.0),
    ):
        rows += _rows(method, [0.01 * scale, 0.02 * scale], kind="peer" if method.startswith("small") else "d2d")
    sr = _scan_results("residential", rows)
    chosen = {"D2D consensus": {"consensus_threshold_m": 0.2}, "small_gicp-gicp": {}}
    sr.tuning = SimpleNamespace(
        chosen=chosen,
        borrowed_from="",
        setting_text=lambda row: ", ".join(f"{k} {v}" for k, v in chosen.get(row, {}).items()),
    )
    d2d, peers = ranked_rows(sr)
    assert d2d == ["D2D no rejection", "D2D consensus"] and peers == ["small_gicp-gicp"]  # the kernel was not tuned
    assert row_setting(sr, "D2D consensus") == "val: consensus_threshold_m 0.2"
    assert row_setting(sr, "D2D consensus + Geman-McClure") == "val: consensus_threshold_m 0.2 + scale 5 cm, not tuned"
    assert row_setting(sr, "T_init (no registration)") == "none (the floor)"
    chosen["D2D Geman-McClure"] = {"kernel_scale_m": 0.07}
    assert "D2D consensus + Geman-McClure" in ranked_rows(sr)[0]


def test_the_moving_detection_table_shows_each_score_with_its_intervals_and_the_gain_over_the_floor():
    from voxbench.leaderboard.scan_tables import moving_detection_table

    sr = _scan_results("residential", _rows("D2D no rejection", [0.01, 0.02]))
    metric = {"auc": 0.8, "tpr_at_fpr_0.01": 0.3, "tpr_at_fpr_0.05": 0.5, "iou_at_fa_0.05": 0.1}
    record = {"voxels": 1000, "moving": 10, "frames": 4}
    for k, v in metric.items():
        record.update({k: v, f"{k}_low": v - 0.05, f"{k}_high": v + 0.05})
    sr.moving_detection = pd.DataFrame(
        [
            {
                **record,
                "score": "consensus",
                "auc_minus_floor": 0.02,
                "auc_minus_floor_low": -0.01,
                "auc_minus_floor_high": 0.04,
            },
            {**record, "score": "floor", "auc": 0.78},
        ]
    )
    table = moving_detection_table([sr, _scan_results("control", _rows("D2D no rejection", [0.0, 0.0]), control=True)])
    assert list(table["score"]) == ["consensus", "floor"]  # the control has no moving voxel: no rows
    first, floor = table.to_dict("records")
    assert first["AUC"] == "0.800 (0.750 - 0.850)" and first["moving voxels"] == "10 of 1,000"
    assert first["AUC - floor"] == "+0.020 [-0.010, +0.040]" and floor["AUC - floor"] == ""
    # one scan pair: the figures without intervals (nothing to resample), as the quick run's one-pair scenes have
    sr.moving_detection = sr.moving_detection.assign(frames=1, auc_low=np.nan, auc_minus_floor_low=np.nan)
    single = moving_detection_table([sr]).to_dict("records")[0]
    assert single["AUC"] == "0.800" and single["AUC - floor"] == "+0.020"


def test_a_submission_with_a_bias_score_is_a_detector_in_the_detection_table_and_the_roc(quick_run, tmp_path):
    from voxbench.leaderboard.scoring import DatasetResults
    from voxbench.leaderboard.submissions import add_submission_detectors
    from voxbench.leaderboard.tables import roc_rows
    from voxbench.plots.leaderboard import roc_curves

    _, _, data = quick_run
    path = _dataset_file(data, "modelnet40-lidar-mini")
    # the zero baseline submitted as if it were a plug-in: a translation and a bias score
    record = evaluate_submission(str(GENERATORS.parent / "baselines" / "zero"), path, out=tmp_path / "subs" / "z")
    accepted, rejected = rescore_submissions(tmp_path / "subs", {"modelnet40-lidar-mini": path})
    assert not rejected and accepted[0]["detection"]["auc"] == pytest.approx(record["metrics"]["auc"])
    with open_dataset(path) as ds:
        res = DatasetResults("modelnet40-lidar-mini", ds.metadata["dataset_id"], ds.content_hash, len(ds["test"]), 0.5)
    add_submission_detectors([res], accepted)
    row = f"submission: {record['name']}"
    fpr, tpr = res.curves[row]
    assert fpr[0] == 0 and tpr[-1] == 1 and res.detection[row]["auc"] == pytest.approx(record["metrics"]["auc"])
    assert row in roc_rows([res])["detector"].tolist()
    assert roc_curves([res], tmp_path / "roc.png").stat().st_size > 0


def test_the_quick_page_is_a_smoke_check_without_bold_verdicts(quick_run):
    text = quick_run[0].read_text()
    assert "A smoke check on the `-mini` datasets, not a result." in text.split("\n## ", 1)[0]
    assert "**holds**" not in text and "**does not hold**" not in text


def test_as_smoke_check_rewrites_the_verdicts_by_hand():
    from voxbench.leaderboard.readme import SMOKE_CHECK_NOTE, as_smoke_check

    lines = ["# voxbench leaderboard", "", "finding (a): **holds**; finding (b): **does not hold**."]
    assert as_smoke_check(lines) == [
        "# voxbench leaderboard",
        "",
        SMOKE_CHECK_NOTE,
        "",
        "finding (a): seen on these minis; finding (b): not seen on these minis.",
    ]
