"""voxbench's train, val and test never share an object: procedural meshes by their Generators, folder meshes by file."""

import hashlib

import numpy as np
import pytest

from scenes.test_modelnet import write_tree  # tests/ is on sys.path: the sibling test package's tree writer
from voxbench.recipes import parse_recipe
from voxbench.scenes.modelnet import ModelNetError
from voxbench.tasks import build_unit, draw_object, object_classes, object_source_items, unit_rng

SPLITS = ("train", "val", "test")


def recipe(source: str = "procedural", extra: str = ""):
    """A small object recipe: unit scale and no yaw, so a drawn mesh keeps its source's shape."""
    return parse_recipe(
        f"""
[dataset]
name = "object-splits"
family = "modelnet-uniform"
seed = 7
points_per_voxel = 16
[splits]
train = 8
val = 8
test = 8
[objects]
source = "{source}"
scale_min = [1.0, 1.0, 1.0]
scale_range = [0.0, 0.0, 0.0]
random_yaw = false
{extra}
""",
        path="object-splits.toml",
    )


def test_procedural_meshes_of_train_val_and_test_never_coincide():
    r = recipe()
    hashes = {}
    for split in SPLITS:
        meshes = [draw_object(r, split, unit_rng(r, split, i))[0] for i in range(8)]
        hashes[split] = {hashlib.sha256(np.ascontiguousarray(m.vertices).tobytes()).hexdigest() for m in meshes}
        assert len(hashes[split]) == 8  # and no two units of a split share one
    assert not hashes["train"] & hashes["val"]
    assert not hashes["train"] & hashes["test"]
    assert not hashes["val"] & hashes["test"]


@pytest.fixture
def tree(tmp_path):
    """2 classes: bottle 5 train / 2 test meshes, chair 6 train / 3 test; each file a prism of its own side count."""
    paths = write_tree(tmp_path / "ModelNet40", {"bottle": {"train": 5, "test": 2}, "chair": {"train": 6, "test": 3}})
    return tmp_path, paths


def test_folder_source_splits_share_no_mesh_path_and_cover_the_folders(tree):
    root, paths = tree
    r = recipe(str(root), "modelnet_val_fraction = 0.2")
    items = {s: object_source_items(r, s) for s in SPLITS}
    files = {s: {p for _, p in items[s]} for s in SPLITS}
    assert all(len(files[s]) == len(items[s]) for s in SPLITS)
    assert not files["train"] & files["val"] and not files["train"] & files["test"] and not files["val"] & files["test"]
    assert files["train"] | files["val"] == set(paths["bottle", "train"] + paths["chair", "train"])
    assert files["test"] == set(paths["bottle", "test"] + paths["chair", "test"])
    # val: round(0.2 * 5) = 1 bottle, round(0.2 * 6) = 1 chair; every class in every split
    assert sorted(c for c, _ in items["val"]) == ["bottle", "chair"]
    assert all({c for c, _ in items[s]} == {"bottle", "chair"} for s in SPLITS)


def test_folder_draws_come_from_their_split_with_the_same_class_ids_everywhere(tree):
    root, paths = tree
    r = recipe(str(root), "modelnet_val_fraction = 0.2")
    classes = object_classes(r)
    assert classes == ("bottle", "chair")
    every = [p for ps in paths.values() for p in ps]
    by_vertex_count = {int(p.read_text().splitlines()[1].split()[0]): p for p in every}  # the OFF counts line
    assert len(by_vertex_count) == len(every) == 16  # each file has its own vertex count
    folder_of = {p: (c, folder) for (c, folder), ps in paths.items() for p in ps}
    for split in SPLITS:
        allowed = dict((p, c) for c, p in object_source_items(r, split))
        assert {folder_of[p] for p in allowed} == {(c, "test" if split == "test" else "train") for c in classes}
        drawn = set()
        for i in range(40):
            mesh, class_id = draw_object(r, split, unit_rng(r, split, i))
            path = by_vertex_count[len(mesh.vertices)]
            assert path in allowed, f"{split} drew {path}"
            assert classes[class_id] == allowed[path] == folder_of[path][0]
            drawn.add(path)
        assert len(drawn) >= 2


def test_a_folder_unit_builds_from_each_split(tree):
    root, _ = tree
    r = recipe(str(root))
    for split in SPLITS:
        unit = build_unit(r, split, 0)
        assert len(unit) == 1 and unit.tasks["class_id"][0] in (0, 1)


def test_folder_without_test_or_with_too_few_train_meshes_is_named(tmp_path):
    write_tree(tmp_path / "a", {"bottle": {"train": 3, "test": 1}, "chair": {"train": 3}})
    with pytest.raises(ModelNetError, match=rf"{tmp_path / 'a'}: class folder\(s\) without a test/ folder: chair"):
        object_classes(recipe(str(tmp_path / "a")))
    write_tree(tmp_path / "b", {"bottle": {"test": 1}, "chair": {"test": 1}})
    with pytest.raises(ModelNetError, match="no class folder has a train/ folder: bottle, chair"):
        object_source_items(recipe(str(tmp_path / "b")), "test")
    write_tree(tmp_path / "c", {"bottle": {"train": 3, "test": 1}, "chair": {"train": 1, "test": 1}})
    with pytest.raises(ModelNetError, match="class 'chair' has only 1 mesh"):
        draw_object(recipe(str(tmp_path / "c")), "val", np.random.default_rng(0))


def test_unknown_split_and_procedural_items_are_refused():
    with pytest.raises(ValueError, match="unknown split 'dev'"):
        draw_object(recipe(), "dev", np.random.default_rng(0))
    with pytest.raises(ValueError, match="'procedural'"):
        object_source_items(recipe(), "train")
