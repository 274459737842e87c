"""Tests of the ModelNet40 OFF reader and dataset: known meshes written to tmp_path."""

import hashlib
from pathlib import Path

import numpy as np
import pytest

from voxbench.scenes.modelnet import ModelNet40, ModelNetError, benchmark_splits, holdout_mask, load_off

CUBE_QUADS = """OFF
# a unit cube made of quads
8 6 0

0 0 0
1 0 0
1 1 0
0 1 0
0 0 1
1 0 1
1 1 1
0 1 1
4 0 3 2 1
4 4 5 6 7
4 0 1 5 4
4 1 2 6 5
4 2 3 7 6
4 3 0 4 7
"""

TETRA_FUSED = "OFF4 4 0\n0 0 0\n2 0 0\n0 2 0\n0 0 2\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_quads_are_fan_triangulated_into_a_closed_unit_cube(tmp_path):
    m = load_off(write(tmp_path, "cube.off", CUBE_QUADS))
    assert m.vertices.shape == (8, 3) and m.faces.shape == (12, 3)
    assert np.allclose(m.bounds, [[0, 0, 0], [1, 1, 1]])
    assert m.is_watertight and abs(m.volume - 1.0) < 1e-12
    # the first quad 0 3 2 1 becomes the fan (0 3 2), (0 2 1)
    assert m.faces[:2].tolist() == [[0, 3, 2], [0, 2, 1]]


def test_malformed_modelnet_header_with_fused_counts_is_read(tmp_path):
    m = load_off(write(tmp_path, "tetra.off", TETRA_FUSED))
    assert len(m.vertices) == 4 and len(m.faces) == 4
    assert abs(abs(m.volume) - 8 / 6) < 1e-12  # tetrahedron with legs 2: 2*2*2/6


def test_mixed_polygon_sizes_keep_file_order_and_extra_colour_values(tmp_path):
    text = "OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1 255 0 0\n4 0 1 2 3 9 9 9\n3 0 1 4\n"
    m = load_off(write(tmp_path, "mixed.off", text))
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 4]]
    assert np.allclose(m.vertices[4], [0.5, 0.5, 1])


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("", "empty"),
        ("PLY\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "missing OFF header"),
        ("OFF\n3 two 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "bad counts"),
        ("OFF\n0 1 0\n3 0 1 2\n", "bad counts"),
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n", "truncated"),
        ("OFF\n3 1 0\n0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n", "non-numeric vertex 1 on line 4"),
        ("OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n", "vertex 1 (line 4) has 2 values"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "references vertex 7, out of range for 3 vertices"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "references vertex -1"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n", "bad face 0 on line 6"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 a 2\n", "non-numeric face 0"),
        ("OFF\n3 1 0\n0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n", "non-finite vertex 1"),
    ],
)
def test_broken_files_raise_an_error_naming_the_file_and_the_fault(tmp_path, text, fragment):
    p = write(tmp_path, "broken_0001.off", text)
    with pytest.raises(ModelNetError) as e:
        load_off(p)
    assert str(p) in str(e.value) and fragment in str(e.value)


def test_missing_file_is_a_modelnet_error_naming_it(tmp_path):
    with pytest.raises(ModelNetError, match="nothere.off"):
        load_off(tmp_path / "nothere.off")


def make_tree(root: Path) -> None:
    for cls, n_train, n_test in (("chair", 2, 1), ("bottle", 1, 1)):
        for split, n in (("train", n_train), ("test", n_test)):
            d = root / cls / split
            d.mkdir(parents=True)
            for k in range(n):
                (d / f"{cls}_{k + 1:04d}.off").write_text(TETRA_FUSED if k % 2 else CUBE_QUADS)


def test_dataset_lists_classes_and_items_and_loads_normalised_meshes(tmp_path):
    root = tmp_path / "ModelNet40"
    make_tree(root)
    ds = ModelNet40(root, "train")
    assert ds.classes == ("bottle", "chair") and len(ds) == 3
    assert [(c, p.name) for c, p in ds.items] == [
        ("bottle", "bottle_0001.off"),
        ("chair", "chair_0001.off"),
        ("chair", "chair_0002.off"),
    ]
    mesh, cls = ds.load(1)
    assert cls == "chair"
    # the unit cube, centred: corners at distance sqrt(3)/2 scaled to 1
    assert np.allclose(mesh.bounds, [[-1 / np.sqrt(3)] * 3, [1 / np.sqrt(3)] * 3])
    assert np.isclose(np.linalg.norm(mesh.vertices, axis=1).max(), 1.0)
    tetra, _ = ds.load(2)
    assert np.allclose(tetra.bounds.mean(axis=0), 0) and np.isclose(np.linalg.norm(tetra.vertices, axis=1).max(), 1.0)
    assert len(ModelNet40(tmp_path, "test", classes=["chair"])) == 1  # the parent folder works too


def test_dataset_errors_name_the_root_and_what_is_missing(tmp_path):
    with pytest.raises(ModelNetError, match="does not exist"):
        ModelNet40(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelNetError, match="is empty"):
        ModelNet40(tmp_path / "empty")
    make_tree(tmp_path / "mn")
    with pytest.raises(ModelNetError, match="no class sofa.*available: bottle, chair"):
        ModelNet40(tmp_path / "mn", classes=["sofa"])
    with pytest.raises(ModelNetError, match="unknown ModelNet40 split"):
        ModelNet40(tmp_path / "mn", "val")
    with pytest.raises(IndexError):
        ModelNet40(tmp_path / "mn").load(3)


def prism_off(n: int) -> str:
    """OFF text of a prism over a regular n-gon: 2n vertices, so the vertex count names the file."""
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    v = np.concatenate([np.c_[ring, np.zeros(n)], np.c_[ring, np.ones(n)]])
    faces = [[n, *range(n - 1, -1, -1)], [n, *range(n, 2 * n)]]
    faces += [[4, k, (k + 1) % n, n + (k + 1) % n, n + k] for k in range(n)]
    lines = (
        ["OFF", f"{2 * n} {len(faces)} 0"] + [" ".join(map(str, r)) for r in v] + [" ".join(map(str, f)) for f in faces]
    )
    return "\n".join(lines) + "\n"


def write_tree(root: Path, layout: dict) -> dict:
    """Write ``{class: {folder: n_files}}`` of distinct prisms under root; returns {(class, folder): [Path]}."""
    paths, sides = {}, 3
    for cls, folders in layout.items():
        for folder, n in folders.items():
            d = root / cls / folder
            d.mkdir(parents=True)
            for k in range(n):
                p = d / f"{cls}_{k + 1:04d}.off"
                p.write_text(prism_off(sides))
                sides += 1
                paths.setdefault((cls, folder), []).append(p)
    return paths


def test_missing_split_folder_is_named_with_the_root_and_the_class_not_called_empty(tmp_path):
    root = tmp_path / "mn"
    write_tree(root, {"bottle": {"train": 2, "test": 1}, "chair": {"train": 2}})
    assert len(ModelNet40(root, "train")) == 4  # train/ is complete: no error
    with pytest.raises(ModelNetError) as e:
        ModelNet40(root, "test")
    msg = str(e.value)
    assert (
        msg
        == f"ModelNet40 root {root}: class folder(s) without a test/ folder: chair (expected {root}/<class>/test/*.off)"
    )


def test_no_class_with_a_train_folder_is_named_not_called_empty(tmp_path):
    root = tmp_path / "mn"
    write_tree(root, {"bottle": {"test": 1}, "chair": {"test": 1}})
    with pytest.raises(ModelNetError) as e:
        ModelNet40(root, "train")
    assert f"{root}: no class folder has a train/ folder: bottle, chair" in str(e.value) and "is empty" not in str(
        e.value
    )
    (tmp_path / "loose").mkdir()
    (tmp_path / "loose" / "notes").mkdir()
    with pytest.raises(ModelNetError, match="has no class folder"):
        ModelNet40(tmp_path / "loose")


def test_a_split_folder_without_off_files_is_named(tmp_path):
    root = tmp_path / "mn"
    write_tree(root, {"bottle": {"train": 2}, "chair": {"train": 1}})
    (root / "bottle" / "test").mkdir()
    (root / "chair" / "test").mkdir()
    (root / "chair" / "test" / "chair_0001.off").write_text(prism_off(5))
    with pytest.raises(ModelNetError, match=r"no \.off files in the test/ folder of class\(es\) bottle"):
        ModelNet40(root, "test")


def _items(cls: str, n: int) -> list:
    return [(cls, Path("/anywhere") / cls / "train" / f"{cls}_{k:04d}.off") for k in range(1, n + 1)]


def test_holdout_takes_the_rounded_share_of_each_class_with_the_smallest_path_hashes():
    items = _items("chair", 20) + _items("bottle", 3)
    held = holdout_mask(items, 0.1)
    # chair: round(0.1 * 20) = 2 held out; bottle: round(0.3) = 0, raised to 1
    assert held[:20].sum() == 2 and held[20:].sum() == 1
    digest = [hashlib.sha256(f"{c}/{p.name}".encode()).hexdigest() for c, p in items]
    chair_smallest = sorted(range(20), key=lambda k: digest[k])[:2]
    assert sorted(np.flatnonzero(held[:20]).tolist()) == sorted(chair_smallest)
    assert np.flatnonzero(held[20:]).tolist() == [min(range(3), key=lambda k: digest[20 + k])]
    # at most n - 1 held out: a 2-mesh class at fraction 0.5 keeps one for train
    assert holdout_mask(_items("cup", 2), 0.5).tolist().count(True) == 1


def test_holdout_ignores_item_order_and_root_and_adding_a_file_moves_at_most_one_other():
    items = _items("chair", 30)
    held = holdout_mask(items, 0.2)
    order = np.random.default_rng(0).permutation(30)
    moved = [(c, Path("/elsewhere") / p.name) for c, p in (items[k] for k in order)]
    assert np.array_equal(holdout_mask(moved, 0.2), held[order])
    grown = holdout_mask(_items("chair", 31), 0.2)  # round(6.2) = 6 held out, as before
    changed = np.flatnonzero(grown[:30] != held)
    assert len(changed) <= 1


def test_holdout_refuses_a_class_with_a_single_mesh_naming_it_and_a_bad_fraction():
    with pytest.raises(ModelNetError, match=r"/anywhere/cup/train: class 'cup' has only 1 mesh"):
        holdout_mask(_items("chair", 4) + _items("cup", 1), 0.1)
    with pytest.raises(ModelNetError, match=r"val fraction must be in \(0, 0.5\], got 0.6"):
        holdout_mask(_items("chair", 4), 0.6)


def test_benchmark_splits_train_and_val_partition_train_and_test_is_test(tmp_path):
    root = tmp_path / "ModelNet40"
    paths = write_tree(root, {"bottle": {"train": 4, "test": 2}, "chair": {"train": 10, "test": 3}})
    splits = benchmark_splits(tmp_path, val_fraction=0.2)  # the parent folder works too
    files = {name: {p for _, p in ds.items} for name, ds in splits.items()}
    assert not files["train"] & files["val"] and not files["train"] & files["test"] and not files["val"] & files["test"]
    assert files["train"] | files["val"] == set(paths["bottle", "train"] + paths["chair", "train"])
    assert files["test"] == set(paths["bottle", "test"] + paths["chair", "test"])
    # bottle: round(0.8) = 1 of 4 held out, chair: round(2.0) = 2 of 10
    assert [c for c, _ in splits["val"].items] == ["bottle", "chair", "chair"]
    assert all(ds.classes == ("bottle", "chair") for ds in splits.values())
    assert splits["val"].folder == "train" and "split='val' (from train/)" in repr(splits["val"])
    mesh, cls = splits["val"].load(0)
    assert cls == "bottle" and np.isclose(np.linalg.norm(mesh.vertices, axis=1).max(), 1.0)


def test_benchmark_splits_name_a_class_missing_from_test_or_too_small_for_val(tmp_path):
    write_tree(tmp_path / "a", {"bottle": {"train": 3, "test": 1}, "chair": {"train": 3}})
    with pytest.raises(ModelNetError, match=r"a: class folder\(s\) without a test/ folder: chair"):
        benchmark_splits(tmp_path / "a")
    write_tree(tmp_path / "b", {"bottle": {"train": 3, "test": 1}, "chair": {"train": 1, "test": 1}})
    with pytest.raises(ModelNetError, match=r"chair/train: class 'chair' has only 1 mesh"):
        benchmark_splits(tmp_path / "b")
