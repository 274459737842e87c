"""``check_estimator``, the contract a plug-in must pass, as small ``check_*`` steps; and the same rules applied to a
whole split by :func:`predict_split_checked` (``voxbench evaluate``) and :func:`value_problem` (the leaderboard)."""

from __future__ import annotations

from typing import Any

import numpy as np

from voxbench.data.schema import CAUSE_FIELDS, TRUTH_FIELDS, VISIBLE_FIELDS
from voxbench.estimators.predict import _concat, predict_split
from voxbench.estimators.protocol import (
    DEFAULT_BATCH_SIZE,
    MAX_TRANSLATION_M,
    CheckFailed,
    Prediction,
    TaskBatch,
    estimator_context,
)
from voxbench.estimators.synthetic import check_tasks

#: Tasks of the spot check (determinism, batch left unchanged) ``voxbench evaluate`` runs first.
SPOT_CHECK_TASKS = 64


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


def predict_split_checked(
    est: Any,
    split,
    *,
    batch_size: int = DEFAULT_BATCH_SIZE,
    progress: bool = False,
    spot_tasks: int = SPOT_CHECK_TASKS,
    where: str = "the split",
) -> Prediction:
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
    context = check_context(est, name)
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
    second = _predict(
        est,
        name,
        TaskBatch.from_arrays({k: v.copy() for k, v in before.items()}),
        f"on the first {len(head)} tasks of {where}, second call",
    )
    _compare(
        name,
        first,
        second,
        f"between two calls on the first {len(head)} tasks of {where} (not deterministic)",
        exact=True,
        rtol=0,
        atol=0,
    )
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


def check_name(est: Any) -> str:
    """``est.name`` (a non-empty string) and a callable ``predict``; returns the name, :class:`CheckFailed` if not."""
    name = getattr(est, "name", None)
    if not isinstance(name, str) or not name:
        raise CheckFailed(f"estimator {type(est).__name__}: 'name' must be a non-empty string, got {name!r}")
    if not callable(getattr(est, "predict", None)):
        raise _fail(name, "has no predict method")
    return name


def check_context(est: Any, name: str) -> str:
    """``est.context`` is one of :data:`~voxbench.estimators.protocol.CONTEXTS`; returns it."""
    try:
        return estimator_context(est)
    except ValueError as e:
        raise _fail(name, str(e).split(": ", 1)[-1]) from e


def check_batch_hides_truth(batch: TaskBatch, name: str) -> None:
    """The check batch exposes no truth or cause field (a broken :class:`TaskBatch` fails the check itself)."""
    for hidden in (*TRUTH_FIELDS, *CAUSE_FIELDS):
        if hasattr(batch, hidden):
            raise _fail(name, f"the check batch exposes the hidden field {hidden!r} (TaskBatch is broken)")


def check_deterministic(est: Any, name: str, batch: TaskBatch) -> Prediction:
    """``predict`` leaves the batch unchanged and gives identical predictions on a second call with a fresh copy;
    returns the first prediction."""
    before = {k: v.copy() for k, v in batch.as_dict().items()}
    first = _predict(est, name, batch, "")
    for k, v in batch.as_dict().items():
        if not np.array_equal(v, before[k]):
            raise _fail(name, f"predict modified the batch's {k!r} field")
    second = _predict(est, name, TaskBatch.from_arrays({k: v.copy() for k, v in before.items()}), "on the second call")
    _compare(name, first, second, "between two calls on the same batch (not deterministic)", exact=True, rtol=0, atol=0)
    return first


def _halves_and_reverse(batch: TaskBatch, context: str, name: str) -> tuple[list[np.ndarray], np.ndarray, str]:
    """The two halves (whole frames for ``scan``) and the reversed order of a batch: (parts, reverse, unit)."""
    n = len(batch)
    if context != "scan":
        return [np.arange(n // 2), np.arange(n // 2, n)], np.arange(n)[::-1], "tasks"
    frames = np.unique(batch.frame)
    if len(frames) < 2:
        raise _fail(name, "the check needs tasks from at least two frames for a scan-context estimator")
    first_half = np.isin(batch.frame, frames[: len(frames) // 2])
    # reversed frame order, each frame's voxels kept in order
    reverse = np.concatenate([np.flatnonzero(batch.frame == f) for f in frames[::-1]])
    return [np.flatnonzero(first_half), np.flatnonzero(~first_half)], reverse, "frames"


def check_batch_independent(
    est: Any, name: str, batch: TaskBatch, first: Prediction, context: str, *, rtol: float, atol: float
) -> None:
    """Predicting the batch in two halves (whole frames for ``scan`` estimators), in reversed order and (``voxel``
    estimators) one task alone agrees with ``first``, the prediction of the whole, within ``rtol``/``atol``."""
    n = len(batch)
    parts, reverse, unit = _halves_and_reverse(batch, context, name)
    halves = [_predict(est, name, batch.take(p), f"on a batch of {len(p)} {unit}") for p in parts]
    _compare(
        name,
        first,
        _concat(halves, n, np.concatenate(parts)),
        f"when the batch is predicted in two halves of whole {unit} (depends on the batch)",
        exact=False,
        rtol=rtol,
        atol=atol,
    )
    rev = _predict(est, name, batch.take(reverse), "on the batch in reversed order")
    _compare(
        name,
        first,
        _concat([rev], n, reverse),
        "when the batch order is reversed (depends on the batch)",
        exact=False,
        rtol=rtol,
        atol=atol,
    )
    if context == "voxel":
        one = _predict(est, name, batch.take(np.array([n - 1])), "on a batch of 1 task")
        _compare(
            name,
            _rows(first, slice(n - 1, n)),
            one,
            "on a batch of 1 task (depends on the batch)",
            exact=False,
            rtol=rtol,
            atol=atol,
        )


def check_estimator(
    est: Any,
    *,
    tasks: dict[str, np.ndarray] | None = None,
    seed: int = 0,
    rtol: float = 1e-5,
    atol: float = 1e-6,
) -> list[str]:
    """Check that ``est`` keeps the estimator contract; raise :class:`CheckFailed` naming it if not, else return
    one line per check that passed (what ``voxbench check`` prints).

    Checks, on a small batch of synthetic tasks (:func:`check_tasks`, or ``tasks``: a dict of
    schema fields, truth included, for estimators such as the oracle that must be built
    from the same tasks): ``name`` is a non-empty string and ``context`` valid; ``predict``
    returns a :class:`Prediction` whose ``translation`` is (B, 3) float, finite and within
    ``±MAX_TRANSLATION_M`` and/or whose ``bias_score`` is (B,) float and finite (:func:`value_problem`); the batch
    passed holds no truth (reading a truth field fails the check); predictions are identical across two calls and
    the batch is left unchanged; and they do not depend on the batch: predicting the halves
    (and the reversed order) agrees with predicting the whole within ``rtol``/``atol``
    (across whole frames for ``context = "scan"`` estimators; voxel estimators also get a
    batch of one task). Fit the estimator first if it needs fitting. The steps are the
    ``check_*`` functions of this module, in that order.
    """
    name = check_name(est)
    passed = [f"name {name!r} and a predict method"]
    context = check_context(est, name)
    passed.append(f"context {context!r}")
    arrays = check_tasks(seed) if tasks is None else tasks
    batch = TaskBatch.from_arrays({k: np.array(arrays[k]) for k in VISIBLE_FIELDS})
    check_batch_hides_truth(batch, name)
    passed.append(f"the batch of {len(batch)} tasks hides the truth and the causes")
    first = check_deterministic(est, name, batch)
    gives = [
        f"{what} ({len(batch)}{shape}) finite"
        for what, shape in (("translation", ", 3"), ("bias_score", ""))
        if getattr(first, what, None) is not None
    ]
    passed.append(f"predict gives {' and '.join(gives)}, leaves the batch unchanged, the same twice")
    check_batch_independent(est, name, batch, first, context, rtol=rtol, atol=atol)
    unit = "whole frames" if context == "scan" else "tasks"
    passed.append(
        f"the same predictions for two halves of {unit}, the reversed order"
        + ("" if context == "scan" else " and one task alone")
        + f" (rtol {rtol:g}, atol {atol:g})"
    )
    return passed


def _rows(pred: Prediction, index) -> Prediction:
    return Prediction(
        translation=None if pred.translation is None else pred.translation[index],
        bias_score=None if pred.bias_score is None else pred.bias_score[index],
    )
