"""Content hash of a voxbench dataset: sha256 over its arrays and content-defining metadata.

HDF5 bytes are not reproducible (chunk layout, compression, timestamps); the arrays are.
The hash is sha256 over this byte stream:

1. ``b"voxbench-content-v1\\n"``;
2. ``b"metadata " + canonical_metadata_bytes(metadata) + b"\\n"`` (sorted-key JSON of every
   metadata key but ``content_hash``, ``created``, ``voxbench_version``, ``provenance`` and ``fingerprint``,
   which is derived from the arrays; ``definition_digest`` and ``generator_version`` are hashed);
3. for each split, sorted by name; for ``tasks`` then, when the split has them, ``frames``;
   for each field in schema order (:data:`TASK_FIELDS`, :data:`FRAME_FIELDS`):
   ``f"array {split}/{group}/{field} {dtype.str} {','.join(shape)}\\n"`` followed by the
   array's little-endian C-order bytes (``dtype.str`` is e.g. ``<f4``, ``|b1``).

The same arrays and metadata give the same hash whatever the shard arrival order, chunking
or compression of the file.
"""

from __future__ import annotations

import hashlib
import numpy as np

from voxbench.data.metadata import canonical_metadata_bytes
from voxbench.data.schema import FRAME_FIELDS, TASK_FIELDS

HASH_PREAMBLE = b"voxbench-content-v1\n"
_BLOCK_BYTES = 16 << 20


def _le(dtype) -> np.dtype:
    return np.dtype(dtype).newbyteorder("<")


def array_header(split: str, group: str, name: str, dtype, shape) -> bytes:
    """The header line that precedes an array's bytes in the hash stream."""
    dims = ",".join(str(int(s)) for s in shape)
    return f"array {split}/{group}/{name} {_le(dtype).str} {dims}\n".encode()


class ContentHasher:
    """Incremental content hash: feed the metadata, then each array (in blocks of rows) in order.

    ``begin_array(split, group, name, dtype, shape)`` starts an array; ``update(rows)`` feeds
    consecutive blocks of its rows; the hasher checks that each array gets exactly its bytes.
    """

    def __init__(self, metadata: dict | None = None):
        self._h = hashlib.sha256(HASH_PREAMBLE)
        self._pending = 0
        self._dtype: np.dtype | None = None
        self._what = ""
        if metadata is not None:
            self._h.update(b"metadata " + canonical_metadata_bytes(metadata) + b"\n")

    def begin_array(self, split: str, group: str, name: str, dtype, shape) -> None:
        """Start the array ``split/group/name`` of the given dtype and full shape."""
        self._check_complete()
        self._h.update(array_header(split, group, name, dtype, shape))
        self._dtype = _le(dtype)
        self._pending = int(np.prod(shape, dtype=np.int64)) * self._dtype.itemsize
        self._what = f"{split}/{group}/{name}"

    def update(self, rows: np.ndarray) -> None:
        """Feed the next rows of the current array (any dtype-compatible array, C-order taken here)."""
        a = np.ascontiguousarray(rows, dtype=self._dtype)
        if a.nbytes > self._pending:
            raise ValueError(f"content hash: {self._what} got more bytes than its shape holds")
        if a.nbytes:
            self._h.update(memoryview(a.reshape(-1)).cast("B"))
            self._pending -= a.nbytes

    def _check_complete(self) -> None:
        if self._pending:
            raise ValueError(f"content hash: {self._what} is missing {self._pending} bytes")

    def hexdigest(self) -> str:
        """The sha256 as 64 lowercase hex digits."""
        self._check_complete()
        return self._h.hexdigest()


def shard_digest(tasks: dict[str, np.ndarray], frames: dict[str, np.ndarray] | None) -> str:
    """sha256 of one shard's arrays (tasks then frames, schema order), to check staged shards."""
    h = ContentHasher()
    for group, fields, arrays in (("tasks", TASK_FIELDS, tasks), ("frames", FRAME_FIELDS, frames)):
        if arrays is None:
            continue
        for f in fields:
            a = np.asarray(arrays[f.name])
            h.begin_array("shard", group, f.name, a.dtype, a.shape)
            h.update(a)
    return h.hexdigest()


def block_rows(dset) -> int:
    """Rows to read at once from an h5py dataset: a multiple of its chunk rows, about 16 MiB."""
    row_bytes = max(1, int(np.prod(dset.shape[1:], dtype=np.int64)) * dset.dtype.itemsize)
    rows = max(1, _BLOCK_BYTES // row_bytes)
    if dset.chunks:
        c = dset.chunks[0]
        rows = max(c, rows // c * c)
    return rows


def hash_h5_arrays(hasher: ContentHasher, split: str, group: str, name: str, dset) -> None:
    """Feed one h5py dataset to ``hasher``, reading it in chunk-aligned blocks."""
    hasher.begin_array(split, group, name, dset.dtype, dset.shape)
    n = dset.shape[0]
    step = block_rows(dset)
    for lo in range(0, n, step):
        hasher.update(dset[lo : lo + step])


def compute_file_hash(h5file, metadata: dict, splits, path) -> str:
    """Content hash of an open h5py file whose layout has been checked (used by the reader).

    Raises :class:`DatasetCorruptError` naming ``path`` and the array that cannot be read.
    """
    from voxbench.data.errors import DatasetCorruptError

    hasher = ContentHasher(metadata)
    for split in sorted(splits):
        g = h5file[split]
        for group, fields in (("tasks", TASK_FIELDS), ("frames", FRAME_FIELDS)):
            if group not in g:
                continue
            for f in fields:
                try:
                    hash_h5_arrays(hasher, split, group, f.name, g[group][f.name])
                except (OSError, RuntimeError) as err:
                    raise DatasetCorruptError(f"{path}: cannot read {split}/{group}/{f.name}: {err}") from None
    return hasher.hexdigest()
