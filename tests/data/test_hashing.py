"""Content hash: its byte stream pinned by hand, invariance to arrival order and compression, sensitivity."""

from __future__ import annotations

import hashlib
import json

import h5py
import numpy as np
import pytest

from voxbench.data.task_digests import cpu_kind

from voxbench.data import content_hash, open_dataset
from voxbench.data.hashing import ContentHasher, shard_digest
from voxbench.data.schema import FRAME_FIELDS, TASK_FIELDS

from ._helpers import expected_split, make_metadata, standard_shards, write_dataset


def _hand_hash(meta: dict, splits: dict) -> str:
    """The documented stream: preamble, canonical content metadata, then each array's header and bytes."""
    excluded = {"content_hash", "created", "voxbench_version", "provenance", "fingerprint"}
    content = {k: v for k, v in meta.items() if k not in excluded}
    stream = [
        b"voxbench-content-v1\n",
        b"metadata " + json.dumps(content, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode() + b"\n",
    ]
    for split in sorted(splits):
        tasks, frames = splits[split]
        for group, fields, arrays in (("tasks", TASK_FIELDS, tasks), ("frames", FRAME_FIELDS, frames)):
            if arrays is None:
                continue
            for f in fields:
                a = arrays[f.name]
                stream.append(f"array {split}/{group}/{f.name} {a.dtype.str} {','.join(map(str, a.shape))}\n".encode())
                stream.append(a.astype(a.dtype.newbyteorder("<")).tobytes(order="C"))
    return hashlib.sha256(b"".join(stream)).hexdigest()


def test_hash_is_the_documented_sha256_stream(tmp_path):
    shards = standard_shards()
    h = write_dataset(tmp_path / "d.h5", shards)
    with open_dataset(tmp_path / "d.h5") as ds:
        meta = ds.metadata
    assert h == _hand_hash(meta, {s: expected_split(shards[s]) for s in shards})
    assert content_hash(tmp_path / "d.h5") == h


def test_same_arrays_same_hash_whatever_order_compression_and_chunks(tmp_path):
    shards = standard_shards()
    runs = [
        (None, dict(compression="gzip")),
        ([("train", 3), ("val", 1), ("train", 0), ("train", 2), ("val", 0), ("train", 1)], dict(compression="lzf")),
        (
            [("val", 0), ("train", 1), ("train", 3), ("train", 0), ("val", 1), ("train", 2)],
            dict(compression=None, chunk_tasks=3),
        ),
        (None, dict(compression="gzip", compression_opts=9, chunk_tasks=1)),
    ]
    hashes = []
    for k, (order, kwargs) in enumerate(runs):
        path = tmp_path / f"d{k}.h5"
        hashes.append(write_dataset(path, shards, order=order, **kwargs))
        assert content_hash(path) == hashes[-1]
    assert len(set(hashes)) == 1
    with h5py.File(tmp_path / "d0.h5") as a, h5py.File(tmp_path / "d1.h5") as b:
        assert a["train/tasks/points_ref"].compression == "gzip" and b["train/tasks/points_ref"].compression == "lzf"


def test_provenance_and_creation_time_do_not_enter_the_hash(tmp_path):
    shards = standard_shards()
    h1 = write_dataset(tmp_path / "a.h5", shards, metadata=make_metadata(provenance={"host": "a", "wall_s": 1.0}))
    h2 = write_dataset(tmp_path / "b.h5", shards, metadata=make_metadata(provenance={"host": "b"}))
    assert h1 == h2
    with open_dataset(tmp_path / "a.h5") as ds:
        # the writer adds the CPU kind the arrays were made on
        assert ds.metadata["provenance"] == {"host": "a", "wall_s": 1.0, "cpu": cpu_kind()}


@pytest.mark.parametrize("field", ["points_new", "L", "frame", "bias_label", "class_id"])
def test_a_changed_task_value_changes_the_hash(tmp_path, field):
    shards = standard_shards()
    h = write_dataset(tmp_path / "a.h5", shards)
    tasks = shards["val"][1][0]
    a = tasks[field]
    flat = a.reshape(-1)
    if a.dtype == bool:
        flat[0] = not flat[0]
    elif field == "frame":  # stays a valid index into the shard's 2 frames
        flat[0] = 1 - flat[0]
    else:
        flat[0] += 1
    assert write_dataset(tmp_path / "b.h5", shards) != h


def test_a_changed_frame_value_or_content_metadata_changes_the_hash(tmp_path):
    shards = standard_shards()
    h = write_dataset(tmp_path / "a.h5", shards)
    assert write_dataset(tmp_path / "b.h5", shards, metadata=make_metadata(bias_threshold_m=0.06)) != h
    assert write_dataset(tmp_path / "c.h5", shards, metadata=make_metadata(recipe="other")) != h
    shards["train"][2][1]["speed_mps"][0] += 1e-9
    assert write_dataset(tmp_path / "d.h5", shards) != h


def test_moving_rows_between_splits_changes_the_hash(tmp_path):
    shards = standard_shards()
    h = write_dataset(tmp_path / "a.h5", shards)
    renamed = {"train": shards["train"], "zval": shards["val"]}
    assert write_dataset(tmp_path / "b.h5", renamed) != h


def test_hasher_refuses_short_or_long_arrays():
    h = ContentHasher({"a": 1})
    h.begin_array("s", "tasks", "x", np.float64, (2, 3))
    h.update(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="s/tasks/x is missing 24 bytes"):
        h.hexdigest()
    h.update(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="more bytes"):
        h.update(np.zeros(1))


def test_shard_digest_depends_on_values():
    ((tasks, frames),) = standard_shards()["val"][:1]
    d = shard_digest(tasks, frames)
    assert d == shard_digest({k: v.copy() for k, v in tasks.items()}, frames)
    tasks["voxel"][0] += 1
    assert shard_digest(tasks, frames) != d
