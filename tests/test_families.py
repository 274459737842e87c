"""The dataset families' registry (voxbench.families): every record names a builder and a metadata function that
the tasks package resolves, reads only sections a recipe has, and is what the recipes, the tasks and generate use."""

import inspect

import pytest

from voxbench import tasks
from voxbench.families import FAMILIES, family
from voxbench.recipes import _SECTIONS


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_every_family_names_functions_the_tasks_package_resolves(name):
    record = family(name)
    assert record.name == name and set(record.sections) <= set(_SECTIONS)
    assert {"dataset", "splits"} <= set(record.sections)
    builder = tasks.family_builder(name)
    assert callable(builder) and list(inspect.signature(builder).parameters)[:3] == ["recipe", "split", "index"]
    assert builder.__module__.startswith("voxbench.tasks.")  # the builders live in the tasks package
    assert callable(tasks._resolve(record.metadata))


def test_the_frame_families_are_the_scan_pair_families():
    assert {n for n, f in FAMILIES.items() if f.frames} == {"scene", "kitti"}
    assert {n for n, f in FAMILIES.items() if f.sequence_shards} == {"scene"}
    assert {n for n, f in FAMILIES.items() if f.simulated_sensor} == {"modelnet-lidar", "scene"}


def test_an_unknown_family_is_named():
    with pytest.raises(ValueError, match="unknown dataset family 'lidar'.*modelnet-uniform"):
        family("lidar")
