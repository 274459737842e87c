"""Finalising a dataset file: the order of the staged shards (checked complete), and their consolidation into the
final file, split by split and field by field, feeding the content hash and the fingerprint from the same rows."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext

import h5py
import numpy as np

from voxbench.data import hdf5
from voxbench.data.chunks import RowWriter
from voxbench.data.fingerprint import FingerprintAccumulator
from voxbench.data.hashing import ContentHasher
from voxbench.data.schema import FRAME_FIELDS, TASK_FIELDS


COPY_BLOCK_BYTES = 16 << 20


def finalize_threads() -> int:
    """Threads that encode the final file's chunks: the cores this process may run on (at most 8)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(8, cores))


def shard_layout(done: dict, expected_shards, allow_gaps: bool, path) -> dict[str, list[int]]:
    """{split: its shard indices in order} of the finished shards ``done`` ({split: {index: record}}), checked against
    ``expected_shards`` ({split: count}; None: 0..max, or any with ``allow_gaps``); ValueError naming ``path`` and
    what is missing otherwise."""
    if not done:
        raise ValueError(f"{path}: no shards written, nothing to finalize")
    if expected_shards is not None:
        missing_splits = sorted(set(expected_shards) - set(done))
        extra_splits = sorted(set(done) - set(expected_shards))
        if missing_splits or extra_splits:
            raise ValueError(f"{path}: splits {missing_splits} have no shards, splits {extra_splits} were not expected")
    order = {}
    for split, shards in done.items():
        idx = sorted(shards)
        want = (
            range(expected_shards[split])
            if expected_shards is not None
            else (None if allow_gaps else range(idx[-1] + 1))
        )
        if want is not None and idx != list(want):
            missing = sorted(set(want) - set(idx))
            extra = sorted(set(idx) - set(want))
            raise ValueError(
                f"{path}: split {split!r} is incomplete: shards {missing[:20]} missing"
                + (f", shards {extra[:20]} unexpected" if extra else "")
                + "; write them (or pass allow_gaps=True)"
            )
        order[split] = idx
    return order


def consolidate_shards(
    src: h5py.File,
    out: h5py.File,
    order: dict[str, list[int]],
    hasher: ContentHasher,
    encode_threads,
    fingerprint: FingerprintAccumulator | None = None,
    *,
    done: dict,
    path,
    points_per_voxel: int,
    compression,
    compression_opts,
    chunk_tasks: int,
) -> dict:
    """Write each split's fields, shard after shard, into ``out``; feed the hashes (and the fingerprint, from the
    same rows); return per-shard digests. ``done``: {split: {index: record}} of the finished shards.

    gzip chunks are encoded on ``encode_threads`` threads (None: one per core) while this thread reads and
    hashes the next rows (:class:`~voxbench.data.chunks.RowWriter`): the generation's workers have finished
    by now. 0: HDF5 filters each chunk in this thread, as h5py writes.
    """
    n_threads = finalize_threads() if encode_threads is None else int(encode_threads)
    pool_or_none = (
        ThreadPoolExecutor(n_threads, thread_name_prefix="voxbench-finalize") if n_threads > 0 else nullcontext()
    )
    with pool_or_none as pool:
        shards_root = src[hdf5.SHARDS_GROUP]
        digests = {(s, i): ContentHasher() for s in order for i in order[s]}
        for split in sorted(order):
            recs = [done[split][i] for i in order[split]]
            has_frames = recs[0].n_frames >= 0
            task_off = np.concatenate([[0], np.cumsum([r.n_tasks for r in recs])]).astype(np.int64)
            frame_off = np.concatenate([[0], np.cumsum([max(r.n_frames, 0) for r in recs])]).astype(np.int64)
            frame_base = frame_off if has_frames else task_off
            if frame_base[-1] > np.iinfo(np.int32).max:
                raise ValueError(f"{path}: split {split!r} has more rows than an int32 'frame' index can address")
            g = out.create_group(split)
            g.attrs["shards"] = np.asarray(order[split], dtype=np.int64)
            g.attrs["shard_task_offsets"] = task_off
            g.attrs["shard_frame_offsets"] = frame_off if has_frames else np.full(len(recs) + 1, -1, np.int64)
            groups = (("tasks", TASK_FIELDS, task_off),) + (
                (("frames", FRAME_FIELDS, frame_off),) if has_frames else ()
            )
            for group, fields, offsets in groups:
                sub = g.create_group(group)
                n_points = points_per_voxel
                for fld in fields:
                    shape = (int(offsets[-1]), *fld.concrete_shape(n_points))
                    dset = hdf5.create_array(
                        sub,
                        fld.name,
                        shape,
                        fld.dtype,
                        compression=compression,
                        compression_opts=compression_opts,
                        chunk_tasks=chunk_tasks,
                    )
                    hasher.begin_array(split, group, fld.name, fld.dtype, shape)
                    rows = RowWriter(dset, pool, COPY_BLOCK_BYTES)
                    for k, idx in enumerate(order[split]):
                        a = shards_root[split][f"{idx:08d}"][group][fld.name][()]
                        h = digests[(split, idx)]
                        h.begin_array("shard", group, fld.name, a.dtype, a.shape)
                        h.update(a)
                        if group == "tasks" and fld.name == "frame":
                            a = (a.astype(np.int64) + frame_base[k]).astype(np.int32)
                        hasher.update(a)
                        if fingerprint is not None:
                            fingerprint.add(split, group, fld.name, a)
                        rows.write(a)
                    rows.close()
        return digests
