"""Oracle: the ground truth and the true label, an upper bound shown apart from the ranking.

It cannot see the truth through a TaskBatch (nobody can), so it is built from the split it
will be asked about and looks each task up by its ``(frame, voxel)`` key:

    oracle = Oracle.from_split(ds["test"])
    pred = oracle.predict(ds["test"].batch(index))

translation: ``t_true``. bias_score: the true compact D2D error ``|L U^T (d2d_full - t_true)|``
(m), so that the score ranks voxels perfectly and exceeds the dataset's label threshold
exactly where ``bias_label`` is True.
"""

from __future__ import annotations

import numpy as np

from voxbench.estimators import Prediction, TaskBatch

FIELDS = ("frame", "voxel", "t_true", "err_full_compact")


def _keys(frame, voxel) -> np.ndarray:
    return (np.asarray(frame, dtype=np.int64) << 32) | np.asarray(voxel, dtype=np.int64).astype(np.uint32)


class Oracle:
    """Truth lookup by ``(frame, voxel)``; ``translation`` (B, 3) = t_true, ``bias_score`` (B,) = true compact D2D error, m."""

    context = "voxel"

    def __init__(self, frame, voxel, t_true, err_full_compact, name: str = "oracle"):
        keys = _keys(frame, voxel)
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        dup = np.flatnonzero(np.diff(self.keys) == 0)
        if len(dup):
            k = self.keys[dup[0]]
            raise ValueError(
                f"oracle: task key (frame {int(k >> 32)}, voxel {int(k & 0xFFFFFFFF)}) occurs twice; keys must be unique"
            )
        self.t_true = np.asarray(t_true, dtype=np.float64)[order]
        self.score = np.linalg.norm(np.asarray(err_full_compact, dtype=np.float64), axis=1)[order]
        self.name = name

    @classmethod
    def from_arrays(cls, arrays: dict, name: str = "oracle") -> "Oracle":
        """From a dict with ``frame``, ``voxel`` (B,), ``t_true`` (B, 3) and ``err_full_compact`` (B, 3)."""
        missing = [f for f in FIELDS if f not in arrays]
        if missing:
            raise ValueError(f"oracle: arrays lack fields {missing}")
        return cls(*(arrays[f] for f in FIELDS), name=name)

    @classmethod
    def from_split(cls, split, name: str = "oracle") -> "Oracle":
        """From a ``VoxelSplit`` (reads ``frame``, ``voxel``, ``t_true``, ``err_full_compact``)."""
        return cls.from_arrays(split.arrays(list(FIELDS)), name=name)

    def predict(self, batch: TaskBatch) -> Prediction:
        keys = _keys(batch.frame, batch.voxel)
        pos = np.minimum(np.searchsorted(self.keys, keys), max(len(self.keys) - 1, 0))
        found = (self.keys[pos] == keys) if len(self.keys) else np.zeros(len(keys), dtype=bool)
        if not found.all():
            i = int(np.flatnonzero(~found)[0])
            raise KeyError(
                f"oracle: task (frame {int(batch.frame[i])}, voxel {int(batch.voxel[i])}) is not in the split "
                f"the oracle was built from"
            )
        return Prediction(translation=self.t_true[pos].copy(), bias_score=self.score[pos].copy())


def make_estimator(data: str | None = None, split: str = "test") -> Oracle:
    """The oracle of split ``split`` of dataset ``data`` (a path or id): ``load("baselines/oracle", data=FILE)``."""
    if data is None:
        raise ValueError(
            "oracle: give the dataset it answers for, e.g. load('baselines/oracle', data='file.h5', split='test'), "
            "or build it with Oracle.from_split(split)"
        )
    from voxbench.data import open_dataset

    return Oracle.from_split(open_dataset(data)[split], name="oracle")
