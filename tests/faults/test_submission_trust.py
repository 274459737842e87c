"""A submission is untrusted input: its names, files and claims never reach a baseline's cell, the README's
structure, a path outside the checkout, or a read that does not end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from voxbench.data import DatasetWriter
from voxbench.leaderboard import (
    DatasetResults,
    SubmissionError,
    evaluate_submission,
    parse_submission_record,
    rejected_frame,
    rescore_submissions,
    table_i,
    table_i_axes,
    write_readme,
)

from .conftest import env_data

BASELINES = Path(__file__).resolve().parents[2] / "baselines"
DATASET = "envtest-objects"


@pytest.fixture(scope="module")
def good(object_dataset, tmp_path_factory):
    """A real test-split submission (mean_d2d on the object dataset): its folder and record."""
    folder = tmp_path_factory.mktemp("trust") / "good"
    return folder, evaluate_submission(str(BASELINES / "mean_d2d"), object_dataset, out=folder)


@pytest.fixture(scope="module")
def two_split_dataset(tmp_path_factory) -> Path:
    """``voxbench/envtest-split-v0``: 6 train and 6 test tasks."""
    path = tmp_path_factory.mktemp("trust") / "split.h5"
    writer = DatasetWriter(path, env_data._metadata("envtest-split", "modelnet-uniform", {"kind": "object-box"}, 16))
    rng = np.random.default_rng(3)
    for split in ("train", "test"):
        tasks, _ = env_data.make_frame(rng, 6, n_points=16)
        tasks["frame"], tasks["voxel"] = np.arange(6, dtype=np.int32), np.zeros(6, dtype=np.int32)
        writer.write_shard(split, 0, tasks, None)
    writer.finalize()
    return path


def _submission(good, dest: Path, **changes) -> Path:
    """A copy of the good submission under ``dest`` with ``changes`` to its record."""
    folder, _ = good
    dest.mkdir(parents=True)
    record = {**json.loads((folder / "record.json").read_text()), **changes}
    (dest / "record.json").write_text(json.dumps(record))
    (dest / "predictions.npz").write_bytes((folder / "predictions.npz").read_bytes())
    return dest


def _results() -> DatasetResults:
    r = DatasetResults(DATASET, f"voxbench/{DATASET}-v0", "h", 12, 0.1)
    r.translation = {
        "pointnet": {"rms_full_m": 0.01, "rms_compact_m": 0.01},
        "mean_d2d": {"rms_full_m": 0.05, "rms_compact_m": 0.04},
    }
    return r


def test_a_submission_named_like_a_baseline_is_a_row_of_its_own_marked_as_a_submission():
    sub = {"name": "pointnet", "dataset": DATASET, "metrics": {"rms_full_m": 0.5, "rms_compact_m": 0.5}}
    table = table_i([_results()], [sub], "rms_full_m")
    assert table.loc["pointnet", DATASET] == 1.0 and table.loc["submission: pointnet", DATASET] == 50.0
    axes = table_i_axes([_results()], [sub]).set_index("estimator")
    assert axes.loc["pointnet", "RMS norm"] == 1.0 and axes.loc["submission: pointnet", "RMS norm"] == 50.0


def test_a_train_split_submission_is_rejected_not_shown_in_the_test_tables(two_split_dataset, tmp_path):
    out = tmp_path / "subs" / "on-train"
    evaluate_submission(str(BASELINES / "mean_d2d"), two_split_dataset, split="train", out=out)
    accepted, rejected = rescore_submissions(tmp_path / "subs", {"envtest-split": two_split_dataset})
    assert accepted == [] and len(rejected) == 1
    assert "evaluated on split 'train'" in rejected[0] and "test split" in rejected[0]


def test_evaluate_refuses_to_put_a_train_split_submission_in_the_leaderboard(
    two_split_dataset, tmp_path, monkeypatch, capsys
):
    from voxbench.cli import main

    checkout = _checkout(tmp_path, monkeypatch)
    with pytest.raises(ValueError, match=r"split 'train'.*--out"):
        evaluate_submission(str(BASELINES / "mean_d2d"), two_split_dataset, split="train")
    code = main(
        ["evaluate", "--estimator", str(BASELINES / "mean_d2d"), "--data", str(two_split_dataset), "--split", "train"]
    )
    assert code == 2 and "voxbench evaluate: error: split 'train'" in capsys.readouterr().err
    assert not (checkout / "leaderboard").exists()


@pytest.mark.parametrize(
    "name, why",
    [
        ("a|b", "'a|b'"),
        ("x\n## injected heading", "'x\\n## injected heading'"),
        ("", "''"),
        ("n" * 65, "at most 64"),
        ("../../x", "'../../x'"),
    ],
)
def test_a_record_name_outside_the_safe_set_is_rejected(good, tmp_path, name, why):
    with pytest.raises(SubmissionError, match="record.json 'name'") as info:
        parse_submission_record(json.dumps({**json.loads((good[0] / "record.json").read_text()), "name": name}), "f")
    assert why in str(info.value) and "\n" not in str(info.value)


def test_rejected_folders_are_listed_by_their_real_name_and_cannot_break_the_readme(good, tmp_path, object_dataset):
    weird = ("x\n## injected heading", "a: b", "p|q")
    for folder_name in weird:
        _submission(good, tmp_path / "subs" / folder_name, split="holdout")
    accepted, rejected = rescore_submissions(tmp_path / "subs", {DATASET: object_dataset})
    assert accepted == []
    assert sorted(rejected_frame(rejected)["submission"]) == sorted(weird)
    assert all("no split 'holdout'" in r for r in rejected_frame(rejected)["reason"])
    readme = write_readme(tmp_path, [], [], rejected, {}, quick=False, seconds=1.0).read_text()
    assert "\n## injected heading" not in readme and "- rejected: x\\n## injected heading: " in readme
    assert "- rejected: p\\|q: " in readme and "- rejected: a: b: " in readme


def _checkout(tmp_path: Path, monkeypatch) -> Path:
    """An empty checkout (``generators/``, ``baselines/``) made the current directory."""
    checkout = tmp_path / "checkout"
    for sub in ("generators", "baselines"):
        (checkout / sub).mkdir(parents=True)
    monkeypatch.chdir(checkout)
    return checkout


def test_an_estimator_named_like_a_path_writes_its_submission_inside_the_checkout(
    object_dataset, tmp_path, monkeypatch
):
    checkout = _checkout(tmp_path, monkeypatch)
    estimator = tmp_path / "escape"
    estimator.mkdir()
    (estimator / "estimator.py").write_text(
        "import numpy as np\nfrom voxbench.estimators import Prediction\n\n\nclass Escape:\n"
        "    name = '../../../x'\n    context = 'voxel'\n\n    def predict(self, batch):\n"
        "        return Prediction(translation=np.array(batch.d2d_full))\n\n\nESTIMATOR = Escape()\n"
    )
    record = evaluate_submission(str(estimator), object_dataset)
    folder = checkout / "leaderboard" / "submissions" / f"x-{DATASET}"
    assert (folder / "record.json").is_file() and record["name"] == "x"
    assert not (tmp_path / f"x-{DATASET}").exists() and not (checkout.parent.parent / f"x-{DATASET}").exists()
    parse_submission_record((folder / "record.json").read_text(), "x")  # a name the leaderboard accepts


def test_evaluate_refuses_a_default_folder_that_links_out_of_the_submissions_folder(
    object_dataset, tmp_path, monkeypatch
):
    checkout = _checkout(tmp_path, monkeypatch)
    (checkout / "leaderboard" / "submissions").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    (checkout / "leaderboard" / "submissions" / f"mean_d2d-{DATASET}").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ValueError, match="outside"):
        evaluate_submission(str(BASELINES / "mean_d2d"), object_dataset)
    assert not list((tmp_path / "elsewhere").iterdir())


def test_a_mini_datasets_submission_goes_where_the_quick_leaderboard_reads_it(tmp_path, monkeypatch):
    from voxbench.leaderboard import default_out

    checkout = _checkout(tmp_path, monkeypatch)
    mini = env_data.write_object_dataset(tmp_path / "mini.h5", name="envtest-mini")
    evaluate_submission(str(BASELINES / "mean_d2d"), mini)
    folder = default_out(True, checkout) / "submissions" / "mean_d2d-envtest-mini"
    assert (folder / "record.json").is_file()
    accepted, _ = rescore_submissions(default_out(True, checkout) / "submissions", {"envtest-mini": mini})
    assert [a["name"] for a in accepted] == ["mean_d2d"]


def test_the_readme_says_where_each_leaderboard_reads_submissions(tmp_path):
    for quick in (True, False):
        text = write_readme(tmp_path, [], [], [], {}, quick=quick, seconds=1.0).read_text()
        assert f"Read from `{tmp_path / 'submissions'}/`" in text
        assert "`leaderboard/quick/submissions/` (read by `voxbench leaderboard --quick`)" in text


CHILD = """
import json, resource, sys
from pathlib import Path
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
from voxbench.leaderboard import rescore_submissions
accepted, rejected = rescore_submissions(Path(sys.argv[1]), {"envtest-objects": Path(sys.argv[2])})
print(json.dumps([a["name"] for a in accepted] + [str(r) for r in rejected]))
"""


def test_fifos_and_links_to_devices_in_a_submission_are_refused_without_reading(good, tmp_path, object_dataset):
    subs = tmp_path / "subs"
    for folder_name, member in (
        ("fifo-npz", "predictions.npz"),
        ("fifo-record", "record.json"),
        ("zero-npz", "predictions.npz"),
        ("zero-record", "record.json"),
        ("dir-record", "record.json"),
    ):
        folder = _submission(good, subs / folder_name, name=folder_name)
        (folder / member).unlink()
        if folder_name.startswith("fifo"):
            os.mkfifo(folder / member)
        elif folder_name.startswith("zero"):
            (folder / member).symlink_to("/dev/zero")
        else:
            (folder / member).mkdir()
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(CHILD), str(subs), str(object_dataset)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    lines = json.loads(done.stdout.splitlines()[-1])
    assert len(lines) == 5
    reasons = {line.split(":", 1)[0]: line for line in lines}
    assert "predictions.npz is a FIFO" in reasons["fifo-npz"] and "record.json is a FIFO" in reasons["fifo-record"]
    assert "a character device (a link to /dev/zero)" in reasons["zero-npz"]
    assert "a character device (a link to /dev/zero)" in reasons["zero-record"]
    assert "record.json is a folder" in reasons["dir-record"]


def test_a_record_json_over_the_size_limit_is_refused_before_it_is_read(good, tmp_path, object_dataset):
    _submission(good, tmp_path / "subs" / "huge", notes="n" * (2 << 20))
    accepted, rejected = rescore_submissions(tmp_path / "subs", {DATASET: object_dataset})
    assert accepted == [] and "record.json is" in rejected[0] and "more than the 1048576 allowed" in rejected[0]


def test_a_record_with_a_number_too_long_to_parse_is_a_submission_error():
    with pytest.raises(SubmissionError, match="f: record.json is not valid JSON"):
        parse_submission_record('{"name": ' + "1" * 5000 + "}", "f")


@pytest.mark.parametrize("parameters", ["1 | 2", -3, 1.5, True, [1]])
def test_a_parameter_count_that_is_not_a_count_is_rejected(good, parameters):
    record = {**json.loads((good[0] / "record.json").read_text()), "parameters": parameters}
    with pytest.raises(SubmissionError, match="'parameters' must be a non-negative integer or null"):
        parse_submission_record(json.dumps(record), "f")


def test_two_submissions_of_one_name_on_one_dataset_keep_only_the_first(good, tmp_path, object_dataset):
    for folder_name in ("a-first", "b-second"):
        _submission(good, tmp_path / "subs" / folder_name)
    accepted, rejected = rescore_submissions(tmp_path / "subs", {DATASET: object_dataset})
    assert len(accepted) == 1 and len(rejected) == 1
    assert rejected[0].startswith("b-second: ") and "a-first" in rejected[0] and "mean_d2d" in rejected[0]


def test_a_submission_claiming_another_version_of_the_dataset_is_rejected(good, tmp_path, object_dataset):
    _submission(good, tmp_path / "subs" / "v7", dataset_id=f"voxbench/{DATASET}-v7")
    accepted, rejected = rescore_submissions(tmp_path / "subs", {DATASET: object_dataset})
    assert accepted == [] and f"voxbench/{DATASET}-v7" in rejected[0] and f"voxbench/{DATASET}-v0" in rejected[0]


def test_a_submission_claiming_another_content_hash_is_rejected(good, tmp_path, object_dataset):
    _submission(good, tmp_path / "subs" / "stale", content_hash="0" * 64)
    accepted, rejected = rescore_submissions(tmp_path / "subs", {DATASET: object_dataset})
    assert accepted == [] and "made on content hash 000000000000" in rejected[0]
