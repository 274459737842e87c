"""Submissions: ``voxbench evaluate`` writes predictions and a record; the leaderboard re-scores them, never
trusting reported figures, and lists every submission it cannot score with its reason."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import numpy as np
import pandas as pd

import voxbench
from voxbench.data import open_dataset, parse_dataset_id
from voxbench.data.files import NotARegularFile, read_bytes, regular_file
from voxbench.estimators import Prediction, estimator_context, load, predict_split_checked, value_problem
from voxbench import evaluation as ev
from voxbench.leaderboard.scoring import _score_predictions
from voxbench.leaderboard.rejections import SubmissionError, _Rejection
from voxbench.leaderboard.suite import TRACKS, _shown


#: A submission's name: letters, digits, ``.``, ``_``, ``+``, ``-``, starting with a letter or digit.
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
_MAX_NAME_CHARS = 64

#: The largest ``record.json`` read (a record is a few kB).
_MAX_RECORD_BYTES = 1 << 20

#: The only split a submission is ranked on.
_RANKED_SPLIT = "test"


def _name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a submission (outside :data:`_NAME_RE` or over :data:`_MAX_NAME_CHARS`), or None."""
    if len(name) > _MAX_NAME_CHARS:
        return f"{name!r:.80} has {len(name)} characters, at most {_MAX_NAME_CHARS} are allowed"
    if not _NAME_RE.fullmatch(name):
        return f"{name!r:.80} is not letters, digits, '.', '_', '+' and '-' starting with a letter or digit"
    return None


def _submission_slug(name: str) -> str:
    """``name`` as a safe submission name (:func:`_name_problem`): other characters as ``-``, at most
    :data:`_MAX_NAME_CHARS`; ``submission`` when nothing is left."""
    slug = re.sub(r"[^A-Za-z0-9._+-]+", "-", name).lstrip("._+-")[:_MAX_NAME_CHARS].rstrip("._+-")
    return slug or "submission"


def _quick(dataset_name: str) -> bool:
    """Whether a dataset is one of ``voxbench leaderboard --quick``'s (a ``-mini`` recipe's)."""
    return dataset_name.endswith("-mini")


def _submissions_folder(dataset_name: str, root: str | Path | None = None) -> Path:
    """Where the leaderboard of a dataset reads its submissions: ``<checkout>/leaderboard/quick/submissions/`` for a
    ``-mini`` dataset (``voxbench leaderboard --quick``), else ``<checkout>/leaderboard/submissions/``."""
    from voxbench.leaderboard.suite import default_out

    return default_out(_quick(dataset_name), root) / "submissions"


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
    spec: str,
    data: str | Path,
    *,
    split: str = "test",
    out: str | Path | None = None,
    allow_untrained: bool = False,
    overwrite: bool = False,
    scan_table: bool = False,
    scan_frames: int | None = None,
    workers: int = 1,
    tuning_dir: str | Path | None = None,
) -> dict:
    """Predict ``split`` of a dataset with an estimator and write a submission folder.

    The estimator is loaded for the dataset (``load(spec, dataset=ds)``): a baseline folder picks
    the checkpoint whose card names the dataset's id and content hash, and an estimator left
    untrained is refused (:class:`~voxbench.estimators.CheckpointNotFound` naming the ``voxbench
    train`` command, or :class:`~voxbench.estimators.UntrainedEstimator`) unless ``allow_untrained``.
    Writes ``predictions.npz`` (translation (B, 3) and/or bias_score (B,)) and ``record.json``
    (voxbench version, dataset id and content hash, estimator spec, the checkpoint card used,
    whether the weights were untrained, parameter count, the command, and the metrics as computed
    now) into ``out``. The default is ``<name>-<dataset name>`` in :func:`_submissions_folder` (where the
    leaderboard of that dataset reads it), ``name`` the estimator's as :func:`_submission_slug` makes it safe,
    for the test split only; a default folder that resolves outside that folder (a link) is refused. A folder that
    already holds a submission (``record.json`` or ``predictions.npz``) is refused with ``FileExistsError`` before
    anything is predicted, unless ``overwrite``.

    scan_table: also run the estimator in Table II on the test scan pairs of the (scene) dataset, at most
    ``scan_frames`` of them, over ``workers`` processes (:func:`voxbench.leaderboard.scan_submissions.evaluate_scan_table`:
    its rows and poses in the folder, the record's ``scan_table``), with the settings chosen on val in ``tuning_dir``
    (default: the leaderboard's ``tuning/`` under the current folder). The record is written last: a folder with one
    is complete. Returns the record.
    """
    if scan_table and split != _RANKED_SPLIT:
        raise ValueError(f"split {split!r}: --scan-table runs on the test scan pairs; drop --split or --scan-table")
    if out is None and split != _RANKED_SPLIT:
        raise ValueError(
            f"split {split!r}: the leaderboard ranks {_RANKED_SPLIT}-split submissions only; "
            "give --out to write this one elsewhere"
        )
    with open_dataset(data) as ds:
        if split not in ds.splits:
            raise ValueError(f"{ds.path}: no split {split!r}; splits: {ds.splits}")
        if len(ds[split]) == 0:
            raise ValueError(f"split {split} of dataset {ds.metadata['dataset_id']} has no tasks ({ds.path})")
        est = load(spec, dataset=ds, allow_untrained=allow_untrained)
        name = _submission_slug(str(getattr(est, "name", None) or Path(str(spec)).name))
        dataset_name = parse_dataset_id(ds.metadata["dataset_id"])[0]
        folder = Path(out) if out is not None else _default_folder(f"{name}-{dataset_name}", dataset_name)
        existing = [f for f in ("record.json", "predictions.npz") if (folder / f).exists()]
        if existing and not overwrite:
            raise FileExistsError(f"{folder}: a submission is there ({', '.join(existing)}); --overwrite replaces it")
        pred = predict_split_checked(
            est, ds[split], progress=True, where=f"split {split} of dataset {ds.metadata['dataset_id']}"
        )
        metrics = _score_predictions(pred, ds[split])
        dataset_id, content_hash = ds.metadata["dataset_id"], ds.content_hash
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "record.json").unlink(missing_ok=True)  # written last: until then the folder is no submission
        arrays = {
            k: v for k, v in (("translation", pred.translation), ("bias_score", pred.bias_score)) if v is not None
        }
        np.savez_compressed(folder / "predictions.npz", **arrays)
        scan_entry = None
        if scan_table:
            from voxbench.leaderboard.scan_submissions import evaluate_scan_table
            from voxbench.leaderboard.suite import default_out

            tuning = Path(tuning_dir) if tuning_dir is not None else default_out(_quick(dataset_name)) / "tuning"
            scan_entry = evaluate_scan_table(
                est, str(spec), ds, folder, max_frames=scan_frames, workers=workers, tuning_dir=tuning
            )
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
        "context": estimator_context(est),
        "command": " ".join(shlex.quote(a) for a in ["voxbench", *sys.argv[1:]])
        if sys.argv and "voxbench" in sys.argv[0]
        else None,
        "metrics": metrics,
        **({"scan_table": scan_entry} if scan_entry is not None else {}),
    }
    (folder / "record.json").write_text(json.dumps(record, indent=2, default=float) + "\n")
    reader = f", read by voxbench leaderboard{' --quick' if _quick(dataset_name) else ''}" if out is None else ""
    print(f"wrote {folder}{reader}")
    return record


def _default_folder(folder_name: str, dataset_name: str) -> Path:
    """``folder_name`` in :func:`_submissions_folder`; ``ValueError`` when it resolves outside that folder (a link)."""
    root = _submissions_folder(dataset_name)
    folder = root / folder_name
    if not folder.resolve().is_relative_to(root.resolve()):
        raise ValueError(f"{folder}: resolves to {folder.resolve()}, outside {root}; give --out or remove the link")
    return folder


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

    The record must be a JSON object whose ``name`` (a safe name: :func:`_name_problem`), ``dataset_id``
    (``voxbench/<name>-v<N>``), ``content_hash`` and ``split`` are strings (the split is checked against
    the dataset when rescored), and whose ``parameters``, if there, is a non-negative integer or null.
    """
    try:
        record = json.loads(text)
    except (ValueError, RecursionError) as exc:  # ValueError: also an integer of more than 4300 digits
        raise SubmissionError(f"{where}: record.json is not valid JSON ({exc})") from None
    if not isinstance(record, dict):
        raise SubmissionError(f"{where}: record.json holds a JSON {type(record).__name__}, expected an object")
    for key in RECORD_KEYS:
        if key not in record:
            raise SubmissionError(f"{where}: record.json has no {key!r}")
        if not isinstance(record[key], str):
            raise SubmissionError(f"{where}: record.json {key!r} must be a string, got {record[key]!r:.80}")
    problem = _name_problem(record["name"])
    if problem:
        raise SubmissionError(f"{where}: record.json 'name' {problem}")
    try:
        parse_dataset_id(record["dataset_id"])
    except ValueError:
        raise SubmissionError(
            f"{where}: record.json dataset_id {record['dataset_id']!r:.80} is not voxbench/<name>-v<N>"
        ) from None
    count = record.get("parameters")
    if count is not None and (type(count) is not int or count < 0):
        raise SubmissionError(
            f"{where}: record.json 'parameters' must be a non-negative integer or null, got {count!r:.80}"
        )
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


def _record_text(folder: Path) -> str:
    """The text of ``folder``'s record.json: a regular file of at most :data:`_MAX_RECORD_BYTES`, UTF-8."""
    try:
        return read_bytes(folder / "record.json", "record.json", max_bytes=_MAX_RECORD_BYTES).decode()
    except FileNotFoundError:
        raise SubmissionError(f"{folder.name}: no record.json") from None
    except (OSError, ValueError) as exc:  # NotARegularFile, over the size, not UTF-8
        raise SubmissionError(f"{folder.name}: record.json unreadable ({exc})") from None


def rescore_submission(folder: Path, datasets: dict[str, Path]) -> dict:
    """Re-score one submission from its predictions; raises :class:`SubmissionError` saying why not.

    Only regular files are read (a FIFO, a device or a link to one is refused by name); the record's
    dataset id and content hash must be those of the dataset here, its split :data:`_RANKED_SPLIT`.
    """
    record = parse_submission_record(_record_text(folder), folder.name)
    name = parse_dataset_id(record["dataset_id"])[0]
    if name not in datasets:
        raise SubmissionError(
            f"{folder.name}: dataset {record['dataset_id']} is not in this leaderboard run ({sorted(datasets)})"
        )
    with open_dataset(datasets[name]) as ds:
        if ds.metadata["dataset_id"] != record["dataset_id"]:
            raise SubmissionError(
                f"{folder.name}: made on {record['dataset_id']}, but this leaderboard scores {ds.metadata['dataset_id']}"
            )
        if ds.content_hash != record["content_hash"]:
            raise SubmissionError(
                f"{folder.name}: made on content hash {record['content_hash'][:12]}, "
                f"but {record['dataset_id']} here is {ds.content_hash[:12]}"
            )
        if record["split"] not in ds.splits:
            raise SubmissionError(
                f"{folder.name}: {record['dataset_id']} has no split {record['split']!r:.80} ({list(ds.splits)})"
            )
        if record.get("context", "voxel") not in TRACKS:
            raise SubmissionError(f"{folder.name}: context {record.get('context')!r:.40} is not one of {TRACKS}")
        if record["split"] != _RANKED_SPLIT:
            raise SubmissionError(
                f"{folder.name}: evaluated on split {record['split']!r}; the leaderboard ranks submissions on "
                f"the {_RANKED_SPLIT} split only (voxbench evaluate --split {_RANKED_SPLIT})"
            )
        split = ds[record["split"]]
        try:
            npz = regular_file(folder / "predictions.npz", "predictions.npz")
        except (FileNotFoundError, NotARegularFile) as exc:
            raise SubmissionError(f"{folder.name}: {exc}") from None
        arrays = read_submission_arrays(npz, len(split), folder.name)
        try:
            pred = Prediction(translation=arrays.get("translation"), bias_score=arrays.get("bias_score"))
        except (ValueError, TypeError) as exc:
            raise SubmissionError(f"{folder.name}: {exc}") from None
        metrics = _score_predictions(pred, split)
        detection, curve = None, None
        if pred.bias_score is not None and "auc" in metrics:  # a detector: its row and ROC beside the baselines'
            labels = split.arrays(["bias_label"])["bias_label"]
            detection = ev.Evaluator("detection").eval({"bias_score": pred.bias_score, "bias_label": labels})
            roc = ev.roc_table(pred.bias_score, labels)
            curve = (roc["fpr"].to_numpy(), roc["tpr"].to_numpy())
    return {
        **record,
        "dataset": name,
        "folder": folder.name,
        "metrics": metrics,
        "reported": record.get("metrics"),
        "detection": detection,
        "roc_curve": curve,
    }


def add_submission_detectors(results: list, submissions: list[dict]) -> None:
    """Each accepted submission with a ``bias_score`` as a detector of its dataset's results: a row
    ``submission: <name>`` of the Detection table and a curve of ``roc.png``, beside the baselines'."""
    by_name = {r.name: r for r in results}
    for record in submissions:
        res = by_name.get(record["dataset"])
        if res is None or record.get("detection") is None:
            continue
        row = f"submission: {record['name']}"
        res.detection[row] = record["detection"]
        res.contexts[row] = record.get("context", "voxel")
        res.curves[row] = record["roc_curve"]


def rescore_submissions(root: Path, datasets: dict[str, Path]) -> tuple[list[dict], list[_Rejection]]:
    """Every submission folder under ``root``, in name order: (accepted records with recomputed metrics,
    rejections (:class:`_Rejection`)).

    A submission that cannot be scored, for whatever reason, is rejected with its reason under its
    folder's real name, and so is one whose name a folder before it already took on the same dataset;
    the others are scored: one bad submission never stops the run.
    """
    accepted, rejected, taken = [], [], {}
    if not root.is_dir():
        return accepted, rejected
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            record = rescore_submission(folder, datasets)
        except SubmissionError as exc:
            rejected.append(_Rejection(folder.name, str(exc).removeprefix(f"{folder.name}: ")))
            continue
        except Exception as exc:  # noqa: BLE001 - e.g. a dataset that fails to open: reject, keep going
            rejected.append(_Rejection(folder.name, f"{type(exc).__name__}: {exc}"))
            continue
        key = (record["name"], record["dataset_id"])
        if key in taken:
            rejected.append(_Rejection(folder.name, f"{key[0]} on {key[1]} is already submission {taken[key]!r}"))
            continue
        taken[key] = folder.name
        accepted.append(record)
    return accepted, rejected


def rejected_frame(rejected: list[_Rejection]) -> pd.DataFrame:
    """The rejected submissions as rows (``submission``: the folder's real name, ``reason``): ``rejected_submissions.csv``."""
    rows = [{"submission": r.folder, "reason": r.reason} for r in rejected]
    return pd.DataFrame(rows, columns=["submission", "reason"])
