"""Reading a voxbench dataset file lazily: :func:`open_dataset` -> :class:`VoxelDataset` -> :class:`VoxelSplit`.

Opening checks the layout (every schema field present with its shape and dtype, the
metadata record, the format version) but reads no array; arrays are read on demand, by
field and by index. ``verify=True`` also recomputes the content hash.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from voxbench.data import hdf5
from voxbench.data.batch import TaskBatch
from voxbench.data.errors import DatasetCorruptError, DatasetError, DatasetFormatError, DatasetLockedError
from voxbench.data.hashing import compute_file_hash
from voxbench.data.metadata import READABLE_FORMAT_VERSIONS, class_name_table, validate_metadata
from voxbench.data.registry import resolve
from voxbench.data.schema import (
    FRAMELESS_FORMAT_VERSION,
    CAUSE_FIELDS,
    FORMAT_VERSION,
    FRAME_FIELD_BY_NAME,
    FRAME_FIELDS,
    TASK_FIELD_BY_NAME,
    TASK_FIELDS,
    TRUTH_FIELDS,
    VISIBLE_FIELDS,
)

ERROR_VECTOR_FIELDS: tuple[str, ...] = ("err_full", "err_sampled", "err_full_compact", "err_sampled_compact")
FRAME_COLUMNS: tuple[str, ...] = ("sequence", "time_s", "speed_mps", "placement_sigma_m")


def _open_file(path: Path) -> h5py.File:
    try:
        return hdf5.open_h5(path, "r")
    except BlockingIOError as err:  # HDF5's file lock: a live writer, not a damaged file
        raise DatasetLockedError(
            f"{path}: cannot open: the file is open for writing in another process (HDF5's file lock: a generate "
            f"still running?); wait for it to finish or stop it ({err.strerror})"
        ) from None
    except OSError as err:
        kind = "truncated or damaged HDF5 file" if h5py.is_hdf5(path) else "not an HDF5 file"
        raise DatasetCorruptError(f"{path}: cannot open: {kind} ({err})") from None


def _check_group(path: Path, split: str, g, group: str, fields, n_rows, n_points: int) -> int:
    """Check ``g[group]`` holds exactly ``fields``; returns the row count (``n_rows`` if given)."""
    if group not in g or not isinstance(g[group], h5py.Group):
        raise DatasetFormatError(f"{path}: split {split!r} has no '{group}' group")
    sub = g[group]
    names = {f.name for f in fields}
    unknown = sorted(set(sub) - names)
    if unknown:
        raise DatasetFormatError(f"{path}: split {split!r} has unknown {group} fields {unknown}")
    for f in fields:
        if f.name not in sub:
            raise DatasetFormatError(f"{path}: split {split!r} is missing field {group}/{f.name}")
        d = sub[f.name]
        if not isinstance(d, h5py.Dataset):
            raise DatasetFormatError(f"{path}: {split}/{group}/{f.name} is not a dataset")
        if n_rows is None:
            n_rows = d.shape[0] if d.ndim else -1
        want = (n_rows, *f.concrete_shape(n_points))
        if d.shape != want:
            raise DatasetFormatError(f"{path}: field {split}/{group}/{f.name} has shape {d.shape}, expected {want}")
        if d.dtype != np.dtype(f.dtype):
            raise DatasetFormatError(f"{path}: field {split}/{group}/{f.name} has dtype {d.dtype}, expected {f.dtype}")
    return n_rows


def _check_layout(f: h5py.File, path: Path) -> tuple[dict, dict[str, int]]:
    """The metadata record and ``{split: n_frames (-1: none)}``; raises a DatasetError naming the problem."""
    if hdf5.STAGING_ATTR in f.attrs:
        raise DatasetFormatError(
            f"{path}: an unfinished DatasetWriter staging file, not a dataset: resume the writer and call finalize()"
        )
    if hdf5.METADATA_ATTR not in f.attrs:
        raise DatasetFormatError(f"{path}: no root attribute 'metadata': not a voxbench dataset")
    try:
        meta = json.loads(f.attrs[hdf5.METADATA_ATTR])
    except json.JSONDecodeError as err:
        raise DatasetFormatError(f"{path}: the 'metadata' attribute is not valid JSON ({err})") from None
    if not isinstance(meta, dict):
        raise DatasetFormatError(f"{path}: the 'metadata' attribute is not a JSON object")
    if meta.get("format_version") not in READABLE_FORMAT_VERSIONS:
        raise DatasetFormatError(
            f"{path}: format_version is {meta.get('format_version')!r}, "
            f"this voxbench reads format_version {FORMAT_VERSION} (and {FRAMELESS_FORMAT_VERSION} without frames tables)"
        )
    if meta["format_version"] != FORMAT_VERSION and any("frames" in f[s] for s in f if isinstance(f[s], h5py.Group)):
        raise DatasetFormatError(
            f"{path}: format_version {meta['format_version']} with a frames table: made before format {FORMAT_VERSION} "
            "(the frames table's placement_sigma_m); generate it again from its recipe (voxbench generate)"
        )
    try:
        meta = validate_metadata(meta, where=f"{path}: metadata", complete=True)
    except ValueError as err:
        raise DatasetFormatError(str(err)) from None
    counts = meta["counts"]
    in_file = set(f.keys())
    if in_file != set(counts):
        raise DatasetFormatError(
            f"{path}: splits in the file {sorted(in_file)} differ from metadata counts {sorted(counts)}"
        )
    n_points = meta["points_per_voxel"]
    n_frames = {}
    for split in sorted(counts):
        g = f[split]
        if not isinstance(g, h5py.Group):
            raise DatasetFormatError(f"{path}: /{split} is not a group")
        unknown = sorted(set(g) - {"tasks", "frames"})
        if unknown:
            raise DatasetFormatError(f"{path}: split {split!r} has unknown members {unknown}")
        _check_group(path, split, g, "tasks", TASK_FIELDS, counts[split], n_points)
        n_frames[split] = _check_group(path, split, g, "frames", FRAME_FIELDS, None, n_points) if "frames" in g else -1
    return meta, n_frames


class VoxelDataset:
    """An open dataset file (read-only, lazy). Use as a context manager or call :meth:`close`.

    metadata: the metadata record (dict). content_hash: the hash the file was written with.
    splits: split names, sorted. ``ds["train"]`` -> :class:`VoxelSplit`.
    """

    def __init__(self, path_or_id):
        self.path = resolve(path_or_id)
        self._h5 = _open_file(self.path)
        try:
            self.metadata, self._n_frames = _check_layout(self._h5, self.path)
        except DatasetError:
            self._h5.close()
            raise
        except Exception as err:  # noqa: BLE001 - a damaged object header, B-tree, attribute...
            self._h5.close()
            raise DatasetCorruptError(f"{self.path}: cannot read the file's layout: {err}") from None
        self._splits: dict[str, VoxelSplit] = {}

    @property
    def h5(self) -> h5py.File:
        """The open h5py file; raises if closed."""
        if not self._h5:
            raise ValueError(f"dataset {self.path} is closed")
        return self._h5

    @property
    def dataset_id(self) -> str:
        return self.metadata["dataset_id"]

    @property
    def content_hash(self) -> str:
        """The content hash recorded in the metadata (see :meth:`verify` to recompute it)."""
        return self.metadata["content_hash"]

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(sorted(self.metadata["counts"]))

    def __getitem__(self, split: str) -> "VoxelSplit":
        if split not in self.metadata["counts"]:
            raise KeyError(f"{self.path}: no split {split!r}; splits are {list(self.splits)}")
        if split not in self._splits:
            self._splits[split] = VoxelSplit(self, split)
        return self._splits[split]

    def __contains__(self, split) -> bool:
        return split in self.metadata["counts"]

    def __iter__(self):
        return iter(self.splits)

    def compute_hash(self) -> str:
        """Recompute the content hash from the arrays; ``DatasetCorruptError`` naming the file if unreadable."""
        return compute_file_hash(self.h5, self.metadata, self.splits, self.path)

    def verify(self) -> str:
        """Recompute the content hash and compare with the metadata's; returns it or raises ``DatasetCorruptError``."""
        computed = self.compute_hash()
        if computed != self.content_hash:
            raise DatasetCorruptError(
                f"{self.path}: content hash mismatch: metadata records {self.content_hash}, "
                f"the arrays give {computed}: the file is damaged or was modified"
            )
        return computed

    def close(self) -> None:
        if self._h5:
            self._h5.close()

    def __enter__(self) -> "VoxelDataset":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __reduce__(self):
        return (open_dataset, (str(self.path),))

    def __repr__(self) -> str:
        counts = ", ".join(f"{s}={n}" for s, n in sorted(self.metadata["counts"].items()))
        return f"VoxelDataset({self.dataset_id!r}, {counts}, path={str(self.path)!r})"


def _reopen_split(path: str, split: str) -> "VoxelSplit":
    return open_dataset(path)[split]


class VoxelSplit:
    """One split of a dataset: ``len()`` tasks, read lazily by field and index.

    index (everywhere): None (all), an int (kept as a leading dim of 1), a slice, a 1-D int
    array (any order, repeats allowed) or a (n,) bool mask.
    """

    def __init__(self, dataset: VoxelDataset, name: str):
        self.dataset = dataset
        self.name = name
        self.path = dataset.path
        self._dsets: dict[tuple[str, str], h5py.Dataset] = {}  # kept open: HDF5's chunk cache lives per open dataset

    def __len__(self) -> int:
        return int(self.dataset.metadata["counts"][self.name])

    @property
    def n_points(self) -> int:
        """Points per voxel N."""
        return int(self.dataset.metadata["points_per_voxel"])

    @property
    def has_frames(self) -> bool:
        return self.dataset._n_frames[self.name] >= 0

    @property
    def n_frames(self) -> int:
        """Rows of the frames table (0 when the split has none)."""
        return max(0, self.dataset._n_frames[self.name])

    @property
    def shards(self) -> np.ndarray:
        """(K,) int64 indices of the shards the split was written from, in order."""
        return np.asarray(self.dataset.h5[self.name].attrs["shards"])

    def _read(self, group: str, name: str, index) -> np.ndarray:
        dset = self._dsets.get((group, name))
        if dset is None or not dset.id.valid:
            dset = self._dsets[(group, name)] = self.dataset.h5[self.name][group][name]
        try:
            return hdf5.read_rows(dset, index)
        except (OSError, RuntimeError) as err:
            raise DatasetCorruptError(f"{self.path}: cannot read {self.name}/{group}/{name}: {err}") from None

    @staticmethod
    def _field_list(fields, table: dict, what: str, default) -> tuple[str, ...]:
        if fields is None:
            return tuple(default)
        if isinstance(fields, str):
            fields = (fields,)
        fields = tuple(fields)
        unknown = [f for f in fields if f not in table]
        if unknown:
            raise KeyError(f"unknown {what} fields {unknown}; known: {list(table)}")
        return fields

    def arrays(self, fields=None, index=None) -> dict[str, np.ndarray]:
        """``{field: (b, *shape) array}`` of task fields (default all, schema order) at ``index``."""
        names = self._field_list(fields, TASK_FIELD_BY_NAME, "task", TASK_FIELD_BY_NAME)
        idx = hdf5.normalize_index(index, len(self))
        return {name: self._read("tasks", name, idx) for name in names}

    def batch(self, index=None) -> TaskBatch:
        """The estimator-visible fields at ``index`` as a :class:`TaskBatch` (no truth, labels or causes)."""
        return TaskBatch(**self.arrays(VISIBLE_FIELDS, index))

    def truth(self, index=None) -> dict[str, np.ndarray]:
        """For the evaluator: ``t_true`` (b,3), errors, ``bias_label`` (b,) and the cause fields at ``index``."""
        return self.arrays(TRUTH_FIELDS + CAUSE_FIELDS, index)

    def frames(self, fields=None, index=None) -> dict[str, np.ndarray]:
        """``{field: (m, *shape) array}`` of the frames table (rows indexed by task ``frame``); {} if none."""
        names = self._field_list(fields, FRAME_FIELD_BY_NAME, "frame", FRAME_FIELD_BY_NAME)
        if not self.has_frames:
            return {}
        idx = hdf5.normalize_index(index, self.n_frames)
        return {name: self._read("frames", name, idx) for name in names}

    def to_dataframe(self, index=None):
        """A pandas DataFrame, one row per task (index ``task``), for analysis of the causes of bias.

        Columns: every scalar task field (schema order: count_ref, count_new, frame, voxel,
        bias_label, moving_share, overlap, foliage_share, range_m, incidence_rad, class_id);
        ``n_compact`` (compact axes, 0..3); ``err_full_norm``, ``err_sampled_norm``,
        ``err_full_compact_norm``, ``err_sampled_compact_norm`` (m, Euclidean norms);
        ``class_name`` (categorical) when the metadata has ``class_names``; and, when the split
        has frames, ``sequence``, ``time_s``, ``speed_mps`` and ``placement_sigma_m`` of each task's frame.
        """
        import pandas as pd

        scalars = [f.name for f in TASK_FIELDS if f.shape == ()]
        idx = hdf5.normalize_index(index, len(self))
        arr = self.arrays(scalars + ["L", *ERROR_VECTOR_FIELDS], idx)
        df = pd.DataFrame({name: arr[name] for name in scalars}, index=pd.Index(np.arange(len(self))[idx], name="task"))
        df["n_compact"] = arr["L"].sum(axis=1).astype(np.int8)
        for name in ERROR_VECTOR_FIELDS:
            df[f"{name}_norm"] = np.linalg.norm(arr[name].astype(np.float64), axis=1)
        table = class_name_table(self.dataset.metadata)
        if table is not None:
            ids, inverse = np.unique(arr["class_id"], return_inverse=True)
            names = np.array([table.get(int(i)) for i in ids], dtype=object)[inverse.reshape(-1)]
            df["class_name"] = pd.Categorical(names, categories=list(dict.fromkeys(table.values())))
        if self.has_frames:
            fr = self.frames(FRAME_COLUMNS)
            for name in FRAME_COLUMNS:
                df[name] = fr[name][arr["frame"]]
        return df

    def torch_dataset(self, fields=None, *, in_memory: bool = False):
        """A ``torch.utils.data.Dataset`` of per-task dicts ``{field: Tensor}`` (default: all task fields).

        Picklable: each DataLoader worker reopens the file itself. ``in_memory`` reads the
        fields once (fast random access for training on a split that fits in memory).
        """
        from voxbench.data.torch_dataset import VoxelTorchDataset

        names = self._field_list(fields, TASK_FIELD_BY_NAME, "task", TASK_FIELD_BY_NAME)
        return VoxelTorchDataset(self, names, in_memory=in_memory, content_hash=self.dataset.content_hash)

    def __reduce__(self):
        return (_reopen_split, (str(self.path), self.name))

    def __repr__(self) -> str:
        frames = f", frames={self.n_frames}" if self.has_frames else ""
        return f"VoxelSplit({self.name!r}, tasks={len(self)}{frames}, N={self.n_points}, path={str(self.path)!r})"


def open_dataset(path_or_id, *, verify: bool = False) -> VoxelDataset:
    """Open a dataset by path or by id (``voxbench/<name>-v<N>``, see :func:`voxbench.data.resolve`).

    Checks the layout and metadata; with ``verify`` also recomputes the content hash.
    Raises ``FileNotFoundError`` (no such file or id), :class:`DatasetCorruptError` (unreadable,
    truncated, not HDF5, hash mismatch) or :class:`DatasetFormatError` (missing field, wrong
    format_version, bad metadata); every message names the file.
    """
    ds = VoxelDataset(path_or_id)
    if verify:
        try:
            ds.verify()
        except BaseException:
            ds.close()
            raise
    return ds


def verify_dataset(path_or_id) -> str:
    """Open, verify and close a dataset; returns its content hash (for ``voxbench data verify``)."""
    with open_dataset(path_or_id, verify=True) as ds:
        return ds.content_hash


def content_hash(path_or_id) -> str:
    """Recompute the content hash of a finished dataset file (path or dataset id) from its arrays.

    Returns 64 hex digits. Raises :class:`DatasetCorruptError` or :class:`DatasetFormatError`
    naming the file when it cannot be read or is not a voxbench dataset.
    """
    with open_dataset(path_or_id) as ds:
        return ds.compute_hash()
