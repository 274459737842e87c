"""A ``torch.utils.data.Dataset`` over one split of a voxbench file, safe for DataLoader workers.

Each process opens the HDF5 file itself on first access (h5py handles must not cross a
fork), so the dataset pickles as (path, split, fields) and works with ``num_workers > 0``.
``__getitems__`` lets a DataLoader read a whole batch with one chunk-aware read per field.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from voxbench.data.errors import DatasetCorruptError


class VoxelTorchDataset(Dataset):
    """Per-task samples ``{field: Tensor}`` of one split (item shapes and dtypes per schema, e.g.
    ``points_ref`` (N, 3) float32, ``L`` (3,) bool, ``bias_label`` () bool).

    source: the :class:`~voxbench.data.reader.VoxelSplit` it reads (made by ``VoxelSplit.torch_dataset()``);
    each process reopens it by the split's own pickling recipe (``source.__reduce__()``: its file and
    name), so this module never imports the reader. fields: task field names.
    in_memory: read the fields once into memory (in the process that first reads).
    content_hash: the dataset's (default: ``source``'s); a worker that finds a file with another hash raises
    ``DatasetCorruptError``.
    """

    def __init__(self, source, fields, *, in_memory: bool = False, content_hash: str | None = None):
        self.path = Path(source.path)
        self.split = source.name
        self.fields = tuple(fields)
        self.in_memory = in_memory
        self.content_hash = content_hash if content_hash is not None else source.dataset.content_hash
        self._reopen = source.__reduce__()  # (function, args) that open the split again, in any process
        self._len = len(source)
        self._split = None
        self._pid = None
        self._cache: dict[str, np.ndarray] | None = None

    def __len__(self) -> int:
        return self._len

    def _open(self):
        if self._split is None or self._pid != os.getpid():
            reopen, args = self._reopen
            split = reopen(*args)
            found = split.dataset.content_hash
            if found != self.content_hash:
                split.dataset.close()
                raise DatasetCorruptError(
                    f"{self.path}: content hash changed since the torch dataset was made "
                    f"({self.content_hash} -> {found})"
                )
            self._split, self._pid = split, os.getpid()
            if self.in_memory:
                self._cache = self._split.arrays(self.fields)
        return self._split

    def _rows(self, index) -> dict[str, np.ndarray]:
        split = self._open()
        if self._cache is not None:
            return {k: v[index] for k, v in self._cache.items()}
        return split.arrays(self.fields, index)

    def __getitem__(self, i) -> dict[str, torch.Tensor]:
        if isinstance(i, torch.Tensor):
            i = int(i)
        if not -self._len <= int(i) < self._len:
            raise IndexError(f"index {i} out of range for {self._len} tasks of {self.path}:{self.split}")
        rows = self._rows(np.array([int(i) % self._len]))
        return {k: torch.from_numpy(v[0, ...]) for k, v in rows.items()}  # [0, ...]: a 0-d array, not a scalar

    def __getitems__(self, indices) -> list[dict[str, torch.Tensor]]:
        idx = np.asarray([int(i) for i in indices], dtype=np.int64)
        rows = self._rows(idx)
        tensors = {k: torch.from_numpy(v) for k, v in rows.items()}
        return [{k: t[j] for k, t in tensors.items()} for j in range(len(idx))]

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_split"] = None
        state["_pid"] = None
        state["_cache"] = None
        return state

    def __repr__(self) -> str:
        return f"VoxelTorchDataset({str(self.path)!r}, {self.split!r}, {len(self)} tasks, fields={list(self.fields)})"
