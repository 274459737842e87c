"""DatasetWriter: round trip, shard order, frame offsets, validation, resume after interruption, atomic finalize."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

from voxbench.data import DatasetCorruptError, DatasetWriter, content_hash, open_dataset
from voxbench.data.schema import FORMAT_VERSION, FRAME_FIELDS, TASK_FIELDS

from ._helpers import (
    N_POINTS,
    TRAIN_SIZES,
    expected_split,
    make_metadata,
    make_shards,
    make_tasks,
    standard_shards,
    write_dataset,
)

import voxbench

CHILD = Path(__file__).with_name("_writer_child.py")
# the child imports the same voxbench as this process, whatever the current directory
CHILD_ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join([str(Path(voxbench.__file__).parents[1]), os.environ.get("PYTHONPATH", "")]),
}


def test_round_trip_keeps_every_field_exactly(tmp_path):
    shards = standard_shards()
    h = write_dataset(tmp_path / "d.h5", shards)
    with open_dataset(tmp_path / "d.h5") as ds:
        assert ds.splits == ("train", "val")
        assert ds.metadata["counts"] == {"train": 22, "val": 7}
        assert ds.content_hash == h
        for split in ds.splits:
            tasks, frames = expected_split(shards[split])
            got = ds[split].arrays()
            assert list(got) == [f.name for f in TASK_FIELDS]
            for name, want in tasks.items():
                assert got[name].dtype == want.dtype, name
                np.testing.assert_array_equal(got[name], want, err_msg=name)
            got_frames = ds[split].frames()
            assert list(got_frames) == [f.name for f in FRAME_FIELDS]
            for name, want in frames.items():
                np.testing.assert_array_equal(got_frames[name], want, err_msg=name)
                assert got_frames[name].dtype == want.dtype


def test_frame_indices_are_offset_by_earlier_shards_frames(tmp_path):
    # shard frames: 2, 3, 1, 2 -> offsets 0, 2, 5, 6; local frame 0 of shard k becomes offsets[k]
    shards = make_shards(3, TRAIN_SIZES)
    for t, _ in shards:
        t["frame"][:] = 0
        t["frame"][-1] = 1 if len(_["T_correction"]) > 1 else 0
    write_dataset(tmp_path / "d.h5", {"train": shards}, order=[("train", i) for i in (3, 1, 0, 2)])
    with open_dataset(tmp_path / "d.h5") as ds:
        frame = ds["train"].arrays("frame")["frame"]
        assert frame.tolist() == [0, 0, 0, 0, 1] + [2] * 6 + [3] + [5] * 4 + [6] * 5 + [7]
        np.testing.assert_array_equal(ds["train"].shards, [0, 1, 2, 3])
        assert ds["train"].n_frames == 8
        ref = ds["train"].frames(["T_correction"])["T_correction"]
        np.testing.assert_array_equal(ref[5], shards[2][1]["T_correction"][0])


def test_objects_without_frames_offset_frame_by_tasks(tmp_path):
    shards = make_shards(4, [(3, 0), (2, 0)], with_frames=False)
    write_dataset(tmp_path / "o.h5", {"test": shards})
    with open_dataset(tmp_path / "o.h5") as ds:
        assert not ds["test"].has_frames and ds["test"].frames() == {}
        assert ds["test"].arrays("frame")["frame"].tolist() == [0, 1, 2, 3, 4]


def test_arrival_order_does_not_change_arrays_or_hash(tmp_path):
    shards = standard_shards()
    h1 = write_dataset(tmp_path / "a.h5", shards)
    order = [("val", 1), ("train", 2), ("train", 0), ("val", 0), ("train", 3), ("train", 1)]
    h2 = write_dataset(tmp_path / "b.h5", shards, order=order)
    assert h1 == h2
    with open_dataset(tmp_path / "a.h5") as a, open_dataset(tmp_path / "b.h5") as b:
        for split in ("train", "val"):
            for name, arr in a[split].arrays().items():
                np.testing.assert_array_equal(arr, b[split].arrays(name)[name])


def test_bad_field_is_rejected_by_name_and_leaves_written_shards_intact(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    reference = write_dataset(tmp_path / "ref.h5", {"train": shards})
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    w.write_shard("train", 0, *shards[0])
    tasks, frames = shards[1]
    bad_cases = [
        ({**tasks, "U": tasks["U"][:, :2]}, frames, "'U'"),
        ({**tasks, "eigvals": tasks["eigvals"].astype(np.float32)}, frames, "'eigvals'"),
        ({k: v for k, v in tasks.items() if k != "bias_label"}, frames, "bias_label"),
        ({**tasks, "points_ref": tasks["points_ref"][:, :, 0]}, frames, "'points_ref'"),
        ({**tasks, "count_ref": tasks["count_ref"][:-1]}, frames, "'count_ref'"),
        ({**tasks, "frame": tasks["frame"] + 10}, frames, "'frame'"),
        (tasks, {**frames, "T_correction": frames["T_correction"][:, :3]}, "'T_correction'"),
        (tasks, None, "frames"),  # the split's other shards have frames
    ]
    for bad_tasks, bad_frames, name in bad_cases:
        with pytest.raises(ValueError, match=name):
            w.write_shard("train", 1, bad_tasks, bad_frames)
        assert w.done_shards("train") == {0}
    with pytest.raises(ValueError, match="'points_ref' has 9 points per voxel"):  # metadata says 8
        w.write_shard(
            "train", 1, make_tasks(np.random.default_rng(0), 2, 1, n_points=9), {k: v[:1] for k, v in frames.items()}
        )
    with pytest.raises(ValueError, match="already written"):
        w.write_shard("train", 0, *shards[0])
    for i in (1, 2, 3):
        w.write_shard("train", i, *shards[i])
    assert w.finalize() == reference


def test_metadata_is_completed_by_the_writer(tmp_path):
    shards = standard_shards()
    w = DatasetWriter(tmp_path / "d.h5", make_metadata(dropped={"too_few_points": 3}))
    for split in shards:
        for i, (t, fr) in enumerate(shards[split]):
            w.write_shard(split, i, t, fr, dropped={"too_few_points": 1, "outside_grid": i})
    h = w.finalize()
    with open_dataset(tmp_path / "d.h5") as ds:
        m = ds.metadata
    assert m["counts"] == {"train": 22, "val": 7}
    assert m["dropped"] == {"too_few_points": 3 + 6, "outside_grid": (0 + 1 + 2 + 3) + (0 + 1)}
    assert m["content_hash"] == h and len(h) == 64
    assert m["format_version"] == FORMAT_VERSION and m["points_per_voxel"] == N_POINTS
    assert m["recipe"].startswith("name =") and "created" in m and "voxbench_version" in m


def test_finalize_refuses_to_overwrite_and_leaves_no_partial_file(tmp_path):
    shards = standard_shards()
    path = tmp_path / "d.h5"
    h = write_dataset(path, shards)
    with pytest.raises(FileExistsError, match=str(path)):
        DatasetWriter(path, make_metadata())
    # overwrite=True replaces it only at the end; the staging file is gone afterwards
    h2 = write_dataset(path, shards, overwrite=True)
    assert h2 == h and not path.with_name("d.h5.tmp").exists() and not path.with_name("d.h5.finalizing").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]


def test_finalize_rejects_missing_shards(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    for i in (0, 1, 3):
        w.write_shard("train", i, *shards[i])
    with pytest.raises(ValueError, match=r"split 'train' is incomplete: shards \[2\] missing"):
        w.finalize()
    with pytest.raises(ValueError, match=r"shards \[2, 4\] missing"):
        w.finalize(expected_shards={"train": 5})
    assert not (tmp_path / "d.h5").exists()
    w.write_shard("train", 2, *shards[2])
    assert w.finalize(expected_shards={"train": 4}) == write_dataset(tmp_path / "ref.h5", {"train": shards})


def test_abandoned_writer_resumes_to_the_same_hash(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    reference = write_dataset(tmp_path / "ref.h5", {"train": shards})
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    w.write_shard("train", 3, *shards[3])
    w.write_shard("train", 1, *shards[1])
    del w  # abandoned: no finalize, no close
    gc.collect()
    assert not (tmp_path / "d.h5").exists() and (tmp_path / "d.h5.tmp").exists()
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    assert w.done_shards("train") == {1, 3}
    for i in sorted(set(range(4)) - w.done_shards("train")):
        w.write_shard("train", i, *shards[i])
    assert w.finalize() == reference


def test_resume_false_discards_the_staging_file(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    w.write_shard("train", 0, *shards[0])
    w.close()
    w = DatasetWriter(tmp_path / "d.h5", make_metadata(), resume=False)
    assert w.done_shards("train") == set()
    w.close()


def test_resume_with_other_metadata_is_refused(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    w.write_shard("train", 0, *shards[0])
    w.close()
    with pytest.raises(ValueError, match=r"d\.h5\.tmp.*\['seed'\]"):
        DatasetWriter(tmp_path / "d.h5", make_metadata(seed=8))


def test_unreadable_staging_file_restarts_with_a_warning(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    reference = write_dataset(tmp_path / "ref.h5", {"train": shards})
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    w.write_shard("train", 0, *shards[0])
    w.close()
    tmp = tmp_path / "d.h5.tmp"
    size = tmp.stat().st_size
    with open(tmp, "r+b") as fh:
        fh.truncate(size // 3)
    with pytest.warns(RuntimeWarning, match=r"d\.h5\.tmp.*starting afresh"):
        w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    assert w.done_shards("train") == set()
    for i in range(4):
        w.write_shard("train", i, *shards[i])
    assert w.finalize() == reference


def test_damaged_staged_shard_is_dropped_with_a_warning_and_rewritten(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    reference = write_dataset(tmp_path / "ref.h5", {"train": shards})
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    for i in (0, 1):
        w.write_shard("train", i, *shards[i])
    w.close()
    tmp = tmp_path / "d.h5.tmp"
    with h5py.File(tmp, "r") as f:
        info = f["_shards/train/00000001/tasks/points_ref"].id.get_chunk_info(0)
    with open(tmp, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(4)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes(x ^ 0xFF for x in b))
    with pytest.warns(RuntimeWarning, match=r"train/00000001"):
        w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    assert w.done_shards("train") == {0}
    for i in (1, 2, 3):
        w.write_shard("train", i, *shards[i])
    assert w.finalize() == reference


@pytest.mark.parametrize("mode,count", [("create", 1), ("create", 35), ("flush", 1), ("flush", 2)])
def test_killed_writer_process_resumes_to_the_same_hash(tmp_path, mode, count):
    shards = make_shards(1, TRAIN_SIZES)
    reference = write_dataset(tmp_path / "ref.h5", {"train": shards})
    path = tmp_path / "d.h5"
    proc = subprocess.run(
        [sys.executable, str(CHILD), str(path), mode, str(count)],
        capture_output=True,
        text=True,
        timeout=60,
        env=CHILD_ENV,
    )
    assert proc.returncode == -9, proc.stderr  # killed by SIGKILL while writing shard 2
    assert proc.stdout.split() == ["done", "0", "done", "1"]
    assert not path.exists()
    w = DatasetWriter(path, make_metadata())  # may warn if the staging file was left unreadable
    done = w.done_shards("train")
    assert {0, 1} <= done <= {0, 1, 2}
    for i in sorted(set(range(4)) - done):
        w.write_shard("train", i, *shards[i])
    assert w.finalize() == reference
    assert content_hash(path) == reference


def test_writer_process_killed_at_a_random_moment_resumes_to_the_same_hash(tmp_path):
    sizes = [(100, 5)] * 10
    shards = make_shards(1, sizes)
    path = tmp_path / "d.h5"
    proc = subprocess.Popen(
        [sys.executable, str(CHILD), str(path), "none", "0"], stdout=subprocess.PIPE, text=True, env=CHILD_ENV
    )
    try:
        for line in proc.stdout:
            if line.strip() == "done 2":
                break
        proc.kill()
    finally:
        proc.wait(timeout=60)
        proc.stdout.close()
    with warnings.catch_warnings():  # the staging file may be left unreadable: a warning, then a fresh start
        warnings.simplefilter("ignore", RuntimeWarning)
        w = DatasetWriter(path, make_metadata())
    done = w.done_shards("train")
    assert {0, 1, 2} <= done
    for i in sorted(set(range(len(sizes))) - done):
        w.write_shard("train", i, *shards[i])
    h = w.finalize()
    assert h == write_dataset(tmp_path / "ref.h5", {"train": shards})


def test_writer_accepts_a_dataset_id_as_path(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "store"))
    shards = standard_shards()
    h = write_dataset("voxbench/unit-test-v0", shards)
    assert (tmp_path / "store" / "voxbench" / "unit-test-v0.h5").is_file()
    with open_dataset("voxbench/unit-test-v0") as ds:
        assert ds.content_hash == h
    with pytest.raises(ValueError, match="voxbench/other-v1"):
        DatasetWriter("voxbench/other-v1", make_metadata())


def test_families_without_a_sensor_or_class_names_are_accepted(tmp_path):
    meta = make_metadata(family="modelnet-uniform", sensor=None, class_names=None, description="objects")
    h = write_dataset(tmp_path / "o.h5", {"test": make_shards(4, [(3, 0)], with_frames=False)}, metadata=meta)
    with open_dataset(tmp_path / "o.h5") as ds:
        assert ds.metadata["sensor"] is None and ds.metadata["description"] == "objects" and ds.content_hash == h
        assert "class_name" not in ds["test"].to_dataframe()


def test_writer_rejects_bad_metadata_by_key(tmp_path):
    with pytest.raises(ValueError, match="forest-mini"):
        DatasetWriter(tmp_path / "d.h5", make_metadata(dataset_id="forest-mini"))
    with pytest.raises(ValueError, match="bias_threshold_m"):
        DatasetWriter(tmp_path / "d.h5", make_metadata(bias_threshold_m=-1))
    meta = make_metadata()
    del meta["recipe"]
    with pytest.raises(ValueError, match="recipe"):
        DatasetWriter(tmp_path / "d.h5", meta)
    with pytest.raises(ValueError, match="split"):
        w = DatasetWriter(tmp_path / "d.h5", make_metadata())
        w.write_shard("_shards", 0, *make_shards(1, [(2, 1)])[0])


def test_finalize_after_a_crash_during_finalize_replaces_the_leftover(tmp_path):
    shards = standard_shards()
    reference = write_dataset(tmp_path / "ref.h5", shards)
    path = tmp_path / "d.h5"
    w = DatasetWriter(path, make_metadata())
    for split in shards:
        for i, (t, fr) in enumerate(shards[split]):
            w.write_shard(split, i, t, fr)
    path.with_name("d.h5.finalizing").write_bytes(b"half a file from a killed finalize")
    assert w.finalize() == reference
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5", "ref.h5"]


def test_staging_file_held_by_a_live_writer_is_not_taken_over(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    w.write_shard("train", 0, *shards[0])
    code = (
        "import sys; sys.path.insert(0, sys.argv[2]); from _helpers import make_metadata\n"
        "from voxbench.data import DatasetWriter\n"
        "try:\n    DatasetWriter(sys.argv[1], make_metadata())\n"
        "except BlockingIOError as e:\n    print('refused:', e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "d.h5"), str(CHILD.parent)],
        capture_output=True,
        text=True,
        timeout=60,
        env=CHILD_ENV,
    )
    assert "refused:" in out.stdout and "d.h5.tmp is open in another process" in out.stdout, out.stderr
    w.write_shard("train", 1, *shards[1])  # the live writer's file is untouched
    assert w.done_shards("train") == {0, 1}
    w.close()


def test_staged_data_changed_before_finalize_is_caught_and_dropped(tmp_path):
    shards = make_shards(1, TRAIN_SIZES)
    reference = write_dataset(tmp_path / "ref.h5", {"train": shards})
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    for i in range(4):
        w.write_shard("train", i, *shards[i])
    w._file["_shards/train/00000002/tasks/t_true"][0, 0] += 1.0  # e.g. a disk error after the shard was checked
    with pytest.raises(DatasetCorruptError, match=r"d\.h5\.tmp: staged shards \['train/2'\]"):
        w.finalize()
    assert not (tmp_path / "d.h5").exists() and w.done_shards("train") == {0, 1, 3}
    w.write_shard("train", 2, *shards[2])
    assert w.finalize() == reference


def test_empty_shards_and_an_empty_split_round_trip(tmp_path):
    shards = {"train": make_shards(7, [(3, 1), (0, 1), (2, 2)]), "val": make_shards(8, [(0, 1), (0, 2)])}
    h = write_dataset(tmp_path / "e.h5", shards)
    with open_dataset(tmp_path / "e.h5", verify=True) as ds:
        assert ds.metadata["counts"] == {"train": 5, "val": 0} and ds.content_hash == h
        assert ds["train"].n_frames == 4
        np.testing.assert_array_equal(ds["train"].arrays("frame")["frame"][3:], shards["train"][2][0]["frame"] + 2)
        val = ds["val"].arrays()
        assert len(ds["val"]) == 0 and val["points_ref"].shape == (0, N_POINTS, 3) and ds["val"].n_frames == 3
        assert len(ds["val"].batch()) == 0 and len(ds["val"].to_dataframe()) == 0


def test_shard_units_survive_a_resume_and_discarded_shards_are_written_again(tmp_path):
    out = tmp_path / "d.h5"
    shards = make_shards(5, [(3, 2), (4, 2)])
    w = DatasetWriter(out, make_metadata())
    w.write_shard("train", 0, *shards[0], units=(0, 3))
    w.write_shard("train", 1, *shards[1])  # no range given
    with pytest.raises(ValueError, match=r"train shard 2: units must be a range \(start, stop\)"):
        w.write_shard("train", 2, *shards[1], units=(5, 2))
    w.close()
    w = DatasetWriter(out, make_metadata())
    assert w.shard_units("train") == {0: (0, 3), 1: None}
    with pytest.raises(ValueError, match=r"train shards \[7\] are not written"):
        w.discard_shards("train", [7])
    w.discard_shards("train", [1])
    assert w.done_shards("train") == {0}
    w.close()
    w = DatasetWriter(out, make_metadata())  # the discard is on disk
    assert w.done_shards("train") == {0}
    w.write_shard("train", 1, *shards[1], units=(3, 7))
    assert w.shard_units("train") == {0: (0, 3), 1: (3, 7)}
    w.finalize()
    ref = write_dataset(tmp_path / "ref.h5", {"train": shards})
    assert content_hash(out) == ref


@pytest.mark.parametrize("encode_threads", [0, 1, 3])
def test_finalize_gives_the_same_file_content_whatever_encodes_the_chunks(tmp_path, encode_threads):
    shards = standard_shards()
    ref = write_dataset(tmp_path / "ref.h5", shards, chunk_tasks=4)  # a thread per core, several chunks a field
    w = DatasetWriter(tmp_path / "d.h5", make_metadata(), chunk_tasks=4)
    for split in shards:
        for i, (tasks, frames) in enumerate(shards[split]):
            w.write_shard(split, i, tasks, frames)
    assert w.finalize(encode_threads=encode_threads) == ref
    with open_dataset(tmp_path / "d.h5", verify=True) as a, open_dataset(tmp_path / "ref.h5", verify=True) as b:
        for split in ("train", "val"):
            ta, tb = a[split].arrays(), b[split].arrays()
            for key in ta:
                np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)


def test_finalize_refuses_a_bad_thread_count_and_keeps_the_shards(tmp_path):
    w = DatasetWriter(tmp_path / "d.h5", make_metadata())
    tasks, frames = make_shards(1, [(3, 1)])[0]
    w.write_shard("train", 0, tasks, frames)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="encode_threads must be None or an integer >= 0"):
            w.finalize(encode_threads=bad)
    assert w.done_shards("train") == {0}
    w.finalize(encode_threads=2)
