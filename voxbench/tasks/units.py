"""What every family's builder shares: the :class:`Unit`, its random streams, the per-voxel means and the truth fields.

A unit's random numbers come from ``SeedSequence(recipe seed, spawn_key=(split, stream, index))``
(:func:`unit_rng`), one stream per use, so that a draw added in one place shifts no other. Also here: the
recipe's simulated sensor (:func:`recipe_sensor`), the derived truth fields (:func:`fill_labels`), the cast to
the schema (:func:`finish_tasks`) and the concatenation of a shard's units (:func:`concatenate_units`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from voxbench import d2d
from voxbench.data.schema import TASK_FIELDS, FRAME_FIELDS
from voxbench.recipes import Recipe

SPLIT_KEYS = {"train": 0, "val": 1, "test": 2}
# Stream ids inside a unit's SeedSequence, so that adding a draw in one place never
# shifts the random numbers of another.
_SCENE_STREAM, _TRAJECTORY_STREAM, _SCAN_STREAM, _UNIT_STREAM = 0, 1, 2, 3


@dataclass
class Unit:
    """The tasks of one unit. ``frames`` is None for object families.

    tasks: field name -> (B, ...) array, one entry per field of ``TASK_FIELDS``.
    frames: field name -> (1, ...) array per field of ``FRAME_FIELDS``, or None.
    dropped: reason -> number of candidate tasks (voxels or objects) dropped.
    """

    tasks: dict
    frames: dict | None
    dropped: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.tasks["t_true"])


def unit_rng(recipe: Recipe, split: str, index: int, stream: int = _UNIT_STREAM) -> np.random.Generator:
    """The Generator of one unit (or of one shared resource, e.g. a sequence's scene)."""
    ss = np.random.SeedSequence(recipe.dataset.seed, spawn_key=(SPLIT_KEYS[split], stream, int(index)))
    return np.random.default_rng(ss)


# --------------------------------------------------------------------------------------
# Sampling and statistics shared by all families
# --------------------------------------------------------------------------------------


def grouped_mean(values: np.ndarray, voxel_of: np.ndarray, n_voxels: int) -> np.ndarray:
    """Mean of ``values`` (P,) per voxel (-1 ignored) -> (V,) float64, NaN where empty."""
    ok = voxel_of >= 0
    s = np.bincount(voxel_of[ok], weights=values[ok].astype(np.float64), minlength=n_voxels)
    c = np.bincount(voxel_of[ok], minlength=n_voxels)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s / c


def dominant_label(labels: np.ndarray, voxel_of: np.ndarray, n_voxels: int, n_labels: int) -> np.ndarray:
    """Most frequent label per voxel -> (V,) int64 (ties to the smaller id)."""
    ok = voxel_of >= 0
    table = np.bincount(voxel_of[ok] * n_labels + labels[ok].astype(np.int64), minlength=n_voxels * n_labels)
    return table.reshape(n_voxels, n_labels).argmax(axis=1)


def surface_keys(triangle: np.ndarray, actor: np.ndarray) -> np.ndarray:
    """An int64 key per return naming the surface hit: the triangle, of the static mesh or of an actor."""
    return (actor.astype(np.int64) + 1) << 40 | triangle.astype(np.int64)


def fill_labels(tasks: dict, threshold_m: float) -> None:
    """Compute the derived truth fields in place: errors (full and compact) and the bias label."""
    U, L, t = tasks["U"], tasks["L"], tasks["t_true"]
    tasks["err_full"] = tasks["d2d_full"] - t
    tasks["err_sampled"] = tasks["d2d_sampled"] - t
    tasks["err_full_compact"] = d2d.compact(tasks["err_full"], U, L)
    tasks["err_sampled_compact"] = d2d.compact(tasks["err_sampled"], U, L)
    tasks["bias_label"] = d2d.bias_label(tasks["d2d_full"], t, U, L, threshold_m)


def finish_tasks(values: dict, n_tasks: int, n_points: int) -> dict:
    """Cast ``values`` to the schema's dtypes and check every field is present."""
    out = {}
    for f in TASK_FIELDS:
        if f.name not in values:
            raise KeyError(f"task builder did not set field {f.name!r}")
        a = np.asarray(values[f.name]).astype(f.dtype, copy=False)
        out[f.name] = a.reshape((n_tasks, *f.concrete_shape(n_points)))
    return out


def empty_unit(n_points: int, with_frames: bool, dropped: dict) -> Unit:
    """A unit with no task (everything dropped)."""
    from voxbench.data.schema import empty_tasks

    frames = (
        {f.name: np.zeros((0, *f.concrete_shape(n_points)), f.dtype) for f in FRAME_FIELDS} if with_frames else None
    )
    return Unit(empty_tasks(0, n_points), frames, dropped)


@lru_cache(maxsize=2)
def _sensor(recipe_text: str, preset: str, overrides_items: tuple):
    from voxbench.sim.sensors import LidarModel

    return LidarModel.preset(preset, **dict(overrides_items))


def recipe_sensor(recipe: Recipe):
    """The recipe's LidarModel (cached per recipe)."""
    return _sensor(recipe.text, recipe.sensor.preset, tuple(sorted(recipe.sensor.overrides.items())))


def concatenate_units(units: list[Unit], n_points: int, with_frames: bool) -> Unit:
    """Concatenate units into one shard; ``frame`` becomes the shard-local frame index
    (scene family) or the shard-local task index (object families)."""
    tasks = {f.name: np.concatenate([u.tasks[f.name] for u in units]) for f in TASK_FIELDS}
    if with_frames:
        frame_ids = np.concatenate([np.full(len(u), i, dtype=np.int32) for i, u in enumerate(units)])
        frames = {f.name: np.concatenate([u.frames[f.name] for u in units]) for f in FRAME_FIELDS}
    else:
        frame_ids = np.arange(len(tasks["t_true"]), dtype=np.int32)
        frames = None
    tasks["frame"] = frame_ids
    dropped: dict[str, int] = {}
    for u in units:
        for reason, count in u.dropped.items():
            dropped[reason] = dropped.get(reason, 0) + count
    return Unit(tasks, frames, dropped)
