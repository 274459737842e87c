"""Scene library: procedural objects, the ModelNet40 loader, forest / city / residential scenes and drive trajectories.

>>> import numpy as np
>>> from voxbench.scenes import make_scene, drive_scene, scan_times
>>> scene = make_scene("forest", seed=0)            # ~200k triangles, Scene.path = road centre line
>>> traj = drive_scene(scene, 20.0, rng=np.random.default_rng(0))   # the paper's speeds by default
>>> t0s = scan_times(traj, 10.0)

Every generator is deterministic given its seed and takes its sizes as keyword arguments with
units in their names. The scene registry (:mod:`voxbench.scenes.registry`: :data:`SCENE_FAMILIES`,
:data:`SCENE_GENERATORS`, :func:`make_scene`) maps a scene family to its generator and its keywords' units and ranges.
"""

from __future__ import annotations

from .base import (
    FOLIAGE_CLASS_IDS,
    SEMANTIC_CLASSES,
    SEMANTIC_ID,
    Actor,
    Scene,
    SceneBuilder,
    Trajectory,
    semantic_id,
)
from .city import make_city
from .forest import make_forest
from .modelnet import ModelNet40, ModelNetError, load_off
from .objects import OBJECT_CLASSES, UnknownObjectError, make_object
from .registry import SCENE_FAMILIES, SCENE_GENERATORS, SceneFamily, make_scene, scene_generator, scene_params
from .residential import make_residential
from .trajectories import PAPER_SPEEDS_MPS, drive_along, drive_scene, path_height_fn, scan_times

__all__ = [
    "SEMANTIC_CLASSES",
    "SEMANTIC_ID",
    "FOLIAGE_CLASS_IDS",
    "semantic_id",
    "Actor",
    "Scene",
    "SceneBuilder",
    "Trajectory",
    "OBJECT_CLASSES",
    "UnknownObjectError",
    "make_object",
    "ModelNet40",
    "ModelNetError",
    "load_off",
    "make_forest",
    "make_city",
    "make_residential",
    "SCENE_GENERATORS",
    "SCENE_FAMILIES",
    "SceneFamily",
    "scene_generator",
    "scene_params",
    "make_scene",
    "drive_along",
    "drive_scene",
    "scan_times",
    "path_height_fn",
    "PAPER_SPEEDS_MPS",
]
