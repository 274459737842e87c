"""The voxbench dataset format: HDF5 files with a metadata record and a content hash, by id or path.

Write with :class:`DatasetWriter`, read with :func:`open_dataset`; the fields are defined in
:mod:`voxbench.data.schema`. ``VoxelTorchDataset`` (imported on first use: it needs torch)
is what ``VoxelSplit.torch_dataset()`` returns.
"""

from voxbench.data.batch import Prediction, TaskBatch
from voxbench.data.errors import (
    DatasetCorruptError,
    DatasetError,
    DatasetFormatError,
    DatasetLockedError,
    DiskFullError,
)
from voxbench.data.metadata import DATASET_ID_RE, parse_dataset_id, validate_dataset_id, validate_metadata
from voxbench.data.reader import VoxelDataset, VoxelSplit, content_hash, open_dataset, verify_dataset
from voxbench.data.registry import dataset_dir, dataset_path, list_datasets, resolve
from voxbench.data.schema import (
    CAUSE_FIELDS,
    DEFAULT_POINTS_PER_VOXEL,
    FORMAT_VERSION,
    FRAME_FIELDS,
    TASK_FIELDS,
    TRUTH_FIELDS,
    VISIBLE_FIELDS,
    empty_tasks,
    validate_arrays,
)
from voxbench.data.writer import DatasetWriter

__all__ = [
    "CAUSE_FIELDS",
    "DATASET_ID_RE",
    "DEFAULT_POINTS_PER_VOXEL",
    "DatasetCorruptError",
    "DatasetError",
    "DiskFullError",
    "DatasetFormatError",
    "DatasetLockedError",
    "DatasetWriter",
    "FORMAT_VERSION",
    "FRAME_FIELDS",
    "Prediction",
    "TASK_FIELDS",
    "TRUTH_FIELDS",
    "TaskBatch",
    "VISIBLE_FIELDS",
    "VoxelDataset",
    "VoxelSplit",
    "VoxelTorchDataset",
    "content_hash",
    "dataset_dir",
    "dataset_path",
    "empty_tasks",
    "list_datasets",
    "open_dataset",
    "parse_dataset_id",
    "resolve",
    "validate_arrays",
    "validate_dataset_id",
    "validate_metadata",
    "verify_dataset",
]


def __getattr__(name):
    if name == "VoxelTorchDataset":
        from voxbench.data.torch_dataset import VoxelTorchDataset

        return VoxelTorchDataset
    raise AttributeError(f"module 'voxbench.data' has no attribute {name!r}")
