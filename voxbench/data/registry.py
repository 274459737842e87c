"""Where datasets live: ``$VOXBENCH_DATA_DIR`` (default ``~/.voxbench/datasets``), ids to paths, listing.

A dataset id ``voxbench/forest-mini-v0`` maps to ``<dataset_dir()>/voxbench/forest-mini-v0.h5``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from voxbench.data.files import regular_file
from voxbench.data.metadata import DATASET_ID_RE, validate_dataset_id

DATA_DIR_ENV = "VOXBENCH_DATA_DIR"
SUFFIX = ".h5"


def dataset_dir() -> Path:
    """The dataset root: ``$VOXBENCH_DATA_DIR`` if set and non-empty, else ``~/.voxbench/datasets``."""
    env = os.environ.get(DATA_DIR_ENV, "")
    return Path(env).expanduser() if env else Path.home() / ".voxbench" / "datasets"


def dataset_path(dataset_id: str) -> Path:
    """The file of a dataset id under :func:`dataset_dir` (it need not exist); ``ValueError`` on a bad id."""
    validate_dataset_id(dataset_id)
    return dataset_dir() / (dataset_id + SUFFIX)


def is_dataset_id(text) -> bool:
    """True when ``text`` is a string of the form ``voxbench/<name>-v<N>``."""
    return isinstance(text, str) and DATASET_ID_RE.match(text) is not None


def resolve(path_or_id, *, must_exist: bool = True) -> Path:
    """The file of a dataset given as a path or as a dataset id.

    An existing file is taken as it is; otherwise a string of the form ``voxbench/<name>-v<N>``
    maps to :func:`dataset_path`; anything else is a path. With ``must_exist`` a missing file
    raises ``FileNotFoundError`` naming what was asked and where it was looked for.
    """
    p = Path(path_or_id).expanduser()
    if p.is_file():
        return p
    if is_dataset_id(str(path_or_id)):
        p = dataset_path(str(path_or_id))
        if must_exist and not p.is_file():
            raise FileNotFoundError(
                f"dataset {path_or_id!r} not found: no file {p} (dataset dir from ${DATA_DIR_ENV} "
                f"or ~/.voxbench/datasets)"
            )
        return p
    if must_exist:
        if p.exists():  # a FIFO, a device or a folder: named as what it is (none is opened)
            regular_file(p, "dataset file")
        raise FileNotFoundError(f"dataset file {p} not found (and {str(path_or_id)!r} is not a dataset id)")
    return p


def list_datasets(root=None) -> list[dict]:
    """The finished datasets (``*.h5``) under ``root`` (default :func:`dataset_dir`), sorted by path.

    One JSON-serialisable dict per file: ``{"dataset_id", "path" (str), "counts" {split: n_tasks},
    "content_hash"}`` read from its metadata record only (no arrays); a file that cannot be read
    has ``dataset_id``, ``counts`` and ``content_hash`` None and an ``"error"`` key saying why.
    Unfinished ``.h5.tmp`` staging files are not listed.
    """
    import h5py

    root = Path(root).expanduser() if root is not None else dataset_dir()
    rows = []
    if not root.is_dir():
        return rows
    for p in sorted(root.rglob("*" + SUFFIX)):
        if not p.is_file():
            continue
        row = {"dataset_id": None, "path": str(p), "counts": None, "content_hash": None}
        try:
            with h5py.File(p, "r") as f:
                meta = json.loads(f.attrs["metadata"])
            row.update(
                dataset_id=meta.get("dataset_id"), counts=meta.get("counts"), content_hash=meta.get("content_hash")
            )
        except Exception as err:  # noqa: BLE001 - listing must survive any unreadable file
            row["error"] = f"{type(err).__name__}: {err}"
        rows.append(row)
    return rows
