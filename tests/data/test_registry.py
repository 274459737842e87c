"""Dataset directory, id-to-path mapping, resolve and list_datasets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from voxbench.data import dataset_dir, dataset_path, list_datasets, resolve

from ._helpers import standard_shards, write_dataset


def test_dataset_dir_from_env_or_home(monkeypatch, tmp_path):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "d"))
    assert dataset_dir() == tmp_path / "d"
    monkeypatch.delenv("VOXBENCH_DATA_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert dataset_dir() == tmp_path / "home" / ".voxbench" / "datasets"


def test_id_maps_to_a_file_under_the_dataset_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path))
    assert dataset_path("voxbench/forest-mini-v0") == tmp_path / "voxbench" / "forest-mini-v0.h5"
    with pytest.raises(ValueError, match="invalid dataset id"):
        dataset_path("forest-mini-v0")


def test_resolve_paths_and_ids(monkeypatch, tmp_path):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "store"))
    with pytest.raises(FileNotFoundError, match=r"'voxbench/forest-mini-v0' not found: no file .*forest-mini-v0\.h5"):
        resolve("voxbench/forest-mini-v0")
    assert resolve("voxbench/forest-mini-v0", must_exist=False) == tmp_path / "store" / "voxbench" / "forest-mini-v0.h5"
    local = tmp_path / "local.h5"
    local.write_bytes(b"x")
    assert resolve(local) == local and resolve(str(local)) == local
    with pytest.raises(FileNotFoundError, match="nothing.h5"):
        resolve(tmp_path / "nothing.h5")


def test_list_datasets_reports_id_path_counts_hash_and_unreadable_files(monkeypatch, tmp_path):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path))
    h = write_dataset("voxbench/unit-test-v0", standard_shards())
    (tmp_path / "voxbench" / "junk.h5").write_text("not hdf5")
    (tmp_path / "voxbench" / "half.h5.tmp").write_text("a staging file")
    rows = list_datasets()
    assert [Path(r["path"]).name for r in rows] == ["junk.h5", "unit-test-v0.h5"]
    junk, good = rows
    assert junk["dataset_id"] is None and junk["counts"] is None and "junk.h5" in junk["path"] and junk["error"]
    assert good == {
        "dataset_id": "voxbench/unit-test-v0",
        "path": str(tmp_path / "voxbench" / "unit-test-v0.h5"),
        "counts": {"train": 22, "val": 7},
        "content_hash": h,
    }
    assert json.loads(json.dumps(rows)) == rows
    assert list_datasets(tmp_path / "empty") == []
