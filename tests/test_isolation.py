"""The suite never sees the user's own home, data folder or cache (tests/conftest.py)."""

import os
from pathlib import Path

from voxbench.data.registry import dataset_dir, list_datasets

_seen: dict[str, str] = {}


def _folders() -> dict[str, str]:
    return {name: os.environ[name] for name in ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR")}


def test_a_test_starts_with_an_empty_data_folder_of_its_own(tmp_path):
    folders = _folders()
    assert Path.home() == Path(folders["HOME"]) and not any(Path.home().iterdir())
    assert dataset_dir() == Path(folders["VOXBENCH_DATA_DIR"]) and list_datasets() == []
    _seen.update(folders)
    # what a test writes stays its own
    (Path.home() / ".voxbench" / "datasets").mkdir(parents=True)
    (Path.home() / ".voxbench" / "datasets" / "forest-mini-v3.h5").write_bytes(b"not a dataset")


def test_the_next_test_gets_other_folders():
    folders = _folders()
    assert _seen, "runs after the test above"
    assert all(folders[name] != _seen[name] for name in ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR"))
    assert not (Path.home() / ".voxbench").exists() and list_datasets() == []
