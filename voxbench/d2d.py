"""The per-voxel D2D mean estimate, its compact projection L U^T v, the bias label and the monitor statistic.

Conventions (docs/design.md; paper section 4):

- ``d2d = mean(x_r) - mean(x_n)``: the translation that, added to the new scan's
  points, moves their mean onto the keyframe's.
- ``U``: (3, 3) eigenvectors (columns) of the keyframe voxel covariance, eigenvalues
  ascending. ``L``: (3,) bool mask of the compact axes (the diagonal of the paper's
  truncation matrix). The compact projection of a vector v is ``L U^T v``, expressed in
  the eigen frame (component k along ``U[:, k]``), masked components 0.
- bias label: ``|L U^T (d2d_full - t_true)| > threshold_m``.
- monitor statistic of the DNN filter: ``|L U^T (x_dnn - d2d_full)|``.

Every function takes a batch (``v (B, 3)``, ``U (B, 3, 3)``, ``L (B, 3)``) or a single
voxel (``(3,)``, ``(3, 3)``, ``(3,)``); single arguments broadcast over a batch (one
``t_true`` for every voxel of a rigid scan, say). The result is batched when any
argument is. NaN inputs give NaN norms and a False label.
"""

from __future__ import annotations

import numpy as np


__all__ = [
    "DEFAULT_BIAS_THRESHOLD_M",
    "d2d_estimate",
    "compact",
    "compact_norm",
    "bias_label",
    "monitor_statistic",
]

#: Compact D2D error above which a voxel is labelled biased, m.
DEFAULT_BIAS_THRESHOLD_M = 0.05


def _vectors(x, name: str) -> np.ndarray:
    """``x`` as (B, 3) or (3,) float64, or a ValueError naming ``name``."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim not in (1, 2) or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (B, 3) or (3,), got {np.shape(x)}")
    return a


def _frames(U) -> np.ndarray:
    a = np.asarray(U, dtype=np.float64)
    if a.ndim not in (2, 3) or a.shape[-2:] != (3, 3):
        raise ValueError(f"U: expected shape (B, 3, 3) or (3, 3), got {np.shape(U)}")
    return a


def _mask(L) -> np.ndarray:
    a = np.asarray(L)
    if a.ndim not in (1, 2) or a.shape[-1] != 3:
        raise ValueError(f"L: expected shape (B, 3) or (3,), got {np.shape(L)}")
    if a.dtype != np.bool_:
        if not (np.issubdtype(a.dtype, np.number) and np.isin(a, (0, 1)).all()):
            raise ValueError(f"L: expected a bool (or 0/1) mask, got dtype {a.dtype} with other values")
        a = a.astype(bool)
    return a


def _batch(**arrays) -> int | None:
    """Common batch size of the batched arguments (None when all are single), or a ValueError."""
    sizes = {}
    for name, (arr, single_ndim) in arrays.items():
        if arr.ndim > single_ndim:
            sizes[name] = arr.shape[0]
    if len(set(sizes.values())) > 1:
        listed = ", ".join(f"{k} has {v}" for k, v in sizes.items())
        raise ValueError(f"batch sizes differ: {listed}")
    return next(iter(sizes.values()), None)


def d2d_estimate(mean_ref, mean_new) -> np.ndarray:
    """D2D translation estimate of each voxel: ``mean_ref - mean_new``.

    Args:
        mean_ref: (B, 3) or (3,) float, keyframe voxel means, keyframe frame, m.
        mean_new: (B, 3) or (3,) float, new-scan voxel means, keyframe frame, m.

    Returns:
        (B, 3) (or (3,)) float64, m.
    """
    r = _vectors(mean_ref, "mean_ref")
    n = _vectors(mean_new, "mean_new")
    _batch(mean_ref=(r, 1), mean_new=(n, 1))
    return r - n


def compact(v, U, L) -> np.ndarray:
    """Compact projection ``L U^T v`` (paper eqs. D2Dpruning / DNNpruning).

    Args:
        v: (B, 3) or (3,) float, keyframe frame, m.
        U: (B, 3, 3) or (3, 3) float, eigenvectors as columns.
        L: (B, 3) or (3,) bool, True where axis k is compact.

    Returns:
        (B, 3) (or (3,)) float64 in the eigen frame (component k along ``U[:, k]``),
        0 where L is False, m.
    """
    v = _vectors(v, "v")
    U = _frames(U)
    L = _mask(L)
    _batch(v=(v, 1), U=(U, 2), L=(L, 1))
    w = np.einsum("...ji,...j->...i", U, v)
    return np.where(L, w, 0.0)


def compact_norm(v, U, L) -> np.ndarray:
    """``|L U^T v|``: (B,) (or scalar ()) float64, m. Arguments as :func:`compact`."""
    return np.linalg.norm(compact(v, U, L), axis=-1)


def bias_label(d2d_full, t_true, U, L, threshold_m: float = DEFAULT_BIAS_THRESHOLD_M) -> np.ndarray:
    """Bias label of each voxel: ``|L U^T (d2d_full - t_true)| > threshold_m`` (strict).

    Args:
        d2d_full: (B, 3) or (3,) float, D2D estimate over all the voxel's points, keyframe frame, m.
        t_true: (B, 3) or (3,) float, true translation (added to the new scan's points), m.
        U: (B, 3, 3) or (3, 3) float, keyframe eigenvectors as columns.
        L: (B, 3) or (3,) bool, compact-axis mask.
        threshold_m: label threshold, m (>= 0).

    Returns:
        (B,) (or scalar ()) bool, True when the compact D2D error exceeds the threshold.
    """
    if not (np.isfinite(threshold_m) and threshold_m >= 0):
        raise ValueError(f"threshold_m: must be a finite length >= 0 m, got {threshold_m!r}")
    d = _vectors(d2d_full, "d2d_full")
    t = _vectors(t_true, "t_true")
    _batch(d2d_full=(d, 1), t_true=(t, 1))
    with np.errstate(invalid="ignore"):
        return compact_norm(d - t, U, L) > threshold_m


def monitor_statistic(x_dnn, d2d_full, U, L) -> np.ndarray:
    """Monitor statistic of the DNN filter: ``|L U^T (x_dnn - d2d_full)|``.

    Args:
        x_dnn: (B, 3) or (3,) float, the network's translation estimate, keyframe frame, m.
        d2d_full: (B, 3) or (3,) float, the D2D estimate, keyframe frame, m.
        U, L: as in :func:`compact`.

    Returns:
        (B,) (or scalar ()) float64, m. A voxel is rejected when it exceeds the alert limit T.
    """
    x = _vectors(x_dnn, "x_dnn")
    d = _vectors(d2d_full, "d2d_full")
    _batch(x_dnn=(x, 1), d2d_full=(d, 1))
    return compact_norm(x - d, U, L)
