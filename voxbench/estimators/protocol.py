"""The estimator contract's types: the :class:`Estimator` protocol, :class:`Prediction` and :class:`TaskBatch`
(from :mod:`voxbench.data.batch`), the errors loading and checking raise, and :class:`DatasetIdentity`."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from voxbench.data.batch import Prediction, TaskBatch

#: importlib.metadata entry-point group third-party estimators register under.
ENTRY_POINT_GROUP = "voxbench.estimators"

#: What a prediction of one task may depend on: the task alone, or every voxel of its frame.
CONTEXTS = ("voxel", "scan")

#: Tasks per predict call when a whole split is predicted.
DEFAULT_BATCH_SIZE = 1024

#: The largest translation component a prediction may hold, m (voxels are metres across: a larger
#: one is a bug, and its square would overflow the RMS).
MAX_TRANSLATION_M = 1e3


@runtime_checkable
class Estimator(Protocol):
    """A per-voxel estimator. ``fit(train: VoxelSplit, *, seed: int, ...)`` is optional.

    name: a short identifier used in tables and error messages.
    predict(batch): a :class:`Prediction` with ``translation`` (B, 3) float64 (the estimated
    ``t_true``: added to the new scan's points it aligns them with the keyframe, keyframe
    frame, m) and/or ``bias_score`` (B,) float64 (higher = more likely biased), row i for
    task i of the batch. It must not read truth (the batch has none), must be deterministic,
    and must not depend on which other tasks share the batch (for ``context = "scan"``
    estimators: on which other *frames* do).
    """

    name: str

    def predict(self, batch: TaskBatch) -> Prediction: ...


class EstimatorLoadError(ImportError):
    """An estimator spec could not be loaded; the message names the spec and what failed."""


class CheckpointNotFound(EstimatorLoadError):
    """No checkpoint of a baseline folder names the dataset it is loaded for; the message names the
    dataset, the folders searched and the ``voxbench train`` command that makes the checkpoint."""

    def __init__(self, message: str, *, train_command: str | None = None, cards: tuple[Path, ...] = ()):
        super().__init__(message)
        self.train_command = train_command
        self.cards = tuple(cards)


class CheckpointMismatch(CheckpointNotFound):
    """A checkpoint names the dataset's id but another content hash (trained on another version of the
    data); ``cards`` are the mismatching cards. The message names both hashes and the retrain command."""


class UntrainedEstimator(EstimatorLoadError):
    """An estimator loaded for a dataset reports ``trained = False`` (randomly initialised weights)."""


class CheckFailed(AssertionError):
    """An estimator broke the contract; the message names the estimator and what it did wrong."""


@dataclass(frozen=True)
class DatasetIdentity:
    """Which dataset an estimator is loaded for.

    dataset_id: ``<namespace>/<name>-v<N>`` (e.g. ``voxbench/forest-v0``); content_hash: the
    dataset's content hash (64 hex digits). :attr:`name` is the id without namespace and version.
    definition_digest: the digest of its definition (:func:`voxbench.definition.definition_digest`; None for a
    dataset made before it was recorded); fingerprint: its statistical fingerprint
    (:mod:`voxbench.data.fingerprint`, or None); release_of: for a canonical release (a file of some of a dataset's
    splits, :mod:`voxbench.data.release`), its metadata's ``release_of`` ``{"content_hash", "counts"}`` of the full
    dataset it was cut from, else None. None of the three takes part in equality: the id and content hash do.
    """

    dataset_id: str
    content_hash: str
    definition_digest: str | None = field(default=None, compare=False)
    fingerprint: dict | None = field(default=None, compare=False, repr=False)
    release_of: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        for field_name in ("dataset_id", "content_hash"):
            value = getattr(self, field_name)
            if not isinstance(value, str) or not value:
                raise ValueError(f"DatasetIdentity.{field_name}: expected a non-empty string, got {value!r}")
        if self.definition_digest is not None and (
            not isinstance(self.definition_digest, str) or not self.definition_digest
        ):
            raise ValueError(
                f"DatasetIdentity.definition_digest: expected None or a non-empty string, got {self.definition_digest!r}"
            )
        if self.release_of is not None and not isinstance(self.release_of, dict):
            raise ValueError(f"DatasetIdentity.release_of: expected None or a dict, got {self.release_of!r}")

    @property
    def source_content_hash(self) -> str | None:
        """The content hash of the full dataset a release was cut from (``release_of``), None for any other file."""
        value = (self.release_of or {}).get("content_hash")
        return value if isinstance(value, str) and value else None

    @property
    def name(self) -> str:
        """``voxbench/modelnet40-lidar-v3`` -> ``modelnet40-lidar`` (the folder a checkpoint for it goes in)."""
        return re.sub(r"-v\d+$", "", self.dataset_id.rsplit("/", 1)[-1])

    @classmethod
    def of(cls, dataset: Any) -> "DatasetIdentity":
        """The identity of a :class:`~voxbench.data.VoxelDataset` (``.metadata["dataset_id"]``, ``.content_hash``),
        a split of one (``.dataset``), a ``(dataset_id, content_hash)`` pair, a mapping with those keys (a
        training card), or a DatasetIdentity. Raises ValueError saying what is missing."""
        if isinstance(dataset, cls):
            return dataset
        if isinstance(dataset, tuple) and len(dataset) == 2:
            return cls(*dataset)
        if isinstance(dataset, dict):
            return cls(
                dataset.get("dataset_id"),
                dataset.get("content_hash"),
                dataset.get("definition_digest"),
                dataset.get("fingerprint"),
            )
        holder = dataset if hasattr(dataset, "metadata") else getattr(dataset, "dataset", None)
        meta = getattr(holder, "metadata", None)
        if isinstance(meta, dict):
            return cls(
                meta.get("dataset_id"),
                getattr(holder, "content_hash", None) or meta.get("content_hash"),
                meta.get("definition_digest"),
                meta.get("fingerprint"),
                meta.get("release_of") if isinstance(meta.get("release_of"), dict) else None,
            )
        raise ValueError(
            f"dataset {dataset!r}: expected a VoxelDataset, a split, a (dataset_id, content_hash) pair "
            "or a dict with those keys"
        )


def estimator_context(est: Any) -> str:
    """``est.context`` (``"voxel"`` when absent); raises ValueError on another value."""
    context = getattr(est, "context", "voxel")
    if context not in CONTEXTS:
        raise ValueError(f"estimator {getattr(est, 'name', est)!r}: context {context!r} is not one of {CONTEXTS}")
    return context
