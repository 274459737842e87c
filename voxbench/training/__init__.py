"""Training of the learned baselines: the compact L1 loss, the step schedule, the fit loop and ``voxbench train``.

The loss is the paper's (section 4.2): the mean absolute error of the compact projection
``L U^T (t_pred - t_true)`` (eigen frame of the keyframe voxel, ambiguous axes masked
out), so that a network is never trained on the axes the voxel cannot constrain.

    card = train("baselines/pointnet", "train-set.h5", seed=0, epochs=100)   # voxbench train ...

:func:`fit_translation_network` is the loop shared by translation networks: any
``torch.nn.Module`` mapping ``(points_ref (B, N, 3), points_new (B, N, 3))`` float32
tensors (voxel-local frame, m) to ``(B, 3)`` translations (keyframe frame, m).

By concern: :mod:`~voxbench.training.settings`, :mod:`~voxbench.training.inputs` (frames, augmentation, the
arrays), :mod:`~voxbench.training.loop` (the loss and the fit loop), :mod:`~voxbench.training.cards` (``voxbench train``).
"""

from __future__ import annotations

from voxbench.training.settings import TrainResult, TrainSettings
from voxbench.training.inputs import (
    AUGMENTATIONS,
    INPUT_FRAMES,
    Subset,
    TRAINING_FIELDS,
    augment_tasks,
    augmentation_rotations,
    input_frame_rotations,
    split_validation,
    to_input_frame,
    training_arrays,
)
from voxbench.training.loop import (
    compact_l1_loss,
    deterministic_torch,
    fit_translation_network,
    pick_device,
    step_learning_rate,
)
from voxbench.training.cards import dataset_info, train, write_card

__all__ = [
    "TRAINING_FIELDS",
    "TrainSettings",
    "TrainResult",
    "compact_l1_loss",
    "INPUT_FRAMES",
    "input_frame_rotations",
    "to_input_frame",
    "step_learning_rate",
    "training_arrays",
    "split_validation",
    "pick_device",
    "deterministic_torch",
    "fit_translation_network",
    "dataset_info",
    "write_card",
    "train",
    "Subset",
    "AUGMENTATIONS",
    "augmentation_rotations",
    "augment_tasks",
]
