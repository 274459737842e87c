"""Loading an estimator: from a baseline folder (``estimator.py`` + ``config.toml``), a ``module:attr`` string or an
entry point of group ``voxbench.estimators``; and finding a baseline's checkpoint by the dataset it was trained on."""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import json
import os
import re
import sys
import tomllib
import warnings
from pathlib import Path
from typing import Any

from voxbench.checkout import package_checkout, shipped_root
from voxbench.data.files import read_bytes
from voxbench.estimators.protocol import (
    ENTRY_POINT_GROUP,
    CheckpointMismatch,
    CheckpointNotFound,
    DatasetIdentity,
    Estimator,
    EstimatorLoadError,
    UntrainedEstimator,
)

#: The file a baseline folder must hold, and the config files read from it (first found wins).
ESTIMATOR_FILE = "estimator.py"

CONFIG_FILES = ("config.toml", "config.json")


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
    config: keyword settings for the factory (override the folder's config file). A file a setting names is
      the factory's to check before any work: ``baselines/pointnet``'s ``weights=`` (a relative path is
      relative to the working folder) must be a regular file, else :class:`EstimatorLoadError` names it.

    Raises :class:`EstimatorLoadError` naming the spec and what failed.
    """
    identity = None if dataset is None else DatasetIdentity.of(dataset)
    if isinstance(spec, os.PathLike):
        est = _load_folder(Path(spec), str(spec), config, identity)
    elif not isinstance(spec, str) or not spec:
        raise EstimatorLoadError(
            f"estimator spec {spec!r}: expected a folder path, 'module:attr' or an entry-point name"
        )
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
        raise EstimatorLoadError(f"estimator spec {str(folder)!r}: no such folder (tried {_tried(folder)})")
    return _read_config(path, str(folder))


def _shown(path: Path) -> str:
    """``path`` relative to the checkout root when it lies inside it (as a command would name it), else absolute."""
    path = Path(path).resolve()
    try:
        return path.relative_to(package_checkout()).as_posix()
    except ValueError:
        return str(path)


def find_checkpoint(
    dataset: Any, dirs, *, card_name: str, baseline: str | os.PathLike, variant: str | None = None
) -> Path:
    """The training card of the checkpoint trained on ``dataset``, among a baseline folder's checkpoints.

    dataset: anything :meth:`DatasetIdentity.of` takes. dirs: folders searched in order (absolute,
    or relative to ``baseline``); in each, ``<dir>/<card_name>`` and ``<dir>/*/<card_name>`` are read
    (e.g. ``weights/modelnet40-lidar/card-small.json``); the checkpoint itself is the file a card's
    ``"weights"`` key names, beside it. baseline: the baseline folder (for paths and the train command);
    variant: named in the train command when not the default.

    A card is matched on the dataset's identity, then its integrity (:mod:`voxbench.definition`):

    1. the first card, in that order (sorted within a folder), whose ``dataset_id`` and ``content_hash``
       both equal the dataset's is returned silently;
    2. else, when the dataset is a canonical release (:mod:`voxbench.data.release`: a file of some of a dataset's
       splits, whose metadata's ``release_of`` names the content hash of the full dataset it was cut from), the first
       card with its ``dataset_id`` and ``definition_digest`` (both None counts as equal: the source's content hash
       pins the data) whose ``content_hash`` is that source's is returned silently: trained on exactly the data the
       release was cut from;
    3. else the first card with the dataset's ``dataset_id`` and ``definition_digest`` (the same dataset, regenerated
       elsewhere: another content hash) is compared by fingerprint (the card's ``fingerprint``, of the data it was
       trained on, against the dataset's; :func:`voxbench.data.fingerprint.compare_fingerprints`, its default
       tolerance; for a release only the splits both fingerprints hold, the card's ``train`` split being one the
       release lacks): within tolerance it is returned with a :class:`RegeneratedDataWarning` showing the
       comparison; outside it, with a fingerprint missing on either side, or with no split in common,
       :class:`CheckpointMismatch` is raised with it;
    4. else (another definition, or a card made before cards recorded one: exact content hash only)
       :class:`CheckpointMismatch` when some card names the dataset's id (the message names both hashes),
       :class:`CheckpointNotFound` when none does.

    Both errors name the command that makes the missing checkpoint,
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
    same_id, same_source, same_definition = [], [], []
    source = identity.source_content_hash  # a release: the full dataset it was cut from
    for path in cards:
        card = _read_card(path)
        if card.get("dataset_id") == identity.dataset_id:
            if card.get("content_hash") == identity.content_hash:
                return path
            same_id.append((path, str(card.get("content_hash"))))
            digest = card.get("definition_digest")
            if source is not None and card.get("content_hash") == source and digest == identity.definition_digest:
                same_source.append(path)
            if digest is not None and digest == identity.definition_digest:
                same_definition.append((path, card))
    if same_source:
        return same_source[0]
    out = folders[0] / identity.name
    command = f"voxbench train {_shown(base)} --data {identity.dataset_id} --out {_shown(out)}"
    if variant is not None:
        command += f" --variant {variant}"
    if same_definition:
        return _regenerated_checkpoint(identity, *same_definition[0], command)
    searched = ", ".join(f"{_shown(f)}/[*/]{card_name}" for f in folders)
    if same_id:
        names = "; ".join(f"{_shown(p)} has content hash {h[:16]}" for p, h in same_id)
        raise CheckpointMismatch(
            f"{_shown(base)}: no checkpoint trained on {identity.dataset_id} with content hash {identity.content_hash[:16]}: "
            f"{names} (trained on another version of the data). Retrain it: {command}",
            train_command=command,
            cards=tuple(p for p, _ in same_id),
        )
    found = sorted({str(_read_card(p).get("dataset_id")) for p in cards})
    raise CheckpointNotFound(
        f"{_shown(base)}: no checkpoint trained on {identity.dataset_id} (searched {searched}; "
        f"cards found for: {', '.join(found) or 'none'}). Train it: {command}",
        train_command=command,
    )


class RegeneratedDataWarning(UserWarning):
    """A checkpoint was loaded for a dataset of its definition but another content hash (regenerated elsewhere),
    whose fingerprint agrees with the one of the data it was trained on; the message shows the comparison."""


MAX_CARD_BYTES = 16 << 20  # a card is a few kB


def _read_card(path: Path) -> dict:
    try:
        card = json.loads(read_bytes(path, "checkpoint card", max_bytes=MAX_CARD_BYTES))
    except (OSError, ValueError) as e:  # ValueError: bad JSON, a FIFO (reading it would block), a file too big
        raise EstimatorLoadError(f"checkpoint card {_shown(path)}: cannot read it as JSON: {e}") from e
    if not isinstance(card, dict):
        raise EstimatorLoadError(f"checkpoint card {_shown(path)}: expected a JSON object, got {type(card).__name__}")
    return card


def _regenerated_checkpoint(identity: DatasetIdentity, path: Path, card: dict, command: str) -> Path:
    """Step 3 of :func:`find_checkpoint`: the card of the dataset's definition, if the fingerprints agree (for a
    release, on the splits both fingerprints hold)."""
    from voxbench.data.fingerprint import compare_fingerprints

    release = identity.source_content_hash is not None
    what = (
        f"{_shown(path)} was trained on {identity.dataset_id} with definition {identity.definition_digest[:16]} "
        f"and content hash {str(card.get('content_hash'))[:16]}; this dataset has the same definition and content "
        + (
            f"hash {identity.content_hash[:16]} (a release cut from content hash {identity.source_content_hash[:16]})"
            if release
            else f"hash {identity.content_hash[:16]} (regenerated elsewhere)"
        )
    )
    missing = [
        side
        for side, fp in (("the card", card.get("fingerprint")), ("the dataset", identity.fingerprint))
        if not isinstance(fp, dict)
    ]
    if missing:
        raise CheckpointMismatch(
            f"{what}, but {' and '.join(missing)} record{'s' if len(missing) == 1 else ''} no fingerprint to compare "
            f"the data with. Retrain it: {command}",
            train_command=command,
            cards=(path,),
        )
    splits = None
    if release:  # a release holds some of the splits (test, val): the card's others (train) are not a difference
        splits = sorted(set(_fingerprint_splits(card["fingerprint"])) & set(_fingerprint_splits(identity.fingerprint)))
        if not splits:
            raise CheckpointMismatch(
                f"{what}, but the card's fingerprint ({', '.join(_fingerprint_splits(card['fingerprint'])) or 'no split'}) "
                f"and the release's ({', '.join(_fingerprint_splits(identity.fingerprint)) or 'no split'}) have no split "
                f"in common to compare the data with. Retrain it: {command}",
                train_command=command,
                cards=(path,),
            )
    report = compare_fingerprints(
        card["fingerprint"], identity.fingerprint, labels=("trained on", "this dataset"), splits=splits
    )
    if not report.ok:
        raise CheckpointMismatch(
            f"{what}, but its data differ beyond tolerance:\n{report.format()}\nRetrain it: {command}",
            train_command=command,
            cards=(path,),
        )
    # one line in a run's output; the quantities closest to their tolerance with VOXBENCH_DEBUG=1
    details = (
        "\n" + "\n".join(report.format(limit=5).splitlines()[1:])
        if os.environ.get("VOXBENCH_DEBUG", "").strip().lower() in ("1", "true", "yes", "on")
        else " (VOXBENCH_DEBUG=1 shows the closest quantities)"
    )
    warnings.warn(f"{what}; loaded, {report.summary()}{details}", RegeneratedDataWarning, stacklevel=3)
    return path


def _fingerprint_splits(fingerprint: dict) -> list[str]:
    splits = fingerprint.get("splits")
    return sorted(splits) if isinstance(splits, dict) else []


def _folder_candidates(path: Path) -> list[Path]:
    """Where a relative baseline folder is looked for: the working folder, the checkout the package was imported
    from, then the baselines an installed wheel carries (``voxbench/_shipped/``)."""
    return [path] if path.is_absolute() else [path, package_checkout() / path, shipped_root() / path]


def _tried(path: Path) -> str:
    return ", ".join(str(c) for c in _folder_candidates(Path(path)))


def _find_folder(path: Path) -> Path | None:
    for c in _folder_candidates(path):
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


_IMPORTED_FOLDERS: dict[str, Path] = {}  # module name -> the folder it was imported from


def plugin_folders() -> list[Path]:
    """The folders whose ``estimator.py`` this process has imported (:func:`load`, :func:`baseline_module`), in order."""
    return [f for name, f in _IMPORTED_FOLDERS.items() if name in sys.modules]


def import_plugin_folders(folders) -> None:
    """Import each folder's ``estimator.py`` under the name :func:`load` gives it, so that objects of its classes
    unpickle in this process (a worker of :mod:`voxbench.pool`)."""
    for folder in folders:
        _import_folder(Path(folder), str(folder))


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
    _IMPORTED_FOLDERS[name] = folder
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
        raise EstimatorLoadError(f"estimator spec {spec!r}: no such folder (tried {_tried(folder)})")
    return _import_folder(path, spec)


def _load_folder(path: Path, spec: str, config: dict, identity: DatasetIdentity | None = None) -> Estimator:
    folder = _find_folder(path)
    if folder is None:
        raise EstimatorLoadError(f"estimator spec {spec!r}: no such folder (tried {_tried(path)})")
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
            raise EstimatorLoadError(
                f"estimator spec {spec!r}: exposes ESTIMATOR, which takes no settings (got {sorted(config)})"
            )
        est = module.ESTIMATOR
    else:
        raise EstimatorLoadError(
            f"estimator spec {spec!r}: {folder / ESTIMATOR_FILE} defines neither make_estimator nor ESTIMATOR"
        )
    return _as_estimator(est, spec)


def _resolve_object(obj: Any, spec: str, config: dict, identity: DatasetIdentity | None = None) -> Estimator:
    """An Estimator from an instance, a class or a factory."""
    if _is_estimator(obj):
        if config:
            raise EstimatorLoadError(
                f"estimator spec {spec!r}: is an instance, it takes no settings (got {sorted(config)})"
            )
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
    raise EstimatorLoadError(
        f"estimator spec {spec!r}: {obj!r} is neither an estimator (name + predict) nor a class or factory"
    )


def _import_module(module_name: str):
    """``importlib.import_module``, and a module of the working folder found as ``python -m`` finds it: the console
    scripts (``voxbench evaluate --estimator mymodule:MyEstimator``) do not have the working folder on ``sys.path``."""
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        top, here = module_name.partition(".")[0], Path.cwd()
        if e.name != top or not ((here / f"{top}.py").is_file() or (here / top).is_dir()) or str(here) in sys.path:
            raise
    sys.path.insert(0, str(here))  # kept: the module's own imports (and unpickling in workers) need it too
    return importlib.import_module(module_name)


def _load_attr(spec: str, config: dict, identity: DatasetIdentity | None = None) -> Estimator:
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise EstimatorLoadError(f"estimator spec {spec!r}: expected 'module:attr'")
    try:
        module = _import_module(module_name)
    except (Exception, SystemExit) as e:  # a plug-in's sys.exit() is a load error
        raise EstimatorLoadError(
            f"estimator spec {spec!r}: cannot import module {module_name!r}: {type(e).__name__}: {e}"
        ) from e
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
        raise EstimatorLoadError(
            f"estimator spec {spec!r}: produced {est!r}, which lacks a 'name' or a 'predict' method"
        )
    return est
