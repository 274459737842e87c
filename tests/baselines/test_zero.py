"""The floor estimator: translation 0 and the no-estimator detector |L U^T d2d_full|, on tasks whose answer is known."""

from pathlib import Path

import numpy as np

from voxbench.estimators import TaskBatch, check_estimator, load, synthetic_tasks

ZERO = Path(__file__).resolve().parents[2] / "baselines" / "zero"


def test_zero_predicts_no_translation_and_scores_how_far_d2d_moves_the_voxel_along_its_compact_axes():
    est = load(ZERO)
    U = np.stack([np.eye(3), np.eye(3)[:, [2, 0, 1]]])  # the second voxel's axes: z, x, y
    L = np.array([[True, True, True], [True, False, False]])  # the second is compact along z only
    d2d = np.array([[0.03, -0.04, 0.0], [0.5, 0.2, -0.06]])
    tasks = synthetic_tasks(1, 2, np.random.default_rng(0))
    tasks.update(d2d_full=d2d, U=U, L=L)
    batch = TaskBatch.from_arrays({k: v for k, v in tasks.items()})
    pred = est.predict(batch)
    np.testing.assert_array_equal(pred.translation, 0.0)
    np.testing.assert_allclose(pred.bias_score, [0.05, 0.06], rtol=1e-12)  # |(3, -4, 0)| cm; |z| = 6 cm


def test_zero_passes_the_estimator_checks():
    check_estimator(load(ZERO))
