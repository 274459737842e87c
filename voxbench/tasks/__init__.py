"""Per-voxel registration tasks built from scans: the benchmark's definition in one place.

A *unit* is the smallest deterministic piece of a dataset: one object task for the
ModelNet40-style families, one scan pair (all its voxels) for the scene family. Its
random numbers come from ``SeedSequence(recipe seed, spawn_key=(split, stream, index))``,
one stream per use (a scene's layout, its trajectory, each scan's noise, a pair's
perturbations, the sampling), so a dataset is the same whatever the number of workers or the
order units are built in, and a draw added in one place shifts no other.

The package, one module a concern: :mod:`~voxbench.tasks.units` (the unit, its random streams and the helpers
every family shares), :mod:`~voxbench.tasks.objects` (the object families), :mod:`~voxbench.tasks.scenes` (the
scene family's scan pairs), :mod:`~voxbench.tasks.compensation` (the motion compensation of a sweep),
:mod:`~voxbench.tasks.pairs` (what the scene and kitti families share: the placements and the voxel cut) and
:mod:`~voxbench.tasks.kitti` (the kitti family). Which builder a family uses is its record's in
:mod:`voxbench.families`; :func:`build_unit` resolves it. The names below are the package's API.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import import_module
from typing import Callable

from voxbench.families import family
from voxbench.recipes import Recipe
from voxbench.sampling import sample_per_voxel
from voxbench.tasks.compensation import (
    compensated_points,
    compensation_poses,
    compensation_velocity,
    constant_velocity_twist,
    scan_smear,
)
from voxbench.tasks.kitti import (
    NORMAL_NEIGHBOURS,
    KittiPair,
    build_kitti_unit,
    kitti_metadata,
    kitti_pair,
    kitti_root,
    kitti_sequences,
    local_incidence,
)
from voxbench.tasks.objects import (
    UNIFORM_FULL_FACTOR,
    ObjectScanPair,
    body_smear,
    body_truth,
    build_lidar_object_unit,
    build_uniform_unit,
    draw_object,
    ground_quad,
    object_classes,
    object_metadata,
    object_scene,
    object_source_items,
    sample_surface,
    scan_object_pair,
)
from voxbench.tasks.pairs import (
    PairPlacements,
    VoxelCut,
    cut_voxels,
    empty_pair_unit,
    frame_poses,
    frame_table,
    make_grid,
    pair_frame_table,
    pair_placements,
    perturbed_placement,
    placement_scale,
    random_perturbation,
    translation_at,
)
from voxbench.tasks.scenes import (
    ScanPair,
    build_scene_unit,
    scan_pair,
    scene_and_trajectory,
    scene_metadata,
    sequence_scan,
)
from voxbench.tasks.units import (
    SPLIT_KEYS,
    Unit,
    concatenate_units,
    dominant_label,
    empty_unit,
    fill_labels,
    finish_tasks,
    grouped_mean,
    recipe_sensor,
    surface_keys,
    unit_rng,
)

__all__ = [
    "NORMAL_NEIGHBOURS",
    "SPLIT_KEYS",
    "UNIFORM_FULL_FACTOR",
    "KittiPair",
    "ObjectScanPair",
    "PairPlacements",
    "ScanPair",
    "Unit",
    "VoxelCut",
    "body_smear",
    "body_truth",
    "build_kitti_unit",
    "build_lidar_object_unit",
    "build_scene_unit",
    "build_uniform_unit",
    "build_unit",
    "compensated_points",
    "compensation_poses",
    "compensation_velocity",
    "concatenate_units",
    "constant_velocity_twist",
    "cut_voxels",
    "dominant_label",
    "draw_object",
    "empty_pair_unit",
    "empty_unit",
    "family_builder",
    "family_metadata",
    "fill_labels",
    "finish_tasks",
    "frame_poses",
    "frame_table",
    "ground_quad",
    "grouped_mean",
    "kitti_metadata",
    "kitti_pair",
    "kitti_root",
    "kitti_sequences",
    "local_incidence",
    "make_grid",
    "object_classes",
    "object_metadata",
    "object_scene",
    "object_source_items",
    "pair_frame_table",
    "pair_placements",
    "perturbed_placement",
    "placement_scale",
    "random_perturbation",
    "recipe_sensor",
    "sample_per_voxel",  # voxbench.sampling's, public here as tasks.sample_per_voxel (the per-voxel draws)
    "sample_surface",
    "scan_object_pair",
    "scan_pair",
    "scan_smear",
    "scene_and_trajectory",
    "scene_metadata",
    "sequence_scan",
    "surface_keys",
    "translation_at",
    "unit_rng",
]


@lru_cache(maxsize=None)
def _resolve(path: str) -> Callable:
    """The function a family record names as ``"module:function"`` (:mod:`voxbench.families`)."""
    module, name = path.split(":")
    return getattr(import_module(module), name)


def family_builder(name: str) -> Callable[[Recipe, str, int], Unit]:
    """The unit builder of family ``name``: its record's ``builder``, resolved."""
    return _resolve(family(name).builder)


def family_metadata(recipe: Recipe) -> dict:
    """The dataset metadata fields of the recipe's family's own (its record's ``metadata``, resolved and called)."""
    return _resolve(family(recipe.dataset.family).metadata)(recipe)


def build_unit(recipe: Recipe, split: str, unit_index: int) -> Unit:
    """Build unit ``unit_index`` of ``split`` (deterministic from the recipe's seed)."""
    if split not in SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; expected one of {list(SPLIT_KEYS)}")
    return family_builder(recipe.dataset.family)(recipe, split, unit_index)
