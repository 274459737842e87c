"""Fault injection into leaderboard submissions: every malformed one rejected with its reason, the rest scored."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from voxbench.data import open_dataset
from voxbench.leaderboard import (
    SubmissionError,
    evaluate_submission,
    read_submission_arrays,
    rejected_frame,
    rescore_submission,
    rescore_submissions,
)

BASELINES = Path(__file__).resolve().parents[2] / "baselines"
N_TASKS = 12  # conftest's object dataset


@pytest.fixture(scope="module")
def good(object_dataset, tmp_path_factory):
    """A real submission (mean_d2d on the object dataset) and its record."""
    folder = tmp_path_factory.mktemp("submissions") / "good"
    record = evaluate_submission(str(BASELINES / "mean_d2d"), object_dataset, out=folder)
    return folder, record


def _copy(good_folder: Path, dest: Path, record_text: str | None = None, arrays: dict | None = None) -> Path:
    dest.mkdir(parents=True)
    (dest / "record.json").write_text(
        record_text if record_text is not None else (good_folder / "record.json").read_text()
    )
    if arrays is None:
        (dest / "predictions.npz").write_bytes((good_folder / "predictions.npz").read_bytes())
    else:
        np.savez_compressed(dest / "predictions.npz", **arrays)
    return dest


def _edited(good_folder: Path, **changes) -> str:
    record = json.loads((good_folder / "record.json").read_text())
    record.update(changes)
    return json.dumps(record)


def _npz_with_header(path: Path, name: str, shape: tuple, body: bytes) -> None:
    """A deflated npz whose member ``name`` announces ``shape`` (float64) but holds only ``body``."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(f"{name}.npy", buf.getvalue() + body)


def test_every_malformed_submission_is_rejected_with_its_reason_and_the_good_one_is_scored(
    good, object_dataset, tmp_path
):
    folder, record = good
    datasets = {"envtest-objects": object_dataset}
    t = np.zeros((N_TASKS, 3))
    cases = {
        "unknown-split": (_edited(folder, split="holdout"), None, "no split 'holdout'"),
        "int-dataset-id": (_edited(folder, dataset_id=7), None, "'dataset_id' must be a string"),
        "json-string": (json.dumps("voxbench/envtest-objects-v0"), None, "holds a JSON str, expected an object"),
        "json-list": (json.dumps([1, 2]), None, "holds a JSON list"),
        "zero-d-extra": (None, {"translation": t, "note": np.array(3.0)}, "['note.npy'], only"),
        "extra-right-length": (None, {"translation": t, "bias_score_v2": np.zeros(N_TASKS)}, "bias_score_v2"),
        "zero-d-translation": (None, {"translation": np.array(1.0)}, "a 0-d array"),
        "huge-translation": (None, {"translation": np.full((N_TASKS, 3), 1e300)}, "beyond"),
        "inf-score": (None, {"bias_score": np.r_[np.inf, np.zeros(N_TASKS - 1)]}, "bias_score is not finite at task 0"),
        "strings": (None, {"translation": np.full((N_TASKS, 3), "a")}, "expected real numbers"),
    }
    for name, (text, arrays, _) in cases.items():
        _copy(folder, tmp_path / name, text, arrays)
    bomb = _copy(folder, tmp_path / "bomb")
    _npz_with_header(bomb / "predictions.npz", "translation", (10**9, 3), b"\0" * 64)
    (tmp_path / "not-zip").mkdir()
    (tmp_path / "not-zip" / "record.json").write_text((folder / "record.json").read_text())
    (tmp_path / "not-zip" / "predictions.npz").write_bytes(b"PK\x03\x04 truncated")
    _copy(folder, tmp_path / "zz-good")

    accepted, rejected = rescore_submissions(tmp_path, datasets)
    assert [a["name"] for a in accepted] == [record["name"]]
    assert accepted[0]["metrics"]["rms_full_m"] == pytest.approx(record["metrics"]["rms_full_m"])
    reasons = {r.split(":", 1)[0]: r for r in rejected}
    assert set(reasons) == set(cases) | {"bomb", "not-zip"}
    for name, (_, _, why) in cases.items():
        assert why in reasons[name], (name, reasons[name])
    assert "shape (1000000000, 3)" in reasons["bomb"] and "the split has 12 tasks" in reasons["bomb"]
    assert "predictions.npz unreadable" in reasons["not-zip"]
    table = rejected_frame(rejected)
    assert sorted(table["submission"]) == sorted(reasons) and all(table["reason"].str.len() > 0)


def test_an_npz_that_would_decompress_to_a_huge_array_is_refused_by_its_header(tmp_path):
    import tracemalloc

    path = tmp_path / "predictions.npz"
    _npz_with_header(path, "bias_score", (10**9,), b"\0" * 8)
    tracemalloc.start()
    with pytest.raises(SubmissionError, match=r"bias_score has shape \(1000000000,\)"):
        read_submission_arrays(path, 12, "bomb")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 50 << 20  # refused before anything of its 8 GB was allocated


def test_a_submission_of_the_right_shape_is_loaded_as_float64(tmp_path):
    path = tmp_path / "predictions.npz"
    np.savez(path, translation=np.ones((4, 3), np.float32), bias_score=np.arange(4))
    arrays = read_submission_arrays(path, 4, "ok")
    assert arrays["translation"].dtype == np.float64 and arrays["bias_score"].tolist() == [0, 1, 2, 3]


def test_rescoring_a_submission_of_another_split_than_the_dataset_has_names_both(good, object_dataset, tmp_path):
    folder, _ = good
    bad = _copy(folder, tmp_path / "val-split", _edited(folder, split="val"))
    with open_dataset(object_dataset) as ds:
        assert "val" not in ds.splits
    with pytest.raises(
        SubmissionError, match=r"val-split: voxbench/envtest-objects-v0 has no split 'val' \(\['test'\]\)"
    ):
        rescore_submission(bad, {"envtest-objects": object_dataset})
