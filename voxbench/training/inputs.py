"""What a network is trained on: the training fields, the input frames (voxel-local or sensor-aligned), the
augmentations (yaw and mirror rotations), the arrays read from a split, the validation hold-out and
:class:`Subset` (a split restricted to some tasks).
"""

from __future__ import annotations

import numpy as np


#: The fields a translation network is trained on (visible points + the truth and the compact frame).
TRAINING_FIELDS = ("points_ref", "points_new", "U", "L", "t_true", "d2d_full")


AUGMENTATIONS = ("none", "yaw", "yaw-mirror", "mirror")
# The frame a network sees a task in: "voxel" (voxel-local, the keyframe's axes) or
# "sensor-aligned" (turned about the vertical so that x points from the keyframe sensor to the
# voxel's keyframe mean: where the sensor stands, hence which side is in shadow, is the same for
# every task).
INPUT_FRAMES = ("voxel", "sensor-aligned")


def input_frame_rotations(mean_ref: np.ndarray, frame: str) -> np.ndarray:
    """(B, 3, 3) float64 rotations R taking keyframe-frame vectors into ``frame`` (``v_frame = R v``).

    mean_ref: (B, 3) voxel means in the keyframe sensor frame, m. ``"voxel"``: identity;
    ``"sensor-aligned"``: a turn about z by minus the mean's azimuth (a voxel straight
    above or below the sensor, with no azimuth, is left as it is).
    """
    if frame not in INPUT_FRAMES:
        raise ValueError(f"input frame must be one of {INPUT_FRAMES}, got {frame!r}")
    mean_ref = np.asarray(mean_ref, dtype=np.float64)
    R = np.broadcast_to(np.eye(3), (len(mean_ref), 3, 3)).copy()
    if frame == "sensor-aligned":
        az = np.arctan2(mean_ref[:, 1], mean_ref[:, 0])
        c, s = np.cos(az), np.sin(az)
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, s, -s, c
    return R


def to_input_frame(arrays: dict, R: np.ndarray) -> dict:
    """Training arrays (points (B, N, 3), t_true / d2d_full (B, 3), U (B, 3, 3)) turned by R (B, 3, 3);
    other fields as they are. The compact error of a prediction turned alike is unchanged."""
    out = dict(arrays)
    for k, v in arrays.items():
        if k.startswith("points_"):
            out[k] = np.einsum("bij,bnj->bni", R, v).astype(v.dtype)
        elif k in ("t_true", "d2d_full", "d2d_sampled"):
            out[k] = np.einsum("bij,bj->bi", R, v)
        elif k == "U":
            out[k] = R @ v
    return out


def augmentation_rotations(n: int, kind: str, rng: np.random.Generator) -> np.ndarray:
    """(n, 3, 3) float32 random orthogonal maps for ``TrainSettings.augment``: turns about z by
    U(-pi, pi) (``"yaw"``), each followed by ``y -> -y`` with probability 1/2 (``"yaw-mirror"``),
    or that mirror alone (``"mirror"``: the augmentation that keeps a ``"sensor-aligned"`` frame)."""
    yaw = rng.uniform(-np.pi, np.pi, n)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((n, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    if kind == "mirror":
        R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    if kind in ("yaw-mirror", "mirror"):
        R[:, 1, :] *= np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    return R.astype(np.float32)


def augment_tasks(R, points_ref, points_new, t_true, U):
    """Apply per-task maps R (B, 3, 3) to a training batch (tensors): points (B, N, 3) -> p R^T,
    t_true (B, 3) -> R t, U (B, 3, 3) -> R U. The compact error ``L U^T (pred - t)`` of a
    prediction mapped the same way is unchanged, so the loss means the same thing."""
    import torch

    rot = lambda p: torch.einsum("bij,bnj->bni", R, p)  # noqa: E731
    return rot(points_ref), rot(points_new), torch.einsum("bij,bj->bi", R, t_true), torch.matmul(R, U)


def training_arrays(split, index=None, fields=TRAINING_FIELDS) -> dict[str, np.ndarray]:
    """The arrays a translation network trains on, read from a split (``split.arrays(fields, index)``).

    Returns points_ref, points_new (T, N, 3) float32; U (T, 3, 3), t_true, d2d_full (T, 3)
    float64; L (T, 3) bool. Raises ValueError naming the split when a field is missing.
    """
    try:
        arrays = split.arrays(list(fields), index)
    except (KeyError, ValueError) as e:
        raise ValueError(f"training_arrays: cannot read {list(fields)} from split {split!r}: {e}") from e
    missing = [f for f in fields if f not in arrays]
    if missing:
        raise ValueError(f"training_arrays: split {split!r} has no fields {missing}")
    return {k: np.asarray(arrays[k]) for k in fields}


def split_validation(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random (train, val) index arrays (ascending) holding out ``round(val_fraction * n)`` of ``n`` tasks (at least 1 when the fraction is > 0)."""
    n_val = 0 if val_fraction <= 0 else min(n - 1, max(1, int(round(val_fraction * n))))
    perm = rng.permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


class Subset:
    """The tasks ``index`` of a split, as a split: ``len()``, ``arrays(fields, index)``, ``batch(index)``,
    ``truth(index)`` (indices relative to the subset). Used to hold out a validation part of a train split.

    split: a ``VoxelSplit`` (or another Subset); index: (n,) int task indices of ``split``.
    """

    def __init__(self, split, index):
        self.split = split
        self.index = np.asarray(index, dtype=np.int64)
        self.dataset = getattr(split, "dataset", None)
        self.name = f"{getattr(split, 'name', 'split')}[{len(self.index)} tasks]"

    def __len__(self) -> int:
        return len(self.index)

    def _rows(self, index):
        return self.index if index is None else self.index[np.asarray(index) if not isinstance(index, slice) else index]

    def arrays(self, fields=None, index=None) -> dict:
        return self.split.arrays(fields, self._rows(index))

    def batch(self, index=None):
        return self.split.batch(self._rows(index))

    def truth(self, index=None) -> dict:
        return self.split.truth(self._rows(index))

    def __repr__(self) -> str:
        return f"Subset({self.split!r}, {len(self.index)} tasks)"
