"""HDF5 layout of a voxbench dataset file and the low-level h5py helpers the writer and reader share.

A finished file (``<name>.h5``)::

    /                         attrs: metadata (JSON record, see voxbench.data.metadata)
    /<split>/                 attrs: shards (K,) int64 finished shard indices, in order,
                                     shard_task_offsets (K+1,) int64, shard_frame_offsets (K+1,) int64
    /<split>/tasks/<field>    (n_tasks, *shape) per TASK_FIELDS (``N`` = points_per_voxel)
    /<split>/frames/<field>   (n_frames, *shape) per FRAME_FIELDS; absent for object families

Datasets are chunked along the task axis (1024 rows by default, at most 4 MiB a chunk),
compressed (gzip level 4 by default, or lzf) with the shuffle filter and fletcher32 checksums,
so a damaged chunk fails to read instead of returning wrong numbers.

The staging file (``<name>.h5.tmp``, written by :class:`DatasetWriter`) keeps each shard
in its own group ``/_shards/<split>/<shard:08d>/{tasks,frames}/<field>`` with attrs
``done``, ``n_tasks``, ``n_frames`` (-1: no frames), ``digest`` (sha256 of the shard's arrays)
and ``dropped`` (JSON); its root has ``voxbench_staging`` and the generator's ``metadata``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import h5py
import numpy as np

METADATA_ATTR = "metadata"
STAGING_ATTR = "voxbench_staging"
STAGING_VERSION = 1
SHARDS_GROUP = "_shards"
LIBVER = "v108"  # superblock v2: large (dense) attributes, readable by HDF5 >= 1.8, no SWMR flags
CHUNK_TASKS = 1024
MAX_CHUNK_BYTES = 4 << 20
CHUNK_CACHE_BYTES = 16 << 20  # per open dataset: about a dozen 1 MiB chunks
SPLIT_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def validate_split_name(split) -> str:
    """Return ``split`` if it is a usable group name (letters, digits, ``_ . -``, not starting with ``_``)."""
    if not isinstance(split, str) or not SPLIT_NAME_RE.match(split):
        raise ValueError(
            f"invalid split name {split!r}: use letters, digits, '_', '.', '-', starting with a letter or digit"
        )
    return split


def chunk_rows(item_shape: tuple[int, ...], dtype, n_rows: int, chunk_tasks: int = CHUNK_TASKS) -> int:
    """Rows per chunk: ``chunk_tasks``, at most ``n_rows`` and at most :data:`MAX_CHUNK_BYTES` a chunk."""
    item_bytes = max(1, int(np.prod(item_shape, dtype=np.int64)) * np.dtype(dtype).itemsize)
    return max(1, min(chunk_tasks, n_rows, MAX_CHUNK_BYTES // item_bytes))


def create_array(
    group: h5py.Group,
    name: str,
    shape: tuple[int, ...],
    dtype,
    *,
    compression,
    compression_opts,
    chunk_tasks: int = CHUNK_TASKS,
    data=None,
) -> h5py.Dataset:
    """A dataset chunked along axis 0, compressed with shuffle and fletcher32; contiguous when empty."""
    if shape[0] == 0:
        return group.create_dataset(name, shape=shape, dtype=dtype)
    chunks = (chunk_rows(shape[1:], dtype, shape[0], chunk_tasks), *shape[1:])
    kwargs = dict(chunks=chunks, fletcher32=True)
    if compression is not None:
        kwargs.update(compression=compression, compression_opts=compression_opts, shuffle=True)
    return group.create_dataset(name, shape=shape, dtype=dtype, data=data, **kwargs)


def open_h5(path, mode: str) -> h5py.File:
    """Open an HDF5 file with a chunk cache large enough for a few whole chunks per dataset."""
    kwargs = dict(rdcc_nbytes=CHUNK_CACHE_BYTES, rdcc_nslots=100_003)
    if mode != "r":
        kwargs["libver"] = LIBVER
    return h5py.File(path, mode, **kwargs)


def fsync_file(f: h5py.File) -> None:
    """Flush an open h5py file to the OS and to disk."""
    f.flush()
    try:
        fd = f.id.get_vfd_handle()
    except Exception:  # noqa: BLE001 - a driver without a file descriptor: flushing is all we can do
        return
    if isinstance(fd, int):
        os.fsync(fd)


def fsync_path(path: Path) -> None:
    """fsync a closed file or a directory by path (best effort where the OS refuses on directories)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def normalize_index(index, n: int):
    """``None`` -> slice(0, n); int -> [i] (leading dim kept); slice as is; bool mask / int array -> int64 array."""
    from voxbench.data.batch import _normalize_index

    if index is None:
        return slice(0, n)
    return _normalize_index(index, n)


def read_rows(dset: h5py.Dataset, index) -> np.ndarray:
    """Rows of an h5py dataset at ``index`` (see :func:`normalize_index`), in the order asked.

    Integer selections are read chunk run by chunk run (one slab per run of neighbouring
    chunks) rather than row by row, then reordered; duplicates are allowed.
    """
    n = dset.shape[0]
    idx = normalize_index(index, n)
    if isinstance(idx, slice):
        start, stop, step = idx.indices(n)
        if step == 1:
            return dset[start:stop] if stop > start else np.zeros((0, *dset.shape[1:]), dset.dtype)
        idx = np.arange(start, stop, step, dtype=np.int64)
    if idx.size == 0:
        return np.zeros((0, *dset.shape[1:]), dset.dtype)
    uniq, inverse = np.unique(idx, return_inverse=True)
    rows_per_chunk = dset.chunks[0] if dset.chunks else n
    block = uniq // rows_per_chunk
    # runs of neighbouring chunks: break where the chunk number jumps by more than one
    breaks = np.flatnonzero(np.diff(block) > 1) + 1
    parts = []
    for run in np.split(uniq, breaks):
        lo, hi = int(run[0]), int(run[-1]) + 1
        parts.append(dset[lo:hi][run - lo])
    return np.concatenate(parts)[inverse]
