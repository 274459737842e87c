"""Prior baseline: predicts the training set's mean translation for every voxel, ignoring the points.

A floor for learned estimators: an estimator that beats D2D only by learning the
distribution of ``t_true`` (the initial-estimate perturbation) does no better than this.
``fit`` computes the mean ``t_true`` of the train split; ``save`` writes it to ``prior.json``,
which :func:`make_estimator` reads back.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from voxbench.estimators import Prediction, TaskBatch

FOLDER = Path(__file__).resolve().parent
STATE_FILE = "prior.json"


class Prior:
    """translation = the mean ``t_true`` of the train split (3,), broadcast to (B, 3), keyframe frame, m."""

    context = "voxel"
    name = "prior"

    def __init__(self, mean_translation_m=None, card: dict | None = None):
        self.mean_translation_m = (
            None if mean_translation_m is None else np.asarray(mean_translation_m, dtype=np.float64)
        )
        if self.mean_translation_m is not None and self.mean_translation_m.shape != (3,):
            raise ValueError(f"prior: mean_translation_m must have shape (3,), got {self.mean_translation_m.shape}")
        self.card = card or {}

    def fit(self, train, *, seed: int = 0, **_ignored) -> dict:
        """Mean of the train split's ``t_true`` (read in blocks of 65536 tasks); returns the card."""
        n = len(train)
        if n == 0:
            raise ValueError(f"prior: split {train!r} has no tasks")
        total = np.zeros(3)
        for s in range(0, n, 65536):
            total += np.asarray(
                train.arrays(["t_true"], np.arange(s, min(s + 65536, n)))["t_true"], dtype=np.float64
            ).sum(axis=0)
        self.mean_translation_m = total / n
        self.card = {
            "estimator": self.name,
            "seed": int(seed),
            "train_tasks": n,
            "mean_translation_m": self.mean_translation_m.tolist(),
        }
        return self.card

    def save(self, folder=None, *, card: dict | None = None) -> list[Path]:
        """Write ``prior.json`` (the mean and the card) in ``folder`` (default: this baseline's folder)."""
        if self.mean_translation_m is None:
            raise ValueError("prior: not fitted, nothing to save")
        path = (Path(folder) if folder is not None else FOLDER) / STATE_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        self.card = {**self.card, **(card or {}), "mean_translation_m": self.mean_translation_m.tolist()}
        path.write_text(json.dumps(self.card, indent=2, default=str) + "\n")
        return [path]

    def predict(self, batch: TaskBatch) -> Prediction:
        if self.mean_translation_m is None:
            raise ValueError(
                "prior: not fitted; call fit(train_split, seed=...) or train it with `voxbench train baselines/prior`"
            )
        return Prediction(translation=np.broadcast_to(self.mean_translation_m, (len(batch), 3)).copy())


def make_estimator(state: str = STATE_FILE) -> Prior:
    """A prior read from ``state`` (relative to this folder) when it exists, else an unfitted one."""
    path = Path(state) if Path(state).is_absolute() else FOLDER / state
    if path.is_file():
        card = json.loads(path.read_text())
        return Prior(card["mean_translation_m"], card)
    return Prior()
