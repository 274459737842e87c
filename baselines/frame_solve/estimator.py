"""The scan track's floor: each voxel's translation read off the frame's rigid D2D solve.

Per frame (``context = "scan"``: the batch is grouped by ``frame``, each group a whole scan pair), solve the scan with
all voxels (:func:`voxbench.scan.solver.solve_scan`, ICET-style D2D over 6 DoF, from the tasks' placement); the
translation of a voxel is the displacement the solved correction ``(R, t)`` gives its new-scan mean,
``R mean_new + t - mean_new`` (as the dataset's ``t_true`` is the true correction's), and its bias score is the compact
residual left there, ``|L U^T (d2d_full - (R mean_new + t - mean_new))|`` (m): how far the voxel's own D2D estimate is
from what the frame agrees on. A per-voxel estimator cannot see the frame; this is what seeing it gives for free, so a
scan-context estimator that does not beat it has added nothing to the solve.
"""

from __future__ import annotations

import numpy as np

from voxbench.d2d import compact_norm
from voxbench.estimators import Prediction, TaskBatch
from voxbench.scan.solver import DEFAULT_MAX_ITERATIONS, solve_scan
from voxbench.scan.voxels import ScanVoxels


class FrameSolve:
    """translation (B, 3): the frame solve's displacement at each voxel, m; bias_score (B,): its compact residual, m."""

    context = "scan"
    name = "frame_solve"

    def __init__(self, use_counts: bool = True, max_iterations: int = DEFAULT_MAX_ITERATIONS):
        if int(max_iterations) < 1:
            raise ValueError(f"frame_solve: max_iterations must be >= 1, got {max_iterations!r}")
        self.use_counts = bool(use_counts)
        self.max_iterations = int(max_iterations)

    def predict(self, batch: TaskBatch) -> Prediction:
        frame = np.asarray(batch.frame)
        mean_new = np.asarray(batch.mean_new, dtype=np.float64)
        translation = np.empty((len(batch), 3), dtype=np.float64)
        order = np.argsort(frame, kind="stable")
        _, starts = np.unique(frame[order], return_index=True)
        for rows in np.split(order, starts[1:]):  # one solve per frame
            if len(rows) == 0:
                continue
            voxels = ScanVoxels.from_batch(batch.take(rows), use_counts=self.use_counts)
            T = solve_scan(voxels, max_iterations=self.max_iterations).T
            m = mean_new[rows]
            translation[rows] = m @ T[:3, :3].T + T[:3, 3] - m
        residual = np.asarray(batch.d2d_full, dtype=np.float64) - translation
        return Prediction(translation=translation, bias_score=compact_norm(residual, batch.U, batch.L))


def make_estimator(use_counts: bool = True, max_iterations: int = DEFAULT_MAX_ITERATIONS) -> FrameSolve:
    """The estimator of ``config.toml``: ``use_counts`` weights voxels by the covariance of their means (ICET)."""
    return FrameSolve(use_counts=use_counts, max_iterations=max_iterations)
