"""``voxbench train``: a baseline trained on a dataset (:func:`train`), the dataset a card names
(:func:`dataset_info`, with its fingerprint) and the card written as JSON (:func:`write_card`).
"""

from __future__ import annotations

import inspect
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from voxbench.data.locks import STAGING_PREFIX, folder_lock, write_text_atomically
from voxbench.training.inputs import Subset


def dataset_info(split) -> dict:
    """What a checkpoint card records of the dataset a split belongs to, where the split knows it (else {}):
    ``dataset_id`` and ``content_hash`` (its integrity), and, for a dataset that records its definition,
    ``definition_digest`` and ``fingerprint`` (its identity, and the statistics a regenerated copy is compared
    with: :func:`voxbench.estimators.find_checkpoint`)."""
    for holder in (split, getattr(split, "dataset", None)):
        if holder is None:
            continue
        meta = getattr(holder, "metadata", None)
        if isinstance(meta, dict) and ("dataset_id" in meta or "content_hash" in meta):
            info = {
                "dataset_id": meta.get("dataset_id"),
                "content_hash": getattr(holder, "content_hash", None) or meta.get("content_hash"),
            }
            if meta.get("definition_digest") is not None:
                info["definition_digest"] = meta["definition_digest"]
                info["fingerprint"] = _fingerprint_of(holder, meta)
            return info
    return {}


def _fingerprint_of(holder, meta: dict) -> dict | None:
    """The dataset's stored fingerprint; computed from its file when it has none (a dataset written by hand)."""
    if isinstance(meta.get("fingerprint"), dict):
        return meta["fingerprint"]
    from voxbench.data import VoxelDataset
    from voxbench.data.fingerprint import compute_fingerprint

    return compute_fingerprint(holder) if isinstance(holder, VoxelDataset) else None


def write_card(card: dict, path: Path) -> Path:
    """Write a training card as indented JSON (numpy scalars converted); returns the path."""

    def default(o):
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, (Path, tuple)):
            return str(o) if isinstance(o, Path) else list(o)
        raise TypeError(f"write_card: {type(o).__name__} is not JSON serialisable")

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text_atomically(path, json.dumps(card, indent=2, default=default) + "\n")


def train(
    estimator_dir,
    data_path,
    *,
    seed: int = 0,
    epochs: int | None = None,
    out=None,
    progress: bool = True,
    config: dict | None = None,
    max_train_tasks: int | None = None,
    **fit_options: Any,
) -> dict:
    """``voxbench train ESTIMATOR_DIR --data FILE``: fit a baseline on a dataset and save what it learned.

    estimator_dir: a baseline folder or any spec :func:`voxbench.estimators.load` takes.
    data_path: dataset file or id (:func:`voxbench.data.open_dataset`); its ``train`` split
    is fitted and its ``val`` split, when present, validates. epochs: None = the baseline's
    configured maximum. out: folder for the checkpoint and card (default: the estimator's
    own folder). config: settings for the loader (e.g. ``{"variant": "paper"}``, see
    :func:`voxbench.estimators.load`). max_train_tasks: fit on the first that many tasks of the
    ``train`` split only (None: all; recorded in the card). fit_options go to the estimator's ``fit``.
    Returns the training card (dataset id and content hash, the dataset's ``definition_digest`` and
    ``fingerprint`` when it records them, seed, epochs, wall time, validation error, and the paths written
    under ``"files"``).
    """
    from voxbench.data import open_dataset
    from voxbench.estimators import load

    est = load(estimator_dir, **(config or {}))
    if not callable(getattr(est, "fit", None)):
        raise ValueError(
            f"train: estimator {est.name!r} from {str(estimator_dir)!r} has no fit method; nothing to train"
        )
    ds = open_dataset(data_path)
    if "train" not in ds.splits:
        raise ValueError(f"train: dataset {str(data_path)!r} has no 'train' split (splits: {list(ds.splits)})")
    val = ds["val"] if "val" in ds.splits else None
    train_split = ds["train"]
    if max_train_tasks is not None:
        if not 1 <= max_train_tasks <= len(train_split):
            raise ValueError(
                f"train: max_train_tasks must be in 1..{len(train_split)} (the train split of "
                f"{str(data_path)!r}), got {max_train_tasks}"
            )
        train_split = Subset(train_split, np.arange(max_train_tasks))
    folder = Path(out) if out is not None else Path(inspect.getfile(type(est))).resolve().parent
    with folder_lock(folder, "the checkpoint folder"):  # a second train into it stops at once, naming this one
        card = est.fit(train_split, seed=seed, epochs=epochs, val=val, progress=progress, **fit_options) or {}
        card = dict(card, max_train_tasks=max_train_tasks)
        card.update(dataset_info(ds), data=str(data_path))  # id, content hash; definition digest and fingerprint
        save = getattr(est, "save", None)
        if callable(save):
            card["files"] = [str(p) for p in save_whole(save, folder, card)]
    return card


def save_whole(save, folder: Path, card: dict) -> list[Path]:
    """``save(staging, card=card)`` into a staging folder two levels inside ``folder`` (where no checkpoint search
    looks), then each file renamed into ``folder``: the old cards (``*.json``) removed first, the new ones
    renamed last. A kill at any point leaves the old checkpoint, none, or the new one; never a card beside
    weights it does not describe. Returns the final paths."""
    for old in folder.glob(STAGING_PREFIX + "*"):  # a killed run's (the folder's lock is held)
        shutil.rmtree(old, ignore_errors=True)
    staging = folder / f"{STAGING_PREFIX}{os.getpid()}" / "files"
    staging.mkdir(parents=True)
    try:
        written = [Path(p).resolve().relative_to(staging.resolve()) for p in save(staging, card=card)]
        cards = [p for p in written if p.suffix == ".json"]
        for rel in cards:
            (folder / rel).unlink(missing_ok=True)
        for rel in [p for p in written if p not in cards] + cards:
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / rel, folder / rel)
        return [folder / rel for rel in written]
    finally:
        shutil.rmtree(staging.parent, ignore_errors=True)
