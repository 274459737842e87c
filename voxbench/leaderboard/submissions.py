"""Submissions: ``voxbench evaluate`` writes predictions and a record; the leaderboard re-scores them, never
trusting reported figures, and lists every submission it cannot score with its reason."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import numpy as np
import pandas as pd

import voxbench
from voxbench.data import open_dataset, parse_dataset_id
from voxbench.estimators import Prediction, load, predict_split_checked, value_problem
from voxbench.leaderboard.scoring import _score_predictions
from voxbench.leaderboard.suite import LEADERBOARD_DIR, _shown, checkout_root


class SubmissionError(ValueError):
    """A submission that cannot be scored; the message says why."""


def _parameter_count(est) -> int | None:
    for obj in (
        est,
        getattr(est, "model", None),
        getattr(est, "pointnet", None),
        getattr(getattr(est, "pointnet", None), "model", None),
    ):
        if obj is not None and hasattr(obj, "parameters") and callable(obj.parameters):
            try:
                return int(sum(p.numel() for p in obj.parameters()))
            except TypeError:
                continue
    return None


def evaluate_submission(
    spec: str, data: str | Path, *, split: str = "test", out: str | Path | None = None, allow_untrained: bool = False
) -> dict:
    """Predict ``split`` of a dataset with an estimator and write a submission folder.

    The estimator is loaded for the dataset (``load(spec, dataset=ds)``): a baseline folder picks
    the checkpoint whose card names the dataset's id and content hash, and an estimator left
    untrained is refused (:class:`~voxbench.estimators.CheckpointNotFound` naming the ``voxbench
    train`` command, or :class:`~voxbench.estimators.UntrainedEstimator`) unless ``allow_untrained``.
    Writes ``predictions.npz`` (translation (B, 3) and/or bias_score (B,)) and ``record.json``
    (voxbench version, dataset id and content hash, estimator spec, the checkpoint card used,
    whether the weights were untrained, parameter count, the command, and the metrics as computed
    now) into ``out`` (default ``<checkout>/leaderboard/submissions/<name>-<dataset name>``). Returns the record.
    """
    with open_dataset(data) as ds:
        if split not in ds.splits:
            raise ValueError(f"{ds.path}: no split {split!r}; splits: {ds.splits}")
        if len(ds[split]) == 0:
            raise ValueError(f"split {split} of dataset {ds.metadata['dataset_id']} has no tasks ({ds.path})")
        est = load(spec, dataset=ds, allow_untrained=allow_untrained)
        name = getattr(est, "name", None) or Path(str(spec)).name
        pred = predict_split_checked(
            est, ds[split], progress=True, where=f"split {split} of dataset {ds.metadata['dataset_id']}"
        )
        metrics = _score_predictions(pred, ds[split])
        dataset_id, content_hash = ds.metadata["dataset_id"], ds.content_hash
        dataset_name = parse_dataset_id(dataset_id)[0]
    folder = (
        Path(out) if out is not None else checkout_root() / LEADERBOARD_DIR / "submissions" / f"{name}-{dataset_name}"
    )
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in (("translation", pred.translation), ("bias_score", pred.bias_score)) if v is not None}
    np.savez_compressed(folder / "predictions.npz", **arrays)
    record = {
        "name": name,
        "estimator": str(spec),
        "voxbench_version": voxbench.__version__,
        "dataset_id": dataset_id,
        "dataset": dataset_name,
        "content_hash": content_hash,
        "split": split,
        "seed": getattr(est, "seed", None),
        "parameters": _parameter_count(est),
        "checkpoint": _checkpoint_of(est),
        "untrained": getattr(est, "trained", True) is False,
        "command": " ".join(shlex.quote(a) for a in ["voxbench", *sys.argv[1:]])
        if sys.argv and "voxbench" in sys.argv[0]
        else None,
        "metrics": metrics,
    }
    (folder / "record.json").write_text(json.dumps(record, indent=2, default=float) + "\n")
    print(f"wrote {folder}")
    return record


def _checkpoint_of(est) -> str | None:
    """The card of the checkpoint an estimator (or the network it wraps) was loaded from, if any."""
    for obj in (est, getattr(est, "pointnet", None)):
        path = getattr(obj, "checkpoint", None)
        if path is not None:
            return _shown(path)
    return None


#: What a submission's predictions.npz may hold: array name -> shape after the row axis.
SUBMISSION_ARRAYS = {"translation": (3,), "bias_score": ()}

RECORD_KEYS = ("name", "dataset_id", "content_hash", "split")


def parse_submission_record(text: str, where: str) -> dict:
    """A submission's ``record.json`` text -> its record (a dict); :class:`SubmissionError` naming ``where`` if not.

    The record must be a JSON object whose ``name``, ``dataset_id`` (``voxbench/<name>-v<N>``),
    ``content_hash`` and ``split`` are strings (the split is checked against the dataset when rescored).
    """
    try:
        record = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise SubmissionError(f"{where}: record.json is not valid JSON ({exc})") from None
    if not isinstance(record, dict):
        raise SubmissionError(f"{where}: record.json holds a JSON {type(record).__name__}, expected an object")
    for key in RECORD_KEYS:
        if key not in record:
            raise SubmissionError(f"{where}: record.json has no {key!r}")
        if not isinstance(record[key], str):
            raise SubmissionError(f"{where}: record.json {key!r} must be a string, got {record[key]!r:.80}")
    try:
        parse_dataset_id(record["dataset_id"])
    except ValueError:
        raise SubmissionError(
            f"{where}: record.json dataset_id {record['dataset_id']!r:.80} is not voxbench/<name>-v<N>"
        ) from None
    return record


def read_submission_arrays(path: Path, n_rows: int, where: str) -> dict[str, np.ndarray]:
    """The arrays of a submission's ``predictions.npz``, checked before anything is decompressed.

    Each member's ``.npy`` header (``numpy.lib.format``) is read from the zip first: only
    ``translation`` ((n_rows, 3)) and ``bias_score`` ((n_rows,)) of a real numeric dtype are
    accepted, so a small file that would decompress to a huge array is refused by its header.
    Then the arrays are loaded (no pickles) and their values checked
    (:func:`voxbench.estimators.value_problem`). Returns {name: float64 array}; raises
    :class:`SubmissionError` naming ``where`` and the member.
    """
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            members = zf.infolist()
            names = [m.filename for m in members]
            extra = sorted(n for n in names if n.removesuffix(".npy") not in SUBMISSION_ARRAYS)
            if extra:
                raise SubmissionError(
                    f"{where}: predictions.npz holds {extra}, only {list(SUBMISSION_ARRAYS)} are scored"
                )
            if not names:
                raise SubmissionError(f"{where}: predictions.npz holds neither translation nor bias_score")
            for member in members:
                key = member.filename.removesuffix(".npy")
                with zf.open(member) as fh:
                    version = np.lib.format.read_magic(fh)
                    read_header = (
                        np.lib.format.read_array_header_1_0
                        if version == (1, 0)
                        else np.lib.format.read_array_header_2_0
                    )
                    shape, _, dtype = read_header(fh)
                want = (n_rows, *SUBMISSION_ARRAYS[key])
                if tuple(shape) != want:
                    rows = f"{shape[0]} rows" if len(shape) else "a 0-d array"
                    raise SubmissionError(
                        f"{where}: {key} has shape {tuple(shape)} ({rows}), expected {want}: "
                        f"the split has {n_rows} tasks"
                    )
                if dtype.hasobject or dtype.kind not in "fiu":
                    raise SubmissionError(f"{where}: {key} has dtype {dtype}, expected real numbers")
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: np.asarray(npz[k], dtype=np.float64) for k in npz.files}
    except SubmissionError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise SubmissionError(f"{where}: predictions.npz unreadable ({type(exc).__name__}: {exc})") from None
    for key, value in arrays.items():
        problem = value_problem(key, value)
        if problem:
            raise SubmissionError(f"{where}: {key} {problem}")
    return arrays


def rescore_submission(folder: Path, datasets: dict[str, Path]) -> dict:
    """Re-score one submission from its predictions; raises :class:`SubmissionError` saying why not."""
    record_path = folder / "record.json"
    if not record_path.is_file():
        raise SubmissionError(f"{folder.name}: no record.json")
    try:
        text = record_path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SubmissionError(f"{folder.name}: record.json unreadable ({exc})") from None
    record = parse_submission_record(text, folder.name)
    name = parse_dataset_id(record["dataset_id"])[0]
    if name not in datasets:
        raise SubmissionError(
            f"{folder.name}: dataset {record['dataset_id']} is not in this leaderboard run ({sorted(datasets)})"
        )
    with open_dataset(datasets[name]) as ds:
        if ds.content_hash != record["content_hash"]:
            raise SubmissionError(
                f"{folder.name}: made on content hash {record['content_hash'][:12]}, "
                f"but {record['dataset_id']} here is {ds.content_hash[:12]}"
            )
        if record["split"] not in ds.splits:
            raise SubmissionError(
                f"{folder.name}: {record['dataset_id']} has no split {record['split']!r} ({list(ds.splits)})"
            )
        split = ds[record["split"]]
        arrays = read_submission_arrays(folder / "predictions.npz", len(split), folder.name)
        try:
            pred = Prediction(translation=arrays.get("translation"), bias_score=arrays.get("bias_score"))
        except (ValueError, TypeError) as exc:
            raise SubmissionError(f"{folder.name}: {exc}") from None
        metrics = _score_predictions(pred, split)
    return {**record, "dataset": name, "metrics": metrics, "reported": record.get("metrics")}


def rescore_submissions(root: Path, datasets: dict[str, Path]) -> tuple[list[dict], list[str]]:
    """Every submission folder under ``root``: (accepted records with recomputed metrics, rejection reasons).

    A submission that cannot be scored, for whatever reason, is rejected with its reason (the
    folder's name first); the others are scored: one bad submission never stops the run.
    """
    accepted, rejected = [], []
    if not root.is_dir():
        return accepted, rejected
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            accepted.append(rescore_submission(folder, datasets))
        except SubmissionError as exc:
            rejected.append(str(exc))
        except Exception as exc:  # noqa: BLE001 - e.g. a dataset that fails to open: reject, keep going
            rejected.append(f"{folder.name}: {type(exc).__name__}: {exc}")
    return accepted, rejected


def rejected_frame(rejected: list[str]) -> pd.DataFrame:
    """The rejected submissions as rows (``submission``: the folder, ``reason``): ``rejected_submissions.csv``."""
    rows = [dict(zip(("submission", "reason"), (r.split(": ", 1) + [""])[:2])) for r in rejected]
    return pd.DataFrame(rows, columns=["submission", "reason"])
