"""The estimator contract: the Estimator protocol, the loader of baselines and plug-ins, and check_estimator.

An estimator sees a :class:`TaskBatch` (the schema's visible fields, never the truth)
and returns a :class:`Prediction`: a per-voxel translation ``(B, 3)`` (keyframe frame,
m), a bias score ``(B,)`` (higher = more likely biased), or both::

    est = load("baselines/pointnet")                 # a baseline folder
    est = load("baselines/pointnet", dataset=ds)     # ... with the checkpoint trained on ds (id + content hash)
    est = load("mypkg.estimators:MyEstimator")       # module:attr (instance, class or factory)
    est = load("my-estimator")                       # entry point in group "voxbench.estimators"
    check_estimator(est)                             # the contract a plug-in must pass
    pred = predict_split(est, ds["test"])            # whole split, 1024 tasks per call

An estimator has ``context = "voxel"`` (the default: each task is predicted on its own)
or ``context = "scan"`` (a task's prediction may use the other voxels of its frame, e.g.
the 2-sigma filter; such estimators are always given whole frames).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import json
import os
import inspect
import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench.data.batch import Prediction, TaskBatch
from voxbench.data.schema import CAUSE_FIELDS, TRUTH_FIELDS, VISIBLE_FIELDS, empty_tasks

__all__ = [
    "TaskBatch",
    "Prediction",
    "Estimator",
    "ENTRY_POINT_GROUP",
    "CONTEXTS",
    "EstimatorLoadError",
    "CheckpointNotFound",
    "CheckpointMismatch",
    "UntrainedEstimator",
    "CheckFailed",
    "DatasetIdentity",
    "load",
    "folder_config",
    "find_checkpoint",
    "baseline_module",
    "estimator_context",
    "frame_chunks",
    "predict_batches",
    "predict_split",
    "predict_split_checked",
    "value_problem",
    "MAX_TRANSLATION_M",
    "synthetic_tasks",
    "check_estimator",
]

#: importlib.metadata entry-point group third-party estimators register under.
ENTRY_POINT_GROUP = "voxbench.estimators"
#: What a prediction of one task may depend on: the task alone, or every voxel of its frame.
CONTEXTS = ("voxel", "scan")
#: Tasks per predict call when a whole split is predicted.
DEFAULT_BATCH_SIZE = 1024
#: The largest translation component a prediction may hold, m (voxels are metres across: a larger
#: one is a bug, and its square would overflow the RMS).
MAX_TRANSLATION_M = 1e3
#: Tasks of the spot check (determinism, batch left unchanged) ``voxbench evaluate`` runs first.
SPOT_CHECK_TASKS = 64
#: The file a baseline folder must hold, and the config files read from it (first found wins).
ESTIMATOR_FILE = "estimator.py"
CONFIG_FILES = ("config.toml", "config.json")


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
    """

    dataset_id: str
    content_hash: str

    def __post_init__(self):
        for field_name in ("dataset_id", "content_hash"):
            value = getattr(self, field_name)
            if not isinstance(value, str) or not value:
                raise ValueError(f"DatasetIdentity.{field_name}: expected a non-empty string, got {value!r}")

    @property
    def name(self) -> str:
        """``voxbench/modelnet40-lidar-v1`` -> ``modelnet40-lidar`` (the folder a checkpoint for it goes in)."""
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
            return cls(dataset.get("dataset_id"), dataset.get("content_hash"))
        holder = dataset if hasattr(dataset, "metadata") else getattr(dataset, "dataset", None)
        meta = getattr(holder, "metadata", None)
        if isinstance(meta, dict):
            return cls(meta.get("dataset_id"), getattr(holder, "content_hash", None) or meta.get("content_hash"))
        raise ValueError(f"dataset {dataset!r}: expected a VoxelDataset, a split, a (dataset_id, content_hash) pair "
                         "or a dict with those keys")


# --------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------


def load(spec: str | os.PathLike, *, dataset: Any = None, allow_untrained: bool = False, **config: Any) -> Estimator:
    """Load an estimator from a baseline folder, a ``module:attr`` string or an entry-point name.

    dataset: None (load as configured), or the dataset the estimator is loaded *for*: a
      :class:`~voxbench.data.VoxelDataset`, a ``(dataset_id, content_hash)`` pair or a
      :class:`DatasetIdentity`. Its identity is passed as ``dataset=`` to a factory that has a
      ``dataset`` parameter (a baseline folder's ``make_estimator``, a class or a factory), which
      picks the checkpoint trained on it (``baselines/pointnet``: the card naming that id and
      content hash, see :func:`find_checkpoint`). An estimator loaded for a dataset that reports
      ``trained = False`` is refused: its ``checkpoint_error`` (a :class:`CheckpointNotFound` or
      :class:`CheckpointMismatch` naming the ``voxbench train`` command) is raised, else an
      :class:`UntrainedEstimator` -- unless ``allow_untrained``, which returns it as it is.
    spec:
      - a folder holding ``estimator.py`` (e.g. ``"baselines/pointnet"``; relative paths are
        tried from the working directory, then from the voxbench checkout). The module is
        imported under a unique name (``voxbench_baseline_<folder>_<hash of its path>``) so
        that folders do not clash. It exposes ``make_estimator(**config) -> Estimator`` (called
        with the folder's ``config.toml`` / ``config.json`` top-level keys, updated by
        ``config``) or an ``ESTIMATOR`` object.
      - ``"package.module:attr"`` (``attr`` may be dotted): an Estimator instance, a class
        (instantiated with ``config``) or a factory (called with ``config``).
      - a name registered in the entry-point group ``voxbench.estimators`` (same resolution
        as ``module:attr``).
    config: keyword settings for the factory (override the folder's config file).

    Raises :class:`EstimatorLoadError` naming the spec and what failed.
    """
    identity = None if dataset is None else DatasetIdentity.of(dataset)
    if isinstance(spec, os.PathLike):
        est = _load_folder(Path(spec), str(spec), config, identity)
    elif not isinstance(spec, str) or not spec:
        raise EstimatorLoadError(f"estimator spec {spec!r}: expected a folder path, 'module:attr' or an entry-point name")
    elif ":" in spec and not Path(spec).exists():
        est = _load_attr(spec, config, identity)
    elif "/" in spec or os.sep in spec or spec.startswith(".") or Path(spec).is_dir():
        est = _load_folder(Path(spec), spec, config, identity)
    else:
        est = _load_entry_point(spec, config, identity)
    if identity is not None and getattr(est, "trained", True) is False and not allow_untrained:
        error = getattr(est, "checkpoint_error", None)
        if isinstance(error, EstimatorLoadError):
            raise error
        raise UntrainedEstimator(
            f"estimator spec {str(spec)!r}: {est.name!r} reports untrained weights for {identity.dataset_id}; "
            f"train it first (voxbench train {spec} --data {identity.dataset_id}) or allow untrained weights explicitly"
        )
    return est


def _accepts_dataset(factory: Any) -> bool:
    """Whether ``factory`` has a parameter named ``dataset`` (a ``**kwargs`` catch-all does not count)."""
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False
    p = params.get("dataset")
    return p is not None and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)


def _with_dataset(factory: Any, config: dict, identity: DatasetIdentity | None) -> dict:
    return {**config, "dataset": identity} if identity is not None and _accepts_dataset(factory) else config


def folder_config(folder: str | os.PathLike) -> dict:
    """The settings a baseline folder's ``config.toml`` / ``config.json`` gives its factory ({} if none)."""
    path = _find_folder(Path(folder))
    if path is None:
        raise EstimatorLoadError(f"estimator spec {str(folder)!r}: no such folder (tried {folder} and {_checkout_root() / folder})")
    return _read_config(path, str(folder))


def _shown(path: Path) -> str:
    """``path`` relative to the checkout root when it lies inside it (as a command would name it), else absolute."""
    path = Path(path).resolve()
    try:
        return path.relative_to(_checkout_root()).as_posix()
    except ValueError:
        return str(path)


def find_checkpoint(dataset: Any, dirs, *, card_name: str, baseline: str | os.PathLike, variant: str | None = None) -> Path:
    """The training card of the checkpoint trained on ``dataset``, among a baseline folder's checkpoints.

    dataset: anything :meth:`DatasetIdentity.of` takes. dirs: folders searched in order (absolute,
    or relative to ``baseline``); in each, ``<dir>/<card_name>`` and ``<dir>/*/<card_name>`` are read
    (e.g. ``weights/modelnet40-lidar/card-small.json``). The first card, in that order (sorted within
    a folder), whose ``dataset_id`` and ``content_hash`` both equal the dataset's is returned; the
    checkpoint itself is the file its ``"weights"`` key names, beside it. baseline: the baseline folder
    (for paths and the train command); variant: named in the train command when not the default.

    Raises :class:`CheckpointMismatch` when no card matches but some name the dataset's id with
    another content hash (the message names both hashes), else :class:`CheckpointNotFound`; both
    name the command that makes the missing checkpoint,
    ``voxbench train <baseline> --data <dataset_id> --out <dirs[0]>/<dataset name>`` (``--variant <variant>``
    after it for a non-default variant).
    """
    identity = DatasetIdentity.of(dataset)
    base = Path(baseline).resolve()
    folders = [Path(d) if Path(d).is_absolute() else base / d for d in dirs]
    if not folders:
        raise ValueError(f"find_checkpoint: no folders to search for {card_name} of {_shown(base)}")
    cards, seen = [], set()
    for folder in folders:
        for path in [folder / card_name, *sorted(folder.glob(f"*/{card_name}"))]:
            if path.is_file() and path.resolve() not in seen:
                seen.add(path.resolve())
                cards.append(path)
    same_id = []
    for path in cards:
        try:
            card = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise EstimatorLoadError(f"checkpoint card {_shown(path)}: cannot read it as JSON: {e}") from e
        if not isinstance(card, dict):
            raise EstimatorLoadError(f"checkpoint card {_shown(path)}: expected a JSON object, got {type(card).__name__}")
        if card.get("dataset_id") == identity.dataset_id:
            if card.get("content_hash") == identity.content_hash:
                return path
            same_id.append((path, str(card.get("content_hash"))))
    out = folders[0] / identity.name
    command = f"voxbench train {_shown(base)} --data {identity.dataset_id} --out {_shown(out)}"
    if variant is not None:
        command += f" --variant {variant}"
    searched = ", ".join(f"{_shown(f)}/[*/]{card_name}" for f in folders)
    if same_id:
        names = "; ".join(f"{_shown(p)} has content hash {h[:16]}" for p, h in same_id)
        raise CheckpointMismatch(
            f"{_shown(base)}: no checkpoint trained on {identity.dataset_id} with content hash {identity.content_hash[:16]}: "
            f"{names} (trained on another version of the data). Retrain it: {command}",
            train_command=command, cards=tuple(p for p, _ in same_id))
    found = sorted({str(json.loads(p.read_text()).get("dataset_id")) for p in cards})
    raise CheckpointNotFound(
        f"{_shown(base)}: no checkpoint trained on {identity.dataset_id} (searched {searched}; "
        f"cards found for: {', '.join(found) or 'none'}). Train it: {command}",
        train_command=command)


def _checkout_root() -> Path:
    """The folder above the voxbench package (the repository, for an editable install)."""
    return Path(__file__).resolve().parent.parent


def _find_folder(path: Path) -> Path | None:
    candidates = [path]
    if not path.is_absolute():
        candidates.append(_checkout_root() / path)
    for c in candidates:
        if c.is_dir():
            return c.resolve()
    return None


def _read_config(folder: Path, spec: str) -> dict:
    for name in CONFIG_FILES:
        path = folder / name
        if not path.is_file():
            continue
        try:
            if name.endswith(".toml"):
                with open(path, "rb") as fh:
                    return tomllib.load(fh)
            return json.loads(path.read_text())
        except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
            raise EstimatorLoadError(f"estimator spec {spec!r}: cannot parse {path}: {e}") from e
    return {}


def _module_name(folder: Path) -> str:
    slug = re.sub(r"\W", "_", folder.name) or "estimator"
    digest = hashlib.sha1(str(folder).encode()).hexdigest()[:10]
    return f"voxbench_baseline_{slug}_{digest}"


def _import_folder(folder: Path, spec: str):
    """The module of ``folder/estimator.py``, imported once under a unique name."""
    name = _module_name(folder)
    if name in sys.modules:
        return sys.modules[name]
    file = folder / ESTIMATOR_FILE
    if not file.is_file():
        raise EstimatorLoadError(f"estimator spec {spec!r}: folder {folder} has no {ESTIMATOR_FILE}")
    module_spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module
    try:
        module_spec.loader.exec_module(module)
    except (Exception, SystemExit) as e:  # a plug-in's sys.exit() is a load error
        del sys.modules[name]
        raise EstimatorLoadError(f"estimator spec {spec!r}: importing {file} failed: {type(e).__name__}: {e}") from e
    return module


def baseline_module(folder: str | os.PathLike):
    """The imported ``estimator.py`` module of a baseline folder (the one :func:`load` uses), to reach
    its classes and helpers, e.g. ``baseline_module("baselines/oracle").Oracle.from_split(split)``."""
    spec = str(folder)
    path = _find_folder(Path(folder))
    if path is None:
        raise EstimatorLoadError(f"estimator spec {spec!r}: no such folder (tried {folder} and {_checkout_root() / folder})")
    return _import_folder(path, spec)


def _load_folder(path: Path, spec: str, config: dict, identity: DatasetIdentity | None = None) -> Estimator:
    folder = _find_folder(path)
    if folder is None:
        raise EstimatorLoadError(f"estimator spec {spec!r}: no such folder (tried {path} and {_checkout_root() / path})")
    module = _import_folder(folder, spec)
    settings = {**_read_config(folder, spec), **config}
    if hasattr(module, "make_estimator"):
        settings = _with_dataset(module.make_estimator, settings, identity)
        try:
            est = module.make_estimator(**settings)
        except EstimatorLoadError:
            raise
        except (Exception, SystemExit) as e:  # a plug-in's sys.exit() is a load error
            raise EstimatorLoadError(
                f"estimator spec {spec!r}: make_estimator({', '.join(sorted(settings))}) failed: {type(e).__name__}: {e}"
            ) from e
    elif hasattr(module, "ESTIMATOR"):
        if config:
            raise EstimatorLoadError(f"estimator spec {spec!r}: exposes ESTIMATOR, which takes no settings (got {sorted(config)})")
        est = module.ESTIMATOR
    else:
        raise EstimatorLoadError(f"estimator spec {spec!r}: {folder / ESTIMATOR_FILE} defines neither make_estimator nor ESTIMATOR")
    return _as_estimator(est, spec)


def _resolve_object(obj: Any, spec: str, config: dict, identity: DatasetIdentity | None = None) -> Estimator:
    """An Estimator from an instance, a class or a factory."""
    if _is_estimator(obj):
        if config:
            raise EstimatorLoadError(f"estimator spec {spec!r}: is an instance, it takes no settings (got {sorted(config)})")
        return _as_estimator(obj, spec)
    if callable(obj):
        config = _with_dataset(obj, config, identity)
        try:
            est = obj(**config)
        except EstimatorLoadError:
            raise
        except (Exception, SystemExit) as e:  # a plug-in's sys.exit() is a load error
            raise EstimatorLoadError(f"estimator spec {spec!r}: calling {obj!r} failed: {type(e).__name__}: {e}") from e
        return _as_estimator(est, spec)
    raise EstimatorLoadError(f"estimator spec {spec!r}: {obj!r} is neither an estimator (name + predict) nor a class or factory")


def _load_attr(spec: str, config: dict, identity: DatasetIdentity | None = None) -> Estimator:
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise EstimatorLoadError(f"estimator spec {spec!r}: expected 'module:attr'")
    try:
        module = importlib.import_module(module_name)
    except (Exception, SystemExit) as e:  # a plug-in's sys.exit() is a load error
        raise EstimatorLoadError(f"estimator spec {spec!r}: cannot import module {module_name!r}: {type(e).__name__}: {e}") from e
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise EstimatorLoadError(f"estimator spec {spec!r}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return _resolve_object(obj, spec, config, identity)


def _entry_points() -> dict:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _load_entry_point(spec: str, config: dict, identity: DatasetIdentity | None = None) -> Estimator:
    eps = _entry_points()
    if spec not in eps:
        known = ", ".join(sorted(eps)) or "none installed"
        raise EstimatorLoadError(
            f"estimator spec {spec!r}: not a folder, not 'module:attr', and not an entry point "
            f"in group {ENTRY_POINT_GROUP!r} (registered: {known})"
        )
    try:
        obj = eps[spec].load()
    except (Exception, SystemExit) as e:  # a plug-in's sys.exit() is a load error
        raise EstimatorLoadError(
            f"estimator spec {spec!r}: loading entry point {eps[spec].value!r} failed: {type(e).__name__}: {e}"
        ) from e
    return _resolve_object(obj, spec, config, identity)


def _is_estimator(obj: Any) -> bool:
    return not isinstance(obj, type) and hasattr(obj, "predict") and hasattr(obj, "name")


def _as_estimator(est: Any, spec: str) -> Estimator:
    if not _is_estimator(est):
        raise EstimatorLoadError(f"estimator spec {spec!r}: produced {est!r}, which lacks a 'name' or a 'predict' method")
    return est


# --------------------------------------------------------------------------------------
# prediction over many tasks
# --------------------------------------------------------------------------------------


def estimator_context(est: Any) -> str:
    """``est.context`` (``"voxel"`` when absent); raises ValueError on another value."""
    context = getattr(est, "context", "voxel")
    if context not in CONTEXTS:
        raise ValueError(f"estimator {getattr(est, 'name', est)!r}: context {context!r} is not one of {CONTEXTS}")
    return context


def frame_chunks(frame: np.ndarray, batch_size: int) -> list[np.ndarray]:
    """Task indices grouped into chunks of whole frames, each of at most ``batch_size`` tasks
    (a larger frame is a chunk of its own).

    frame: (B,) int frame id of each task (any order). Returns a list of ascending int64
    index arrays that together cover ``range(B)`` once.
    """
    frame = np.asarray(frame)
    order = np.argsort(frame, kind="stable")
    _, starts, sizes = np.unique(frame[order], return_index=True, return_counts=True)
    chunks, begin, total = [], 0, 0
    for i, size in enumerate(sizes):
        if total and total + size > batch_size:
            chunks.append(np.sort(order[starts[begin]:starts[i]]))
            begin, total = i, 0
        total += size
    if len(sizes):
        chunks.append(np.sort(order[starts[begin]:]))
    return chunks


def _concat(preds: list[Prediction], n: int, order: np.ndarray | None = None) -> Prediction:
    out = {}
    for field in ("translation", "bias_score"):
        parts = [getattr(p, field) for p in preds]
        if all(p is None for p in parts):
            out[field] = None
            continue
        if any(p is None for p in parts):
            raise ValueError(f"predictions disagree on whether {field} is given")
        joined = np.concatenate(parts)
        if order is not None:
            full = np.empty_like(joined)
            full[order] = joined
            joined = full
        out[field] = joined
    pred = Prediction(**out)
    return pred.check_length(n)


def predict_batches(est: Estimator, batch: TaskBatch, batch_size: int = DEFAULT_BATCH_SIZE) -> Prediction:
    """``est.predict`` over ``batch`` in calls of at most ``batch_size`` tasks (whole frames
    for ``context = "scan"`` estimators). Returns one Prediction, rows in the batch's order."""
    n = len(batch)
    if estimator_context(est) == "scan":
        chunks = frame_chunks(batch.frame, batch_size)
    else:
        chunks = [np.arange(s, min(s + batch_size, n)) for s in range(0, n, batch_size)]
    preds = [_checked_call(est, batch.take(c)) for c in chunks]
    return _concat(preds, n, np.concatenate(chunks) if chunks else np.zeros(0, np.int64))


def predict_split(est: Estimator, split, *, index=None, batch_size: int = DEFAULT_BATCH_SIZE, progress: bool = False) -> Prediction:
    """Predict every task of a split (``VoxelSplit``: ``len()``, ``.arrays(fields, index)``, ``.batch(index)``).

    index: optional ascending int array of task indices (default: all). Tasks are read
    ``batch_size`` at a time (whole frames for ``context = "scan"`` estimators). Returns a
    Prediction with one row per task of ``index``, in its order.
    """
    from tqdm.auto import tqdm

    index = np.arange(len(split)) if index is None else np.asarray(index, dtype=np.int64)
    n = len(index)
    if estimator_context(est) == "scan":
        frame = np.asarray(split.arrays(["frame"], index)["frame"])
        chunks = frame_chunks(frame, batch_size)
    else:
        chunks = [np.arange(s, min(s + batch_size, n)) for s in range(0, n, batch_size)]
    preds = []
    for c in tqdm(chunks, desc=f"predict {getattr(est, 'name', '?')}", disable=not progress, unit="batch"):
        preds.append(_checked_call(est, split.batch(index[c])))
    return _concat(preds, n, np.concatenate(chunks) if chunks else np.zeros(0, np.int64))


def _checked_call(est: Estimator, batch: TaskBatch) -> Prediction:
    pred = est.predict(batch)
    if not isinstance(pred, Prediction):
        raise TypeError(f"estimator {getattr(est, 'name', est)!r}: predict returned {type(pred).__name__}, not a Prediction")
    return pred.check_length(len(batch), who=f"estimator {getattr(est, 'name', est)!r}")


# --------------------------------------------------------------------------------------
# synthetic tasks (for check_estimator and tests)
# --------------------------------------------------------------------------------------


def _surface_samples(shape_kind: np.ndarray, half: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """(B, m, 3) points on the surface of boxes (kind 0) or ellipsoids (kind 1) with half-extents ``half`` (B, 3), body frame."""
    B = len(half)
    # ellipsoid: scaled unit-sphere directions
    d = rng.standard_normal((B, m, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    ellipsoid = d * half[:, None, :]
    # box: a face drawn by area, a uniform point on it
    a = half[:, [1, 0, 0]] * half[:, [2, 2, 1]]  # (B, 3) face areas / 4 of the faces normal to x, y, z
    p = np.repeat(a, 2, axis=1) / (2 * a.sum(axis=1, keepdims=True))  # (B, 6)
    face = (rng.random((B, m, 1)) > np.cumsum(p, axis=1)[:, None, :]).sum(axis=2)  # (B, m) in 0..5
    face = np.minimum(face, 5)
    box = (2 * rng.random((B, m, 3)) - 1) * half[:, None, :]
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    np.put_along_axis(box, axis[..., None], (sign * np.take_along_axis(half, axis, axis=1))[..., None], axis=2)
    return np.where((shape_kind == 0)[:, None, None], box, ellipsoid)


def _visible_subset(cand: np.ndarray, visible: np.ndarray, n: int, rng: np.random.Generator):
    """Pick n of each row's visible candidates (all if fewer, repeated to fill); return (B, n, 3), counts (B,)."""
    key = rng.random(visible.shape) + (~visible) * 2.0
    order = np.argsort(key, axis=1)
    count = np.maximum(visible.sum(axis=1), 1)
    pick = order[np.arange(len(cand))[:, None], np.arange(n)[None, :] % count[:, None]]
    return np.take_along_axis(cand, pick[..., None], axis=1), count


def _masked_stats(cand: np.ndarray, visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (B, 3) and sample covariance (B, 3, 3) of each row's visible candidates."""
    w = visible.astype(np.float64)
    count = np.maximum(w.sum(axis=1), 2.0)
    mean = (cand * w[..., None]).sum(axis=1) / count[:, None]
    d = (cand - mean[:, None, :]) * w[..., None]
    cov = np.einsum("bmi,bmj->bij", d, d) / (count - 1)[:, None, None]
    return mean, cov


def synthetic_tasks(
    n_frames: int,
    voxels_per_frame: int,
    rng: np.random.Generator,
    *,
    n_points: int = 32,
    shadowed: bool = False,
    rotate: bool = True,
    t_sigma_m: float = 0.1,
    candidates_per_point: int = 6,
    voxel_half_edge_m: float = 1.0,
    bias_threshold_m: float = 0.05,
) -> dict[str, np.ndarray]:
    """Small object-like tasks with a known translation, every field of ``schema.TASK_FIELDS``.

    Each task is one voxel (a cube of half-edge ``voxel_half_edge_m``) holding one random box
    or ellipsoid (half-extents 0.15-0.6 m, randomly rotated when ``rotate``), scanned twice
    with independent surface samples. The new scan is displaced by ``-t_true`` (one
    ``t_true ~ N(0, t_sigma_m)`` per frame: frames are rigid), so ``t_true`` added to the new
    points aligns them. ``shadowed``: the new scan sees only the half of the surface on one
    side of a random plane through the object's centre (a half-space cut), which biases the
    mean (D2D) estimate while the visible geometry still determines ``t_true``.

    The voxel's "all points" are ``candidates_per_point * n_points`` surface samples per
    scan (before the cut); ``n_points`` of them are sampled for the estimator. U, eigvals
    from the keyframe covariance, L by the ICET rule against the voxel cube, truth and
    bias labels as in the schema. Returns field name -> (B, ...) array, B = n_frames * voxels_per_frame.
    """
    from voxbench.voxels import eigen_axes

    B = n_frames * voxels_per_frame
    m = candidates_per_point * n_points
    tasks = empty_tasks(B, n_points)
    frame = np.repeat(np.arange(n_frames), voxels_per_frame)
    kind = rng.integers(0, 2, B)
    half = rng.uniform(0.15, 0.6, (B, 3))
    R = Rotation.random(B, random_state=rng).as_matrix() if rotate else np.broadcast_to(np.eye(3), (B, 3, 3))
    center = rng.uniform(-20.0, 20.0, (B, 3)) * np.array([1.0, 1.0, 0.1])
    t_true = rng.normal(0.0, t_sigma_m, (n_frames, 3))[frame]

    def scan(visible_mask_fn):
        body = _surface_samples(kind, half, m, rng)
        visible = visible_mask_fn(body)
        world = center[:, None, :] + np.einsum("bij,bmj->bmi", R, body)
        return world, visible

    ref_w, ref_vis = scan(lambda body: np.ones(body.shape[:2], dtype=bool))
    if shadowed:
        cut = rng.standard_normal((B, 3))
        cut /= np.linalg.norm(cut, axis=1, keepdims=True)
        new_w, new_vis = scan(lambda body: np.einsum("bmi,bi->bm", body, cut) >= 0.0)
    else:
        new_w, new_vis = scan(lambda body: np.ones(body.shape[:2], dtype=bool))
    new_w = new_w - t_true[:, None, :]

    mean_ref, cov_ref = _masked_stats(ref_w, ref_vis)
    mean_new, cov_new = _masked_stats(new_w, new_vis)
    pts_ref, count_ref = _visible_subset(ref_w, ref_vis, n_points, rng)
    pts_new, count_new = _visible_subset(new_w, new_vis, n_points, rng)
    eigvals, U = eigen_axes(cov_ref)
    # ICET rule: axis k is ambiguous when both ends mean +- 3 sigma u_k leave the voxel cube
    lo, hi = center - voxel_half_edge_m, center + voxel_half_edge_m
    arm = np.swapaxes(U, 1, 2) * (3.0 * np.sqrt(np.clip(eigvals, 0, None)))[:, :, None]  # (B, k, 3)
    ends = np.stack([mean_ref[:, None] + arm, mean_ref[:, None] - arm], axis=2)  # (B, k, 2, 3)
    inside = ((ends >= lo[:, None, None]) & (ends <= hi[:, None, None])).all(axis=3)
    L = inside.any(axis=2)

    d2d_full = mean_ref - mean_new
    d2d_sampled = pts_ref.mean(axis=1) - pts_new.mean(axis=1)

    def compact(v):
        return np.einsum("bji,bj->bi", U, v) * L

    tasks.update(
        points_ref=(pts_ref - mean_ref[:, None]).astype(np.float32),
        points_new=(pts_new - mean_ref[:, None]).astype(np.float32),
        U=U, eigvals=eigvals, L=L, mean_ref=mean_ref, mean_new=mean_new, cov_ref=cov_ref, cov_new=cov_new,
        bounds_lo=lo, bounds_hi=hi, center=center, d2d_full=d2d_full, d2d_sampled=d2d_sampled,
        count_ref=count_ref.astype(np.int32), count_new=count_new.astype(np.int32),
        frame=frame.astype(np.int32), voxel=(np.arange(B) % voxels_per_frame).astype(np.int32),
        t_true=t_true, err_full=d2d_full - t_true, err_sampled=d2d_sampled - t_true,
        err_full_compact=compact(d2d_full - t_true), err_sampled_compact=compact(d2d_sampled - t_true),
        bias_label=np.linalg.norm(compact(d2d_full - t_true), axis=1) > bias_threshold_m,
        overlap=np.full(B, 0.5 if shadowed else 1.0, dtype=np.float32),
        range_m=np.linalg.norm(mean_ref, axis=1).astype(np.float32),
        class_id=kind.astype(np.int16),
    )
    return tasks


def check_tasks(seed: int = 0) -> dict[str, np.ndarray]:
    """The tasks :func:`check_estimator` uses by default: 6 frames of 8 voxels, 32 points each, half shadowed."""
    rng = np.random.default_rng(seed)
    a = synthetic_tasks(3, 8, rng, n_points=32, shadowed=False)
    b = synthetic_tasks(3, 8, rng, n_points=32, shadowed=True)
    b["frame"] = b["frame"] + 3
    return {k: np.concatenate([a[k], b[k]]) for k in a}


# --------------------------------------------------------------------------------------
# check_estimator
# --------------------------------------------------------------------------------------


def _fail(name: str, what: str) -> CheckFailed:
    return CheckFailed(f"estimator {name!r}: {what}")


def value_problem(field: str, values: np.ndarray) -> str | None:
    """What breaks the contract in a prediction field's values, or None.

    field: ``"translation"`` ((B, 3), m) or ``"bias_score"`` ((B,)). Both must be finite (an
    infinite score would leave the ROC undefined); a translation component must lie within
    ``±MAX_TRANSLATION_M`` (a larger one overflows the squared errors of the RMS). The same
    rule is applied by :func:`check_estimator`, by ``voxbench evaluate`` and by the
    leaderboard's rescoring of a submission.
    """
    a = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    bad = ~np.isfinite(a)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        return f"is not finite at task {row} ({a[row].tolist()})"
    if field == "translation":
        big = np.abs(a) > MAX_TRANSLATION_M
        if big.any():
            row = int(np.flatnonzero(big.any(axis=1))[0])
            return f"is beyond ±{MAX_TRANSLATION_M:g} m at task {row} ({a[row].tolist()})"
    return None


def _validate(name: str, pred: Any, n: int, what: str) -> Prediction:
    """The prediction's fields checked against a batch of n tasks; CheckFailed naming the estimator."""
    if pred is None:
        raise _fail(name, f"predict returned None {what}, expected a Prediction")
    translation = getattr(pred, "translation", None)
    score = getattr(pred, "bias_score", None)
    if translation is None and score is None:
        raise _fail(name, f"predict returned {type(pred).__name__} with neither translation nor bias_score {what}")
    for field, value, tail in (("translation", translation, (3,)), ("bias_score", score, ())):
        if value is None:
            continue
        a = np.asarray(value)
        if a.shape != (n, *tail):
            raise _fail(name, f"{field} has shape {a.shape}, expected {(n, *tail)} {what}".rstrip())
        if not np.issubdtype(a.dtype, np.floating):
            raise _fail(name, f"{field} has dtype {a.dtype}, expected a float dtype {what}".rstrip())
        problem = value_problem(field, a)
        if problem:
            raise _fail(name, f"{field} {problem} {what}".rstrip())
    if not isinstance(pred, Prediction):
        raise _fail(name, f"predict returned {type(pred).__name__}, not a voxbench Prediction {what}".rstrip())
    return pred


def _predict(est: Any, name: str, batch: TaskBatch, what: str) -> Prediction:
    where = f" {what}" if what else ""
    try:
        pred = est.predict(batch)
    except CheckFailed:
        raise
    except AttributeError as e:
        hidden = [f for f in (*TRUTH_FIELDS, *CAUSE_FIELDS) if f"'{f}'" in str(e)]
        if hidden:
            raise _fail(name, f"predict reads {hidden[0]!r}, which estimators may not see ({e})") from e
        raise _fail(name, f"predict raised AttributeError{where}: {e}") from e
    except (Exception, SystemExit) as e:  # SystemExit: a plug-in calling sys.exit() must not end the caller silently
        raise _fail(name, f"predict raised {type(e).__name__}{where}: {e}") from e
    return _validate(name, pred, len(batch), what)


def predict_split_checked(est: Any, split, *, batch_size: int = DEFAULT_BATCH_SIZE, progress: bool = False,
                          spot_tasks: int = SPOT_CHECK_TASKS, where: str = "the split") -> Prediction:
    """:func:`predict_split` under the contract :func:`check_estimator` enforces; :class:`CheckFailed` naming the estimator.

    First a cheap spot check on the split's first ``spot_tasks`` tasks (whole frames for
    ``context = "scan"`` estimators): ``predict`` must leave the batch unchanged and give
    identical predictions on a second call with a fresh copy (deterministic). Then every task is
    predicted; any exception ``predict`` raises (``KeyError``, ``SystemExit`` included) becomes
    one ``CheckFailed`` message, and the whole prediction must keep :func:`value_problem`'s rule
    (finite, translations within ``±MAX_TRANSLATION_M``). ``where`` names the split in messages.
    Returns the Prediction (one row per task, in the split's order).
    """
    name = getattr(est, "name", None) or type(est).__name__
    n = len(split)
    if n == 0:
        raise ValueError(f"{where} has no tasks")
    try:
        context = estimator_context(est)
    except ValueError as e:
        raise _fail(name, str(e).split(": ", 1)[-1]) from e
    head = np.arange(min(n, spot_tasks))
    if context == "scan":
        frame = np.asarray(split.arrays(["frame"], np.arange(n))["frame"])
        head = np.flatnonzero(np.isin(frame, np.unique(frame[head])))
    batch = split.batch(head)
    before = {k: np.array(v, copy=True) for k, v in batch.as_dict().items()}
    first = _predict(est, name, batch, f"on the first {len(head)} tasks of {where}")
    for k, v in batch.as_dict().items():
        if not np.array_equal(v, before[k], equal_nan=np.issubdtype(np.asarray(v).dtype, np.floating)):
            raise _fail(name, f"predict modified the batch's {k!r} field (on the first {len(head)} tasks of {where})")
    second = _predict(est, name, TaskBatch.from_arrays({k: v.copy() for k, v in before.items()}),
                      f"on the first {len(head)} tasks of {where}, second call")
    _compare(name, first, second, f"between two calls on the first {len(head)} tasks of {where} (not deterministic)",
             exact=True, rtol=0, atol=0)
    try:
        pred = predict_split(est, split, batch_size=batch_size, progress=progress)
    except (Exception, SystemExit) as e:
        raise _fail(name, f"predict raised {type(e).__name__} on {where}: {e}") from e
    return _validate(name, pred, n, f"on {where}")


def _compare(name: str, a: Prediction, b: Prediction, what: str, *, exact: bool, rtol: float, atol: float) -> None:
    for field in ("translation", "bias_score"):
        x, y = getattr(a, field), getattr(b, field)
        if (x is None) != (y is None):
            raise _fail(name, f"{field} is given in one call and not in another ({what})")
        if x is None:
            continue
        same = np.array_equal(x, y) if exact else np.allclose(x, y, rtol=rtol, atol=atol)
        if not same:
            diff = np.abs(np.asarray(x, dtype=np.float64) - np.asarray(y, dtype=np.float64))
            diff = np.where(np.isnan(diff), np.inf, diff)
            row = int(np.unravel_index(np.argmax(diff), diff.shape)[0])
            raise _fail(name, f"{field} differs {what}: largest difference {diff.max():.3g} at task {row}")


def check_estimator(
    est: Any,
    *,
    tasks: dict[str, np.ndarray] | None = None,
    seed: int = 0,
    rtol: float = 1e-5,
    atol: float = 1e-6,
) -> None:
    """Check that ``est`` keeps the estimator contract; raise :class:`CheckFailed` naming it if not.

    Checks, on a small batch of synthetic tasks (:func:`check_tasks`, or ``tasks``: a dict of
    schema fields, truth included, for estimators such as the oracle that must be built
    from the same tasks): ``name`` is a non-empty string and ``context`` valid; ``predict``
    returns a :class:`Prediction` whose ``translation`` is (B, 3) float, finite and within
    ``±MAX_TRANSLATION_M`` and/or whose ``bias_score`` is (B,) float and finite (:func:`value_problem`); the batch passed holds no truth (reading
    a truth field fails the check); predictions are identical across two calls and the
    batch is left unchanged; and they do not depend on the batch: predicting the halves
    (and the reversed order) agrees with predicting the whole within ``rtol``/``atol``
    (across whole frames for ``context = "scan"`` estimators; voxel estimators also get a
    batch of one task). Fit the estimator first if it needs fitting.
    """
    name = getattr(est, "name", None)
    if not isinstance(name, str) or not name:
        raise CheckFailed(f"estimator {type(est).__name__}: 'name' must be a non-empty string, got {name!r}")
    if not callable(getattr(est, "predict", None)):
        raise _fail(name, "has no predict method")
    try:
        context = estimator_context(est)
    except ValueError as e:
        raise _fail(name, str(e).split(": ", 1)[-1]) from e

    arrays = check_tasks(seed) if tasks is None else tasks
    batch = TaskBatch.from_arrays({k: np.array(arrays[k]) for k in VISIBLE_FIELDS})
    for hidden in (*TRUTH_FIELDS, *CAUSE_FIELDS):
        if hasattr(batch, hidden):
            raise _fail(name, f"the check batch exposes the hidden field {hidden!r} (TaskBatch is broken)")
    before = {k: v.copy() for k, v in batch.as_dict().items()}
    n = len(batch)

    first = _predict(est, name, batch, "")
    for k, v in batch.as_dict().items():
        if not np.array_equal(v, before[k]):
            raise _fail(name, f"predict modified the batch's {k!r} field")
    second = _predict(est, name, TaskBatch.from_arrays({k: v.copy() for k, v in before.items()}), "on the second call")
    _compare(name, first, second, "between two calls on the same batch (not deterministic)", exact=True, rtol=0, atol=0)

    if context == "scan":
        frames = np.unique(batch.frame)
        if len(frames) < 2:
            raise _fail(name, "the check needs tasks from at least two frames for a scan-context estimator")
        first_half = np.isin(batch.frame, frames[: len(frames) // 2])
        parts = [np.flatnonzero(first_half), np.flatnonzero(~first_half)]
        unit = "frames"
        # reversed frame order, each frame's voxels kept in order
        reverse = np.concatenate([np.flatnonzero(batch.frame == f) for f in frames[::-1]])
    else:
        parts = [np.arange(n // 2), np.arange(n // 2, n)]
        unit = "tasks"
        reverse = np.arange(n)[::-1]
    halves = [_predict(est, name, batch.take(p), f"on a batch of {len(p)} {unit}") for p in parts]
    _compare(name, first, _concat(halves, n, np.concatenate(parts)),
             f"when the batch is predicted in two halves of whole {unit} (depends on the batch)", exact=False, rtol=rtol, atol=atol)
    rev = _predict(est, name, batch.take(reverse), "on the batch in reversed order")
    _compare(name, first, _concat([rev], n, reverse),
             "when the batch order is reversed (depends on the batch)", exact=False, rtol=rtol, atol=atol)
    if context == "voxel":
        one = _predict(est, name, batch.take(np.array([n - 1])), "on a batch of 1 task")
        _compare(name, _rows(first, slice(n - 1, n)), one, "on a batch of 1 task (depends on the batch)",
                 exact=False, rtol=rtol, atol=atol)


def _rows(pred: Prediction, index) -> Prediction:
    return Prediction(
        translation=None if pred.translation is None else pred.translation[index],
        bias_score=None if pred.bias_score is None else pred.bias_score[index],
    )
