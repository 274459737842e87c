"""The checks every metric runs on its inputs: arrays of the stated shape and dtype, and equal lengths."""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------------------


def _array(value, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
    """``value`` as an array of ``dtype`` whose shape matches ``shape`` (None = any size)."""
    if value is None:
        raise ValueError(f"evaluation: input {name!r} is missing")
    a = np.asarray(value)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"evaluation: input {name!r} has shape {a.shape}, expected {want}")
    if dtype is bool:
        if a.dtype != bool:
            if not np.isin(a, (0, 1)).all():
                raise ValueError(f"evaluation: input {name!r} must be boolean (or 0/1), got dtype {a.dtype}")
            a = a.astype(bool)
        return a
    a = a.astype(dtype, copy=False)
    if not np.isfinite(a).all():
        bad = int(np.count_nonzero(~np.isfinite(a).reshape(len(a), -1).all(axis=1)))
        raise ValueError(f"evaluation: input {name!r} has non-finite values in {bad} of {len(a)} items")
    return a


def _same_length(**arrays: np.ndarray) -> int:
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"evaluation: inputs have different lengths {lengths}")
    n = next(iter(lengths.values()))
    if n == 0:
        raise ValueError(f"evaluation: inputs {sorted(lengths)} are empty")
    return n
