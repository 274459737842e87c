"""Mean D2D baseline: the D2D solver's own per-voxel estimate ``mean(x_r) - mean(x_n)``, no bias score.

``source = "d2d_full"`` (the default) reports the estimate from all of the voxel's points,
which is what a D2D scan matcher uses and whose error is the bias the benchmark labels;
``source = "d2d_sampled"`` reports the estimate from the N points an estimator is shown
(the same bias plus sampling noise: the fair comparison for a network that sees only
those points).
"""

from __future__ import annotations

import numpy as np

from voxbench.estimators import Prediction, TaskBatch

SOURCES = ("d2d_full", "d2d_sampled")


class MeanD2D:
    """translation = ``batch.<source>`` (B, 3) float64, keyframe frame, m."""

    context = "voxel"

    def __init__(self, source: str = "d2d_full", name: str | None = None):
        if source not in SOURCES:
            raise ValueError(f"mean_d2d: source must be one of {SOURCES}, got {source!r}")
        self.source = source
        self.name = name or ("mean_d2d" if source == "d2d_full" else "mean_d2d_sampled")

    def predict(self, batch: TaskBatch) -> Prediction:
        return Prediction(translation=np.array(getattr(batch, self.source), dtype=np.float64))


def make_estimator(source: str = "d2d_full", name: str | None = None) -> MeanD2D:
    """The estimator of ``config.toml`` (``source``: ``"d2d_full"`` or ``"d2d_sampled"``)."""
    return MeanD2D(source, name)
