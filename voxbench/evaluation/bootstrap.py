"""Bootstrap intervals: ratios of two estimators' RMS errors and AUC differences resampled over groups
(paired), and statistics over frames resampled over the frames.
"""

from __future__ import annotations

import numpy as np

from .inputs import _array, _same_length


DEFAULT_BOOTSTRAP_RESAMPLES = 2000
#: The seed of every bootstrap the leaderboard, Table II and the sweeps report (one owner: this module).
BOOTSTRAP_SEED = 0


def _resampled_groups(caller: str, groups, n_resamples: int, confidence: float, **arrays) -> tuple[np.ndarray, int]:
    """The checks a group bootstrap shares: ``groups`` (n,) as long as each of ``arrays``, ``n_resamples`` and
    ``confidence``; returns each task's group index (0..K-1) and K, raising ValueError naming ``caller`` when fewer
    than 2 groups."""
    g = np.asarray(groups)
    if g.ndim != 1:
        raise ValueError(f"evaluation: input 'groups' has shape {g.shape}, expected (n,)")
    _same_length(**arrays, groups=g)
    if n_resamples < 1 or not 0 < confidence < 1:
        raise ValueError(f"{caller}: need n_resamples >= 1 and 0 < confidence < 1, got {n_resamples}, {confidence}")
    _, group_of = np.unique(g, return_inverse=True)
    group_of = group_of.reshape(-1)
    k = int(group_of.max()) + 1
    if k < 2:
        raise ValueError(f"{caller}: need at least 2 groups to resample, got {k}")
    return group_of, k


def _percentile_interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    """The ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles (numpy's linear interpolation)."""
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def bootstrap_rms_ratio(
    errors_a,
    errors_b,
    groups,
    rng: np.random.Generator,
    *,
    n_resamples: int = DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> dict[str, float]:
    """RMS(a) / RMS(b) over the same tasks, with a percentile bootstrap interval that resamples groups.

    errors_a, errors_b: (B,) or (B, d) float per-task errors of two estimators (m; e.g. ``e[:, :2]``
    for the horizontal error), the squared norm of each row counted; groups: (B,) int group of
    each task (``class_id`` for object datasets). The ratio is ``sqrt(sum |e_a|^2 / sum |e_b|^2)``.
    Each of ``n_resamples`` resamples draws the K groups present K times with replacement (a
    group drawn twice counts its tasks twice) and recomputes the ratio over the drawn tasks; the
    interval is the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles of those
    ratios (numpy's linear interpolation). Randomness only from ``rng``. Tasks of one group move
    together, so the interval reflects how much the ratio depends on which classes were drawn.

    Returns ``ratio``, ``low``, ``high``, ``n_groups`` (K), ``n_resamples``, ``confidence``.
    Raises ValueError when the inputs disagree in length, K < 2, or ``errors_b`` is all zero.
    """
    a = _array(errors_a, "errors_a", (None,) if np.ndim(errors_a) == 1 else (None, None))
    b = _array(errors_b, "errors_b", (None,) if np.ndim(errors_b) == 1 else (None, None))
    group_of, k = _resampled_groups("bootstrap_rms_ratio", groups, n_resamples, confidence, errors_a=a, errors_b=b)
    sq_a = (a.reshape(len(a), -1) ** 2).sum(axis=1)
    sq_b = (b.reshape(len(b), -1) ** 2).sum(axis=1)
    sum_a = np.bincount(group_of, weights=sq_a, minlength=k)  # (K,) per-group sums of squared errors
    sum_b = np.bincount(group_of, weights=sq_b, minlength=k)
    if sum_b.sum() == 0:
        raise ValueError("bootstrap_rms_ratio: errors_b are all zero; the ratio is undefined")
    draws = rng.multinomial(k, np.full(k, 1.0 / k), size=n_resamples)  # (R, K) times each group is drawn
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.sqrt((draws @ sum_a) / (draws @ sum_b))  # the task counts cancel in RMS_a / RMS_b
    low, high = _percentile_interval(ratios, confidence)
    return {
        "ratio": float(np.sqrt(sum_a.sum() / sum_b.sum())),
        "low": float(low),
        "high": float(high),
        "n_groups": k,
        "n_resamples": int(n_resamples),
        "confidence": float(confidence),
    }


def _group_pair_counts(score: np.ndarray, label: np.ndarray, group_of: np.ndarray, k: int) -> np.ndarray:
    """(K, K) ``C[g, h]``: pairs (positive of group g, negative of group h) the score orders correctly, ties
    counting one half: the AUC of any reweighting of the groups is ``w C w / ((w P)(w N))``."""
    counts = np.zeros((k, k))
    s_pos, g_pos = score[label], group_of[label]
    # the negatives sorted once by group, then by score: group h's are one contiguous, sorted run
    s_neg, g_neg = score[~label], group_of[~label]
    order = np.lexsort((s_neg, g_neg))
    s_neg, bounds = s_neg[order], np.searchsorted(g_neg[order], np.arange(k + 1))
    for h in range(k):
        negatives = s_neg[bounds[h] : bounds[h + 1]]
        if not len(negatives):
            continue
        below = np.searchsorted(negatives, s_pos, side="left")
        ties = np.searchsorted(negatives, s_pos, side="right") - below
        counts[:, h] = np.bincount(g_pos, weights=below + 0.5 * ties, minlength=k)
    return counts


def bootstrap_auc_difference(
    scores_a,
    scores_b,
    labels,
    groups,
    rng: np.random.Generator,
    *,
    n_resamples: int = DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> dict[str, float]:
    """AUC(a) - AUC(b) of two detectors on the same tasks, with a percentile bootstrap interval that resamples groups.

    scores_a, scores_b: (B,) bias scores (higher: more likely biased); labels: (B,) bool; groups: (B,) int
    (``frame`` for scene tasks: a scan pair's voxels move together). Each resample draws the K groups K times
    with replacement, the same draw for both detectors (a paired comparison), and recomputes both AUCs
    exactly over the drawn tasks (Mann-Whitney, ties one half) from per-group pair counts, so a resample
    costs O(K^2), not a sort. Randomness only from ``rng``.

    Returns ``difference``, ``auc_a``, ``auc_b``, ``low``, ``high``, ``n_groups``, ``n_resamples``,
    ``confidence``. Raises ValueError when the lengths disagree, K < 2, or the labels hold one class.
    """
    a = _array(scores_a, "scores_a", (None,))
    b = _array(scores_b, "scores_b", (None,))
    y = _array(labels, "labels", (None,), bool)
    group_of, k = _resampled_groups(
        "bootstrap_auc_difference", groups, n_resamples, confidence, scores_a=a, scores_b=b, labels=y
    )
    if y.all() or not y.any():
        raise ValueError("bootstrap_auc_difference: the labels hold one class only; the AUC is undefined")
    n_pos = np.bincount(group_of, weights=y, minlength=k)
    n_neg = np.bincount(group_of, weights=~y, minlength=k)
    c_a, c_b = (_group_pair_counts(s, y, group_of, k) for s in (a, b))
    draws = rng.multinomial(k, np.full(k, 1.0 / k), size=n_resamples).astype(np.float64)  # (R, K)
    pairs = (draws @ n_pos) * (draws @ n_neg)
    with np.errstate(divide="ignore", invalid="ignore"):
        auc_a = ((draws @ c_a) * draws).sum(axis=1) / pairs
        auc_b = ((draws @ c_b) * draws).sum(axis=1) / pairs
    low, high = _percentile_interval((auc_a - auc_b)[pairs > 0], confidence)
    full_a, full_b = c_a.sum() / (y.sum() * (~y).sum()), c_b.sum() / (y.sum() * (~y).sum())
    return {
        "difference": float(full_a - full_b),
        "auc_a": float(full_a),
        "auc_b": float(full_b),
        "low": float(low),
        "high": float(high),
        "n_groups": k,
        "n_resamples": int(n_resamples),
        "confidence": float(confidence),
    }


#: Statistics :func:`bootstrap_frames` computes over the frames of each resample, from (R, F, d) values.
FRAME_STATISTICS = {
    "rms": lambda v: np.sqrt(np.mean(np.sum(v**2, axis=2), axis=1)),  # RMS of the row norm
    "mean": lambda v: np.mean(v[:, :, 0], axis=1),
    "median": lambda v: np.median(v[:, :, 0], axis=1),
}


def bootstrap_frames(
    values,
    statistic: str,
    rng: np.random.Generator,
    *,
    n_resamples: int = DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> dict[str, float]:
    """A statistic over frames with a percentile bootstrap interval that resamples the frames.

    values: (F,) or (F, d) float, one row per frame (e.g. forward errors, m; or (F, 3) translation
    errors, whose norm the ``"rms"`` counts); statistic: ``"rms"`` (``sqrt(mean |v|^2)``),
    ``"mean"`` or ``"median"`` (of a (F,) column). Each of ``n_resamples`` resamples draws F frames
    with replacement and recomputes the statistic; the interval is the ``(1 - confidence) / 2`` and
    ``(1 + confidence) / 2`` percentiles (numpy's linear interpolation). Randomness only from
    ``rng``: two calls with generators of the same seed on equally many frames draw the same
    frames (a paired comparison of two methods on the same pairs).

    Returns ``value``, ``low``, ``high``, ``n`` (F), ``n_resamples``, ``confidence``. Raises
    ValueError for an unknown statistic, no frames, or non-finite values (drop them first).
    """
    if statistic not in FRAME_STATISTICS:
        raise ValueError(f"bootstrap_frames: statistic must be one of {sorted(FRAME_STATISTICS)}, got {statistic!r}")
    v = _array(values, "values", (None,) if np.ndim(values) == 1 else (None, None))
    v = v.reshape(len(v), -1)
    if len(v) == 0:
        raise ValueError("bootstrap_frames: no frames")
    if statistic != "rms" and v.shape[1] != 1:
        raise ValueError(f"bootstrap_frames: {statistic!r} takes one value per frame, got shape {v.shape}")
    if n_resamples < 1 or not 0 < confidence < 1:
        raise ValueError(
            f"bootstrap_frames: need n_resamples >= 1 and 0 < confidence < 1, got {n_resamples}, {confidence}"
        )
    f = FRAME_STATISTICS[statistic]
    draws = rng.integers(0, len(v), size=(n_resamples, len(v)))  # (R, F) frames drawn
    stats = f(v[draws])
    low, high = _percentile_interval(stats, confidence)
    return {
        "value": float(f(v[None])[0]),
        "low": float(low),
        "high": float(high),
        "n": len(v),
        "n_resamples": int(n_resamples),
        "confidence": float(confidence),
    }
