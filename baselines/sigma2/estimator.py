"""The classical 2-sigma voxel filter (Magnusson): a residual z-score after a preliminary scan solve.

Per frame (``context = "scan"``: the batch is grouped by ``frame``, each group is a whole
scan pair): solve the scan with all voxels (:func:`voxbench.scan.solver.solve_scan`,
ICET-style D2D over 6 DoF), then score every voxel by how far its compact residual
``|L U^T (mean_ref - (R mean_new + t))|`` lies above the frame's mean residual, in
standard deviations of the frame's residuals (:func:`voxbench.scan.filters.sigma2_scores`).
The filter rejects voxels scoring above ``k`` (default 2). No translation is reported.
"""

from __future__ import annotations

import functools

import numpy as np

from voxbench.scan.filters import DEFAULT_SIGMA2_K, sigma2_filter, sigma2_scores
from voxbench.scan.solver import DEFAULT_MAX_ITERATIONS, solve_scan
from voxbench.scan.voxels import ScanVoxels
from voxbench.estimators import Prediction, TaskBatch


class Sigma2:
    """bias_score (B,) float64: the voxel's residual z-score in its frame (dimensionless; > k is rejected)."""

    context = "scan"
    name = "sigma2"

    def __init__(
        self,
        k: float = DEFAULT_SIGMA2_K,
        use_counts: bool = True,
        max_iterations: int = DEFAULT_MAX_ITERATIONS,
    ):
        if not k > 0:
            raise ValueError(f"sigma2: k must be > 0 standard deviations, got {k!r}")
        self.k = float(k)
        self.use_counts = bool(use_counts)
        self.max_iterations = int(max_iterations)

    def predict(self, batch: TaskBatch) -> Prediction:
        frame = np.asarray(batch.frame)
        score = np.empty(len(batch), dtype=np.float64)
        order = np.argsort(frame, kind="stable")
        _, starts = np.unique(frame[order], return_index=True)
        for rows in np.split(order, starts[1:]):  # one preliminary solve per frame
            if len(rows) == 0:
                continue
            voxels = ScanVoxels.from_batch(batch.take(rows), use_counts=self.use_counts)
            preliminary = solve_scan(voxels, max_iterations=self.max_iterations)
            score[rows] = sigma2_scores(voxels, preliminary)
        return Prediction(bias_score=score)

    def reject(self, prediction: Prediction) -> np.ndarray:
        """(B,) bool: voxels the filter drops (score above k)."""
        return prediction.bias_score > self.k

    def as_voxel_filter(self):
        """The same test as a :func:`voxbench.scan.solver.solve_scan` voxel filter: (voxels, preliminary) -> keep (V,) bool."""
        return functools.partial(sigma2_filter, k=self.k)


def make_estimator(
    k: float = DEFAULT_SIGMA2_K,
    use_counts: bool = True,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
) -> Sigma2:
    """The filter of ``config.toml``: ``k`` standard deviations; ``use_counts``: weight voxels by the covariance of their means (ICET)."""
    return Sigma2(k=k, use_counts=use_counts, max_iterations=max_iterations)
