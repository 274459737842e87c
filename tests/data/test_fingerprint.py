"""The statistical fingerprint (voxbench.data.fingerprint): counts, means and RMS per split, and their comparison."""

import copy
import json
import math

import h5py
import numpy as np
import pytest

from voxbench.data import DatasetWriter, open_dataset
from voxbench.data.fingerprint import (
    DEFAULT_TOLERANCE,
    FingerprintTolerance,
    compare_fingerprints,
    compute_fingerprint,
)
from voxbench.data.schema import empty_tasks

from ._helpers import make_frames, make_metadata

N = 8


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    for name in ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR"):
        monkeypatch.setenv(name, str(tmp_path / name.lower()))


def _hand_split():
    """A test split of 4 tasks in two shards of one frame and two tasks each, values chosen by hand."""
    rng = np.random.default_rng(0)
    shards = []
    values = [
        # t_true x, count_ref, bias_label, overlap, range_m
        [(1.0, 10, True, 0.5, 4.0), (3.0, 20, False, float("nan"), 6.0)],
        [(-1.0, 30, False, 0.25, 8.0), (1.0, 40, True, 0.75, 10.0)],
    ]
    for k, rows in enumerate(values):
        tasks = empty_tasks(2, N)
        for i, (tx, count, biased, overlap, rng_m) in enumerate(rows):
            tasks["t_true"][i] = (tx, 0.0, -2.0 * tx)
            tasks["count_ref"][i] = count
            tasks["bias_label"][i] = biased
            tasks["overlap"][i] = overlap
            tasks["range_m"][i] = rng_m
            tasks["frame"][i] = 0
        frames = make_frames(rng, 1)
        frames["speed_mps"][:] = 10.0 * (k + 1)
        frames["n_voxels"][:] = 2
        shards.append((tasks, frames))
    return shards


def _write(path, shards, **meta):
    w = DatasetWriter(path, make_metadata(**meta))
    for i, (tasks, frames) in enumerate(shards):
        w.write_shard("test", i, tasks, frames)
    return w.finalize()


def test_the_fingerprint_of_a_hand_made_split(tmp_path):
    _write(tmp_path / "d.h5", _hand_split())
    with open_dataset(tmp_path / "d.h5") as ds:
        fp = ds.metadata["fingerprint"]
    s = fp["splits"]["test"]
    assert s["tasks"] == 4 and s["frames"] == 2 and s["bias_share"] == 0.5
    f = s["fields"]
    # t_true: x = 1, 3, -1, 1; y = 0; z = -2 x
    assert f["t_true"]["n"] == 4
    assert f["t_true"]["mean"] == pytest.approx([1.0, 0.0, -2.0])
    assert f["t_true"]["rms"] == pytest.approx([math.sqrt(3.0), 0.0, 2.0 * math.sqrt(3.0)])
    assert f["count_ref"]["mean"] == 25.0 and f["count_ref"]["rms"] == pytest.approx(math.sqrt(750.0))
    assert f["range_m"]["mean"] == 7.0 and f["range_m"]["rms"] == pytest.approx(math.sqrt(54.0))
    # a NaN cause: the finite rows only
    assert f["overlap"]["n"] == 3 and f["overlap"]["mean"] == pytest.approx(0.5)
    assert f["overlap"]["rms"] == pytest.approx(math.sqrt((0.25 + 0.0625 + 0.5625) / 3))
    assert f["frames.speed_mps"] == {"n": 2, "mean": 15.0, "rms": pytest.approx(math.sqrt(250.0))}
    assert f["frames.n_voxels"]["mean"] == 2.0
    # the same, computed again from the file's arrays
    assert compare_fingerprints(fp, compute_fingerprint(tmp_path / "d.h5")).ok
    assert compute_fingerprint(tmp_path / "d.h5")["splits"]["test"]["fields"]["t_true"]["mean"] == pytest.approx(
        [1.0, 0.0, -2.0]
    )


def test_the_fingerprint_is_not_part_of_the_content_hash(tmp_path):
    h = _write(tmp_path / "d.h5", _hand_split())
    with h5py.File(tmp_path / "d.h5", "r+") as f:
        meta = json.loads(f.attrs["metadata"])
        meta["fingerprint"]["splits"]["test"]["tasks"] = 99
        f.attrs["metadata"] = json.dumps(meta)
    with open_dataset(tmp_path / "d.h5", verify=True) as ds:  # still verifies
        assert ds.content_hash == h and ds.metadata["fingerprint"]["splits"]["test"]["tasks"] == 99
    # a fingerprint passed in by a caller is replaced by the writer's own
    shards = _hand_split()
    assert _write(tmp_path / "e.h5", shards, fingerprint={"splits": {}}) == h
    with open_dataset(tmp_path / "e.h5") as ds:
        assert ds.metadata["fingerprint"]["splits"]["test"]["tasks"] == 4


def _fp(**test):
    split = {"tasks": 2000, "frames": 10, "bias_share": 0.2, "fields": {}}
    split["fields"]["t_true"] = {"n": 2000, "mean": [0.00002, 0.5, -1.0], "rms": [0.02, 0.6, 1.0]}
    split["fields"]["range_m"] = {"n": 2000, "mean": 12.0, "rms": 15.0}
    split.update(test)
    return {"version": 1, "splits": {"test": split}}


def _row(report, quantity):
    (row,) = [r for r in report.rows if r.quantity == quantity]
    return row


def test_compare_fingerprints_applies_the_stated_tolerance():
    a = _fp()
    same = compare_fingerprints(a, copy.deepcopy(a))
    # tasks, frames, bias share; t_true's n, 3 means, 3 RMS; range_m's n, mean, RMS
    assert same.ok and len(same.rows) == 3 + (1 + 3 + 3) + 3
    b = copy.deepcopy(a)
    b["splits"]["test"]["fields"]["range_m"]["mean"] = 12.0 * 1.009  # 0.9 %: within 1 %
    b["splits"]["test"]["fields"]["t_true"]["mean"][0] = -0.00007  # near zero: the 1e-4 floor
    b["splits"]["test"]["tasks"] = 2002  # 0.1 % of 2002 = 2.002
    assert compare_fingerprints(a, b).ok
    b["splits"]["test"]["fields"]["range_m"]["rms"] = 15.0 * 1.02  # 2 %: outside
    b["splits"]["test"]["fields"]["t_true"]["mean"][0] = 0.00013  # 1.1e-4 apart: outside the floor
    b["splits"]["test"]["tasks"] = 2003
    report = compare_fingerprints(a, b, labels=("card", "dataset"))
    assert not report.ok
    assert {r.quantity for r in report.outside} == {"range_m.rms", "t_true.mean[0]", "tasks"}
    row = _row(report, "range_m.rms")
    assert row.a == 15.0 and row.b == pytest.approx(15.3) and row.allowed == pytest.approx(0.153)
    text = report.format()
    assert "10 of 13 quantities within tolerance" in text and "outside tolerance:" in text
    assert "test range_m.rms: card 15, dataset 15.3, differ by 0.3 (allowed 0.153)" in text
    assert "1% relative or 0.0001 absolute, counts 0.1%" in text
    # a looser tolerance lets them through
    assert compare_fingerprints(
        a, b, tolerance=FingerprintTolerance(relative=0.03, absolute=2e-4, count_relative=0.01)
    ).ok


def test_counts_are_exact_below_a_thousand_and_a_missing_split_disagrees():
    a, b = _fp(tasks=999), _fp(tasks=1000)
    assert _row(compare_fingerprints(a, b), "tasks").within  # 0.1 % of 1000 = 1
    assert not _row(compare_fingerprints(_fp(tasks=100), _fp(tasks=101)), "tasks").within
    assert not _row(compare_fingerprints(_fp(frames=10), _fp(frames=11)), "frames").within
    c = copy.deepcopy(a)
    c["splits"]["val"] = c["splits"]["test"]
    report = compare_fingerprints(a, c)
    assert not report.ok and {r.split for r in report.outside} == {"val"}
    assert "val tasks: a absent, b 999" in report.format()
    # a field with no finite row on either side agrees; on one side only it does not
    d, e = _fp(), _fp()
    d["splits"]["test"]["fields"]["overlap"] = {"n": 0, "mean": None, "rms": None}
    e["splits"]["test"]["fields"]["overlap"] = {"n": 0, "mean": None, "rms": None}
    assert compare_fingerprints(d, e).ok
    e["splits"]["test"]["fields"]["overlap"] = {"n": 2000, "mean": 0.5, "rms": 0.6}
    assert {r.quantity for r in compare_fingerprints(d, e).outside} == {"overlap.n", "overlap.mean", "overlap.rms"}
    assert DEFAULT_TOLERANCE == FingerprintTolerance(0.01, 1e-4, 0.001)
    with pytest.raises(ValueError, match="relative must be a number >= 0"):
        FingerprintTolerance(relative=-1)


def test_splits_limits_the_comparison_to_the_splits_named_and_one_named_but_absent_disagrees():
    full, release = _fp(), _fp()
    full["splits"]["train"] = {**copy.deepcopy(full["splits"]["test"]), "tasks": 8000}  # the card: every split
    assert {r.split for r in compare_fingerprints(full, release).outside} == {"train"}  # all splits: train absent
    only_test = compare_fingerprints(full, release, splits=["test"])
    assert only_test.ok and {r.split for r in only_test.rows} == {"test"} and len(only_test.rows) == 13
    assert compare_fingerprints(full, release, splits="test").ok
    release["splits"]["test"]["bias_share"] = 0.3  # what is compared is still compared
    assert {r.quantity for r in compare_fingerprints(full, release, splits=["test"]).outside} == {"bias_share"}
    full["splits"]["val"] = copy.deepcopy(full["splits"]["test"])
    missing = compare_fingerprints(full, release, splits=["test", "val"])  # val named, on one side only
    assert {r.split for r in missing.outside} == {"test", "val"} and "val tasks: a 2000, b absent" in missing.format()
