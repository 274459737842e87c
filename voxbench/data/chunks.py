"""HDF5 chunks encoded outside the HDF5 library, on threads, and stored with ``write_direct_chunk``.

HDF5 runs a dataset's filters one chunk at a time under h5py's global lock, so the final file's
gzip (about 48 MB/s on the generator's float32 arrays) runs on one core while the others wait.
:class:`RowWriter` encodes whole chunks the way HDF5's shuffle, deflate and Fletcher-32 filters do
(zlib releases the GIL, the checksum is compiled) on a thread pool, and stores them directly: a
reader gets the same data as from chunks HDF5 filtered itself, with the checksum verified on read.
Datasets with any other filters are written through h5py.
"""

from __future__ import annotations

import struct
import zlib
from concurrent.futures import Future, ThreadPoolExecutor

import h5py
import numpy as np
from numba import njit

# HDF5's filter identifiers (H5Zpublic.h)
_FILTER_DEFLATE, _FILTER_SHUFFLE, _FILTER_FLETCHER32 = 1, 2, 3


@njit(cache=True, nogil=True)
def _fletcher32_kernel(data: np.ndarray) -> int:
    # H5_checksum_fletcher32 (H5checksum.c): big-endian 16-bit words, sums folded every 360 words
    # (where a 32-bit sum2 would next overflow), an odd last byte taken as a word's high byte
    mask = 0xFFFFFFFF
    sum1 = 0
    sum2 = 0
    words = data.size // 2
    i = 0
    while words > 0:
        block = 360 if words > 360 else words
        words -= block
        for _ in range(block):
            sum1 = (sum1 + ((np.int64(data[i]) << 8) | np.int64(data[i + 1]))) & mask
            sum2 = (sum2 + sum1) & mask
            i += 2
        sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
        sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    if data.size % 2:
        sum1 = (sum1 + (np.int64(data[i]) << 8)) & mask
        sum2 = (sum2 + sum1) & mask
        sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
        sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    sum1 = (sum1 & 0xFFFF) + (sum1 >> 16)
    sum2 = (sum2 & 0xFFFF) + (sum2 >> 16)
    return ((sum2 << 16) | sum1) & mask


def fletcher32(data) -> int:
    """HDF5's Fletcher-32 checksum of a bytes-like object (the value its filter appends, little-endian)."""
    return int(_fletcher32_kernel(np.frombuffer(data, dtype=np.uint8)))


def shuffle(block: np.ndarray) -> np.ndarray:
    """HDF5's shuffle filter: byte ``j`` of every element, then byte ``j + 1``, ... -> (nbytes,) uint8."""
    a = np.ascontiguousarray(block)
    return np.ascontiguousarray(a.view(np.uint8).reshape(-1, a.dtype.itemsize).T).reshape(-1)


def encode_chunk(rows: np.ndarray, chunk_shape: tuple[int, ...], level: int) -> bytes:
    """One chunk as HDF5's shuffle -> deflate(level) -> Fletcher-32 pipeline stores it.

    rows: at most ``chunk_shape[0]`` rows (an edge chunk is padded with zeros, the fill value).
    """
    if rows.shape[0] < chunk_shape[0]:
        full = np.zeros(chunk_shape, dtype=rows.dtype)
        full[: rows.shape[0]] = rows
        rows = full
    packed = zlib.compress(shuffle(rows), level)
    return packed + struct.pack("<I", fletcher32(packed))


def deflate_level(dset: h5py.Dataset) -> int | None:
    """The deflate level of a chunked dataset whose filters are exactly shuffle, deflate, Fletcher-32
    (in that order, as :func:`voxbench.data.hdf5.create_array` makes them), else None."""
    if dset.chunks is None:
        return None
    plist = dset.id.get_create_plist()
    filters = [plist.get_filter(i) for i in range(plist.get_nfilters())]
    if [f[0] for f in filters] != [_FILTER_SHUFFLE, _FILTER_DEFLATE, _FILTER_FLETCHER32]:
        return None
    return int(filters[1][2][0])


class RowWriter:
    """Write a chunked dataset's rows in order, in blocks of about ``block_bytes``.

    With HDF5's shuffle + deflate + Fletcher-32 filters (:func:`deflate_level`) and a ``pool``,
    whole chunks are encoded on the pool's threads and stored with ``write_direct_chunk`` while
    the caller prepares the next block; otherwise each block goes through h5py. Call
    :meth:`close` after the last rows: it writes the rest and checks that every row was given.
    """

    def __init__(self, dset: h5py.Dataset, pool: ThreadPoolExecutor | None, block_bytes: int = 16 << 20):
        self.dset = dset
        self.level = deflate_level(dset) if pool is not None else None
        self._pool = pool
        row_bytes = max(1, dset.dtype.itemsize * int(np.prod(dset.shape[1:], dtype=np.int64)))
        self._chunk_rows = dset.chunks[0] if dset.chunks else 1
        self._block_rows = max(self._chunk_rows, block_bytes // row_bytes)
        self._buf: list[np.ndarray] = []
        self._buf_rows = 0
        self._written = 0  # rows handed to HDF5 or to the pool
        self._inflight: list[tuple[int, Future]] = []

    def write(self, rows: np.ndarray) -> None:
        """Append the next rows (any number, including none), converted to the dataset's dtype as h5py
        converts what it writes (encoded chunks hold the dataset's bytes, not the caller's)."""
        if len(rows) == 0:
            return
        rows = np.asarray(rows, dtype=self.dset.dtype)
        if rows.shape[1:] != self.dset.shape[1:]:
            raise ValueError(
                f"{self.dset.name}: rows of shape {rows.shape[1:]}, the dataset's are {self.dset.shape[1:]}"
            )
        self._buf.append(rows)
        self._buf_rows += len(rows)
        if self._buf_rows >= self._block_rows:
            self._flush(final=False)

    def close(self) -> None:
        """Write the buffered rows, wait for the encoded chunks, check the row count."""
        try:
            if self._buf_rows:
                self._flush(final=True)
            self._store_inflight()
        finally:
            for _, fut in self._inflight:
                fut.cancel()
        if self._written != self.dset.shape[0]:
            raise ValueError(f"{self.dset.name}: {self._written} rows written of {self.dset.shape[0]}")

    def _flush(self, final: bool) -> None:
        block = self._buf[0] if len(self._buf) == 1 else np.concatenate(self._buf)
        lo = self._written
        if self.level is None:
            self.dset[lo : lo + len(block)] = block
            self._written += len(block)
            self._buf, self._buf_rows = [], 0
            return
        r = self._chunk_rows
        n = len(block) if final else len(block) // r * r  # whole chunks only, but for the last one
        chunk_shape = tuple(self.dset.chunks)
        jobs = [
            (lo + s, self._pool.submit(encode_chunk, block[s : s + r], chunk_shape, self.level)) for s in range(0, n, r)
        ]
        rest = block[n:]
        self._buf, self._buf_rows = ([rest] if len(rest) else []), len(rest)
        self._written += n
        self._store_inflight()  # the previous block's chunks, encoded while this block was read
        self._inflight = jobs

    def _store_inflight(self) -> None:
        zeros = (0,) * (self.dset.ndim - 1)
        for row, fut in self._inflight:
            self.dset.id.write_direct_chunk((row, *zeros), fut.result(), filter_mask=0)
        self._inflight = []
