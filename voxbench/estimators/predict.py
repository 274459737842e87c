"""Prediction over many tasks: a whole split or batch, in calls of at most ``batch_size`` tasks (whole frames for
``context = "scan"`` estimators), one :class:`~voxbench.data.batch.Prediction` back in the tasks' order."""

from __future__ import annotations

import numpy as np

from voxbench.estimators.protocol import DEFAULT_BATCH_SIZE, Estimator, Prediction, TaskBatch, estimator_context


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
            chunks.append(np.sort(order[starts[begin] : starts[i]]))
            begin, total = i, 0
        total += size
    if len(sizes):
        chunks.append(np.sort(order[starts[begin] :]))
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


def predict_split(
    est: Estimator, split, *, index=None, batch_size: int = DEFAULT_BATCH_SIZE, progress: bool = False
) -> Prediction:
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
        raise TypeError(
            f"estimator {getattr(est, 'name', est)!r}: predict returned {type(pred).__name__}, not a Prediction"
        )
    return pred.check_length(len(batch), who=f"estimator {getattr(est, 'name', est)!r}")
