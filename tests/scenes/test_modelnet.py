"""Tests of the ModelNet40 OFF reader and dataset: known meshes written to tmp_path."""

from pathlib import Path

import numpy as np
import pytest

from voxbench.scenes.modelnet import ModelNet40, ModelNetError, load_off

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
    assert [(c, p.name) for c, p in ds.items] == [("bottle", "bottle_0001.off"), ("chair", "chair_0001.off"), ("chair", "chair_0002.off")]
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
