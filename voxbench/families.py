"""The dataset families: one record per ``dataset.family`` of a recipe, read by the recipes, the tasks and generate.

A :class:`Family` says everything that differs between families outside their builders: the recipe sections the
family reads (what its definition digest covers, and which sections are checked), whether its units are scan pairs
with a frames table, whether its shards follow the sequences, what the dataset metadata records of its grid and
sensor, and where its unit builder and its own metadata fields are.

The records live here, at the recipes layer (``voxbench.recipes`` reads them as it validates a recipe), but the
builders live in ``voxbench.tasks``, a layer below that imports the recipes: a record cannot import them. It names
them instead, as ``"module:function"`` paths into ``voxbench.tasks``, and the tasks package resolves them
(``voxbench.tasks.family_builder`` and ``family_metadata``, by importlib): the registry stays data, every import
goes one way, and a family is added by adding one record here and its module in ``voxbench/tasks/``
(``tests/test_families.py`` checks that every path names a function).

``voxbench.scenes.registry`` (``SCENE_FAMILIES``) is another registry: the scene generators a scene recipe names.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Family:
    """One dataset family.

    name: the recipe's ``dataset.family``.
    sections: the recipe sections its builder reads (``Recipe.as_dict(used_only=True)``, the definition digest);
        a section listed here is also checked at load (``source`` the KITTI folder's sequences, ``scene`` the
        generator's parameters, ``sensor`` the preset and its overrides).
    builder: ``"module:function"`` of its unit builder, ``(recipe, split, index) -> voxbench.tasks.Unit``.
    metadata: ``"module:function"`` of ``recipe -> dict``, the dataset metadata fields of its own (class names,
        what a source folder records).
    frames: its units are scan pairs with a frames table (one row per pair), and its tasks are the voxels of the
        recipe's ``[grid]``, which the metadata records (otherwise: ``{"kind": "object-box"}``, one box per task).
    sequence_shards: its units are numbered in sequences of ``scene.frames_per_sequence`` pairs, each sequence one
        scene: a shard ends where a sequence ends and a worker keeps the sequence it has built.
    """

    name: str
    sections: tuple[str, ...]
    builder: str
    metadata: str
    frames: bool = False
    sequence_shards: bool = False

    @property
    def simulated_sensor(self) -> bool:
        """Whether its scans come from the simulated sensor of the recipe's ``[sensor]`` (the metadata records it)."""
        return "sensor" in self.sections


FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        Family(
            "modelnet-uniform",
            ("dataset", "splits", "objects", "motion"),
            builder="voxbench.tasks.objects:build_uniform_unit",
            metadata="voxbench.tasks.objects:object_metadata",
        ),
        Family(
            "modelnet-lidar",
            ("dataset", "splits", "objects", "motion", "sensor", "grid"),
            builder="voxbench.tasks.objects:build_lidar_object_unit",
            metadata="voxbench.tasks.objects:object_metadata",
        ),
        Family(
            "scene",
            ("dataset", "splits", "scene", "sensor", "perturbation", "grid"),
            builder="voxbench.tasks.scenes:build_scene_unit",
            metadata="voxbench.tasks.scenes:scene_metadata",
            frames=True,
            sequence_shards=True,
        ),
        Family(
            "kitti",
            ("dataset", "splits", "source", "perturbation", "grid"),
            builder="voxbench.tasks.kitti:build_kitti_unit",
            metadata="voxbench.tasks.kitti:kitti_metadata",
            frames=True,
        ),
    )
}


def family(name: str) -> Family:
    """The record of family ``name``; ValueError naming the known ones for another name."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(f"unknown dataset family {name!r}; expected one of {tuple(FAMILIES)}") from None
