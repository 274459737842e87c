"""Disk full while staging shards or finalising: one error naming the path and the free space, then a resume.

The limit is real: the child process runs under ``RLIMIT_FSIZE`` (with SIGXFSZ ignored, a write past
it fails with EFBIG exactly where a full disk fails with ENOSPC), no root needed.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import voxbench
from voxbench.data import DatasetWriter, open_dataset

from ._shards import METADATA, SHARDS

CHILD = Path(__file__).with_name("_disk_full_child.py")
ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join([str(Path(voxbench.__file__).parents[1]), os.environ.get("PYTHONPATH", "")]),
}

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="RLIMIT_FSIZE is POSIX")


@pytest.fixture(scope="module")
def reference_hash(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("reference") / "ref.h5"
    w = DatasetWriter(path, METADATA)
    for i, (tasks, frames) in enumerate(SHARDS):
        w.write_shard("train", i, tasks, frames)
    return w.finalize()


def _child(path: Path, mode: str, limit_bytes: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(CHILD), str(path), mode, str(limit_bytes)],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=120,
    )


def _resume_and_finish(path: Path) -> str:
    w = DatasetWriter(path, METADATA)
    done = w.done_shards("train")
    for i, (tasks, frames) in enumerate(SHARDS):
        if i not in done:
            w.write_shard("train", i, tasks, frames)
    return w.finalize()


def test_disk_full_while_staging_a_shard_is_one_error_and_the_run_resumes_to_the_same_hash(tmp_path, reference_hash):
    path = tmp_path / "full.h5"
    run = _child(path, "shards", 1_200_000)  # each staged shard adds ~335 kB: the 4th does not fit
    assert run.returncode == 3, run.stdout + run.stderr
    last = run.stdout.strip().splitlines()[-1]
    assert last.startswith("error DiskFullError: ") and f"{path}.tmp: no space left while staging train shard 3" in last
    assert "MB free on" in last and "keeps the 3 shards finished before" in last
    assert "Traceback" not in run.stderr and "Segmentation" not in run.stderr
    assert not path.exists()
    w = DatasetWriter(path, METADATA)
    assert w.done_shards("train") == {0, 1, 2}  # the staging file is resumable
    w.close()
    assert _resume_and_finish(path) == reference_hash


def test_disk_full_while_finalising_leaves_no_final_file_and_the_staging_file_finishes_later(tmp_path, reference_hash):
    path = tmp_path / "full.h5"
    run = _child(path, "finalize", 500_000)  # the final file is ~1.3 MB
    assert run.returncode == 3, run.stdout + run.stderr
    last = run.stdout.strip().splitlines()[-1]
    assert (
        last.startswith("error DiskFullError: ")
        and f"{path}.finalizing: no space left while writing the final file" in last
    )
    assert "keeps the 6 shards finished before" in last
    assert not path.exists() and not path.with_name(path.name + ".finalizing").exists()
    assert _resume_and_finish(path) == reference_hash
    with open_dataset(path, verify=True) as ds:
        assert len(ds["train"]) == 6 * 300


def test_a_split_with_no_task_fails_finalize_naming_it_and_why_its_candidates_were_dropped(tmp_path):
    from voxbench.data.schema import empty_tasks

    w = DatasetWriter(tmp_path / "empty.h5", METADATA)
    w.write_shard("train", 0, *SHARDS[0])
    w.write_shard(
        "test",
        0,
        empty_tasks(0, 8),
        {k: v[:0] for k, v in SHARDS[0][1].items()},
        dropped={"too_few_points": 41, "no_returns": 2},
    )
    with pytest.raises(
        ValueError,
        match=r"split 'test' of dataset voxbench/disk-full-test-v0 has no tasks "
        r"\(it is empty; dropped: 2 no returns, 41 too few points\)",
    ):
        w.finalize(require_tasks=True)
    assert w.finalize()  # the format allows an empty split; the generator does not


def test_a_write_that_fails_with_enospc_after_the_space_check_is_the_same_one_error(
    tmp_path, monkeypatch, reference_hash
):
    import errno

    from voxbench.data import DiskFullError, hdf5

    path = tmp_path / "race.h5"
    w = DatasetWriter(path, METADATA)
    w.write_shard("train", 0, *SHARDS[0])
    real = hdf5.fsync_file

    def full(f):  # another process filled the disk between the check and the write
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(hdf5, "fsync_file", full)
    with pytest.raises(
        DiskFullError,
        match=r"race.h5.tmp: no space left while staging train shard 1 .*"
        r"keeps the 1 shards finished before",
    ):
        w.write_shard("train", 1, *SHARDS[1])
    monkeypatch.setattr(hdf5, "fsync_file", real)
    assert _resume_and_finish(path) == reference_hash
