"""The floor of every per-voxel table: an estimator that knows nothing.

translation: zero, the new points left where the tasks placed them (its RMS is that of the truth
itself: what any estimator must beat). bias_score: ``|L U^T d2d_full|``, how far D2D would move
the voxel along its compact axes, the detector that uses no estimator. It is the hybrid filter's
score ``|L U^T (d2d_full - x)|`` with ``x = 0``: a detector only shows what its estimator adds when
it beats this one.
"""

from __future__ import annotations

import numpy as np

from voxbench.d2d import compact_norm
from voxbench.estimators import Prediction, TaskBatch


class Zero:
    """translation (B, 3) zeros, m; bias_score (B,) ``|L U^T d2d_full|``, m."""

    context = "voxel"
    name = "zero"

    def predict(self, batch: TaskBatch) -> Prediction:
        d2d = np.asarray(batch.d2d_full, dtype=np.float64)
        return Prediction(
            translation=np.zeros_like(d2d), bias_score=compact_norm(d2d, np.asarray(batch.U), np.asarray(batch.L))
        )


def make_estimator() -> Zero:
    """The floor estimator (no settings)."""
    return Zero()
