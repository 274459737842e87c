"""The leaderboard end to end on tiny data, and submissions re-scored from their predictions."""

import json
import re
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
    for name, values in (("modelnet40-uniform-mini", objects), ("modelnet40-lidar-mini", objects), ("forest-mini", scenes)):
        text = _shrink((GENERATORS / f"{name}.toml").read_text(), **values)
        text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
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
        readme = run_leaderboard(quick=True, out=out, recipe_dir=tiny_recipes, progress=False,
                                 datasets=("modelnet40-uniform", "modelnet40-lidar", "forest"))
        yield readme, out, data
    finally:
        if old is None:
            os.environ.pop("VOXBENCH_DATA_DIR", None)
        else:
            os.environ["VOXBENCH_DATA_DIR"] = old


def test_quick_leaderboard_writes_tables_csv_and_plots(quick_run):
    readme, out, _ = quick_run
    text = readme.read_text()
    for heading in ("Table I analog", "Bias detection", "Table II analog", "Plots"):
        assert heading in text
    for plot in ("roc.png", "monitor-vs-error.png", "error-histograms.png", "flagged-forest-mini.png"):
        assert (out / "plots" / plot).stat().st_size > 10_000
    df = pd.read_csv(out / "results.csv")
    assert set(df["dataset"]) == {"modelnet40-uniform-mini", "modelnet40-lidar-mini", "forest-mini"}
    oracle = df[(df.estimator == "oracle") & (df.metric == "rms_full_m")]
    assert np.allclose(oracle["value"], 0.0)  # the ground truth has no error
    filters = set(df[(df.kind == "registration") & (df.dataset == "forest-mini")]["estimator"])
    assert filters == {"no rejection", "2-sigma", "2-sigma + DNN", "oracle"}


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
    row = df[(df.dataset == "modelnet40-lidar-mini") & (df.estimator == "mean_d2d") & (df.metric == "rms_full_m")]
    assert row["value"].item() == pytest.approx(rms)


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
    assert rescore_submission(tmp_path / "good", datasets)["metrics"]["rms_full_m"] == pytest.approx(record["metrics"]["rms_full_m"])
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
            assert f"voxbench train baselines/pointnet --data {dataset_id} --out baselines/pointnet/weights/{name}" in message
            net, provenance = trained_pointnet(ds, checkpoints=tmp_path / "empty", train_missing=False, allow_untrained=True)
        assert not net.trained and provenance.startswith("**untrained**")


def test_table_i_puts_the_oracle_apart():
    from voxbench.leaderboard import DatasetResults

    r = DatasetResults("d", "voxbench/d-v0", "h", 10, 0.1)
    r.translation = {"mean_d2d": {"rms_full_m": 0.1234}, "oracle": {"rms_full_m": 0.0}}
    table = table_i([r], [], "rms_full_m")
    assert table.loc["mean_d2d", "d"] == 12.34
    assert list(table.index)[-1] == "oracle (not ranked)"


def test_oracle_filter_keeps_exactly_the_unbiased_voxels_of_a_frame():
    from types import SimpleNamespace

    from voxbench.leaderboard import oracle_filter

    labels = np.array([True, False, False, True, False])
    frame = np.array([0, 0, 1, 1, 1])
    voxel = np.array([0, 1, 0, 1, 2])
    keep = oracle_filter(labels, frame, voxel)
    frame1 = SimpleNamespace(batch=SimpleNamespace(frame=np.array([1, 1, 1]), voxel=np.array([2, 0, 1])))
    assert keep(frame1, None).tolist() == [True, True, False]
    stranger = SimpleNamespace(batch=SimpleNamespace(frame=np.array([2]), voxel=np.array([0])))
    with pytest.raises(ValueError, match="not in the split"):
        keep(stranger, None)
