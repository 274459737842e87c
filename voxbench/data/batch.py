"""What an estimator sees and returns: :class:`TaskBatch` (visible fields only) and :class:`Prediction`.

``voxbench.estimators`` re-exports both. A batch never carries the truth, labels or causes
(``t_true``, ``bias_label``, ...): those stay with the evaluator.
"""

from __future__ import annotations

from dataclasses import dataclass, fields as dc_fields

import numpy as np

from voxbench.data.schema import TASK_FIELD_BY_NAME, VISIBLE_FIELDS


def _normalize_index(index, n: int) -> np.ndarray | slice:
    """An int becomes a length-1 selection (the leading dim is kept); bool masks and int arrays are checked."""
    if isinstance(index, slice):
        return index
    if isinstance(index, (int, np.integer)) and not isinstance(index, (bool, np.bool_)):
        i = int(index)
        if not -n <= i < n:
            raise IndexError(f"index {i} out of range for {n} tasks")
        return np.array([i % n], dtype=np.int64)
    idx = np.asarray(index)
    if idx.dtype == bool:
        if idx.shape != (n,):
            raise IndexError(f"boolean index has shape {idx.shape}, expected ({n},)")
        return np.flatnonzero(idx)
    if idx.size == 0:
        return np.zeros(0, dtype=np.int64)
    if not np.issubdtype(idx.dtype, np.integer) or idx.ndim != 1:
        raise IndexError(
            f"index must be an int, a slice, a 1-D int array or a ({n},) bool mask, got {idx.dtype} {idx.shape}"
        )
    if idx.min() < -n or idx.max() >= n:
        raise IndexError(f"index out of range for {n} tasks (min {idx.min()}, max {idx.max()})")
    return np.where(idx < 0, idx + n, idx).astype(np.int64)


@dataclass(eq=False)
class TaskBatch:
    """The estimator-visible fields of ``B`` tasks (schema ``VISIBLE_FIELDS``), numpy arrays, leading dim B.

    points_ref, points_new: (B, N, 3) float32, voxel-local frame (keyframe frame minus mean_ref), m.
    U: (B, 3, 3) float64, eigenvector columns, eigenvalues ascending. eigvals: (B, 3) float64, m^2.
    L: (B, 3) bool, compact-axis mask. mean_ref, mean_new, center: (B, 3) float64, keyframe frame, m.
    cov_ref, cov_new: (B, 3, 3) float64, m^2. bounds_lo, bounds_hi: (B, 3) float64, grid coordinates.
    d2d_full, d2d_sampled: (B, 3) float64, m. count_ref, count_new, frame, voxel: (B,) int32.
    Construction checks every shape and dtype and raises ``ValueError`` naming the bad field.
    """

    points_ref: np.ndarray
    points_new: np.ndarray
    U: np.ndarray
    eigvals: np.ndarray
    L: np.ndarray
    mean_ref: np.ndarray
    mean_new: np.ndarray
    cov_ref: np.ndarray
    cov_new: np.ndarray
    bounds_lo: np.ndarray
    bounds_hi: np.ndarray
    center: np.ndarray
    d2d_full: np.ndarray
    d2d_sampled: np.ndarray
    count_ref: np.ndarray
    count_new: np.ndarray
    frame: np.ndarray
    voxel: np.ndarray

    def __post_init__(self) -> None:
        n_batch = None
        n_points = None
        for name in VISIBLE_FIELDS:
            a = getattr(self, name)
            if not isinstance(a, np.ndarray):
                raise TypeError(f"TaskBatch field {name!r} must be a numpy array, got {type(a).__name__}")
            f = TASK_FIELD_BY_NAME[name]
            if a.dtype != np.dtype(f.dtype):
                raise ValueError(f"TaskBatch field {name!r} has dtype {a.dtype}, expected {f.dtype}")
            if a.ndim != 1 + len(f.shape):
                raise ValueError(
                    f"TaskBatch field {name!r} has shape {a.shape}, expected (B, {', '.join(map(str, f.shape))})"
                )
            if "N" in f.shape:
                n_here = a.shape[1 + f.shape.index("N")]
                if n_points is None:
                    n_points = n_here
                elif n_here != n_points:
                    raise ValueError(
                        f"TaskBatch field {name!r} has {n_here} points per voxel, points_ref has {n_points}"
                    )
            want = f.concrete_shape(n_points if n_points is not None else 0)
            if a.shape[1:] != want:
                raise ValueError(f"TaskBatch field {name!r} has per-task shape {a.shape[1:]}, expected {want}")
            if n_batch is None:
                n_batch = a.shape[0]
            elif a.shape[0] != n_batch:
                raise ValueError(f"TaskBatch field {name!r} has {a.shape[0]} tasks, points_ref has {n_batch}")

    @classmethod
    def from_arrays(cls, arrays: dict, *, cast: bool = False) -> "TaskBatch":
        """A batch from a dict of arrays (e.g. ``VoxelSplit.arrays()``).

        Every visible field must be present; truth and cause fields in ``arrays`` are dropped
        (an estimator never sees them); a name that is no task field raises. ``cast=True``
        converts each array to the schema dtype first (same-kind casts only).
        Raises ``ValueError`` naming the missing, unknown or ill-shaped field.
        """
        missing = [n for n in VISIBLE_FIELDS if n not in arrays]
        if missing:
            raise ValueError(f"TaskBatch.from_arrays: missing fields {missing}")
        unknown = sorted(k for k in arrays if k not in TASK_FIELD_BY_NAME)
        if unknown:
            raise ValueError(f"TaskBatch.from_arrays: unknown fields {unknown}")
        values = {}
        for name in VISIBLE_FIELDS:
            a = arrays[name]
            if cast:
                dtype = np.dtype(TASK_FIELD_BY_NAME[name].dtype)
                src = np.asarray(a)
                if not np.can_cast(src.dtype, dtype, casting="same_kind"):
                    raise ValueError(f"TaskBatch field {name!r}: cannot cast {src.dtype} to {dtype}")
                a = src.astype(dtype, copy=False)
            elif not isinstance(a, np.ndarray):
                a = np.asarray(a)
            values[name] = a
        return cls(**values)

    def __len__(self) -> int:
        return int(self.points_ref.shape[0])

    @property
    def n_points(self) -> int:
        """Points per voxel N."""
        return int(self.points_ref.shape[1])

    def as_dict(self) -> dict[str, np.ndarray]:
        """The fields as ``{name: array}`` in schema order (no copies)."""
        return {name: getattr(self, name) for name in VISIBLE_FIELDS}

    def take(self, index) -> "TaskBatch":
        """The tasks at ``index`` (int, slice, int array or (B,) bool mask) as a new batch; an int keeps B=1."""
        idx = _normalize_index(index, len(self))
        return TaskBatch(**{name: getattr(self, name)[idx] for name in VISIBLE_FIELDS})

    def to_torch(self, device=None) -> dict:
        """The fields as torch tensors on ``device`` (``{name: Tensor}``, dtypes kept: float32/64, bool, int32)."""
        import torch

        return {name: torch.from_numpy(np.ascontiguousarray(getattr(self, name))).to(device) for name in VISIBLE_FIELDS}

    def __repr__(self) -> str:
        return f"TaskBatch(B={len(self)}, N={self.n_points})"


if tuple(f.name for f in dc_fields(TaskBatch)) != VISIBLE_FIELDS:  # the schema is the one source of truth
    raise ImportError("voxbench.data.batch: TaskBatch fields are out of step with schema.VISIBLE_FIELDS")


def _as_float64(name: str, value, shape_tail: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"Prediction.{name} must be real numbers, got dtype {a.dtype}")
    a = a.astype(np.float64, copy=False)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        want = "(B, " + ", ".join(map(str, shape_tail)) + ")" if shape_tail else "(B,)"
        raise ValueError(f"Prediction.{name} has shape {a.shape}, expected {want}")
    return a


@dataclass(eq=False)
class Prediction:
    """An estimator's output for a batch of B tasks.

    translation: (B, 3) float64 or None, the estimated ``t_true`` (keyframe frame, m); finite.
    bias_score: (B,) float64 or None, higher = more likely biased; no NaN (inf allowed).
    At least one must be given; real arrays of another dtype are converted to float64.
    Raises ``ValueError`` naming the field when a shape, dtype or value is wrong.
    """

    translation: np.ndarray | None = None
    bias_score: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.translation is None and self.bias_score is None:
            raise ValueError("Prediction needs a translation (B, 3) or a bias_score (B,), got neither")
        if self.translation is not None:
            self.translation = _as_float64("translation", self.translation, (3,))
            bad = ~np.isfinite(self.translation).all(axis=1)
            if bad.any():
                raise ValueError(f"Prediction.translation is not finite at task {int(np.flatnonzero(bad)[0])}")
        if self.bias_score is not None:
            self.bias_score = _as_float64("bias_score", self.bias_score, ())
            bad = np.isnan(self.bias_score)
            if bad.any():
                raise ValueError(f"Prediction.bias_score is NaN at task {int(np.flatnonzero(bad)[0])}")
        if (
            self.translation is not None
            and self.bias_score is not None
            and len(self.translation) != len(self.bias_score)
        ):
            raise ValueError(
                f"Prediction.translation has {len(self.translation)} tasks, bias_score has {len(self.bias_score)}"
            )

    def __len__(self) -> int:
        return len(self.translation if self.translation is not None else self.bias_score)

    def check_length(self, n: int, *, who: str = "estimator") -> "Prediction":
        """Return self if it holds ``n`` tasks, else raise ``ValueError`` saying ``who`` returned how many."""
        if len(self) != n:
            raise ValueError(f"{who} returned a Prediction for {len(self)} tasks, the batch has {n}")
        return self
