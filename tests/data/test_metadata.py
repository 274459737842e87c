"""Dataset ids and the metadata record: what is accepted, what is refused and how it is named."""

from __future__ import annotations

import numpy as np
import pytest

from voxbench.data import parse_dataset_id, validate_dataset_id, validate_metadata
from voxbench.data.metadata import canonical_metadata_bytes, class_name_table

from ._helpers import make_metadata


@pytest.mark.parametrize(
    "dataset_id,name,version",
    [
        ("voxbench/forest-mini-v0", "forest-mini", 0),
        ("voxbench/modelnet40-v12", "modelnet40", 12),
        ("voxbench/city_night-hdl64-v3", "city_night-hdl64", 3),
    ],
)
def test_valid_ids_parse_into_name_and_version(dataset_id, name, version):
    assert parse_dataset_id(dataset_id) == (name, version)
    assert validate_dataset_id(dataset_id) == dataset_id


@pytest.mark.parametrize(
    "bad",
    [
        "forest-mini-v0",
        "voxbench/forest-mini",
        "voxbench/Forest-v0",
        "minari/forest-v0",
        "voxbench/forest-v01",
        "voxbench//forest-v0",
        "voxbench/forest mini-v0",
        "voxbench/forest--mini-v0",
        "voxbench/-v0",
        "voxbench/a/b-v0",
        "voxbench/forest-v0 ",
        "",
        None,
        3,
    ],
)
def test_invalid_ids_are_refused_naming_the_id(bad):
    with pytest.raises(ValueError, match=r"invalid dataset id " + __import__("re").escape(repr(bad))):
        validate_dataset_id(bad)


def test_metadata_checks_name_the_key():
    assert validate_metadata(make_metadata())["seed"] == 7
    for key, value in [
        ("seed", -1),
        ("seed", 1.5),
        ("points_per_voxel", 0),
        ("bias_threshold_m", float("nan")),
        ("family", ""),
        ("sensor", 3),
        ("class_names", [1, 2]),
        ("dropped", {"x": -1}),
    ]:
        with pytest.raises(ValueError, match=f"key '{key}'"):
            validate_metadata(make_metadata(**{key: value}))
    with pytest.raises(ValueError, match=r"format_version is 1, this voxbench reads \[2, 3\]"):
        validate_metadata(make_metadata(format_version=1))
    with pytest.raises(ValueError, match=r"missing keys \['format_version', 'voxbench_version', 'counts'"):
        validate_metadata(make_metadata(), complete=True)


def test_numpy_values_normalise_to_json_and_canonical_bytes_ignore_provenance():
    meta = validate_metadata(
        make_metadata(
            seed=np.int64(7), bias_threshold_m=np.float32(0.25), grid={"edge_m": np.float64(2.0), "shape": (1, 2)}
        )
    )
    assert meta["seed"] == 7 and type(meta["seed"]) is int and meta["bias_threshold_m"] == 0.25
    assert meta["grid"] == {"edge_m": 2.0, "shape": [1, 2]}
    a = canonical_metadata_bytes(make_metadata(created="x", provenance={"host": "a"}))
    assert a == canonical_metadata_bytes(make_metadata(created="y"))
    assert a.startswith(b'{"bias_threshold_m":0.05,"class_names":')


def test_class_name_table_from_list_or_dict():
    assert class_name_table({"class_names": ["a", "b"]}) == {0: "a", 1: "b"}
    assert class_name_table({"class_names": {"3": "tree"}}) == {3: "tree"}
    assert class_name_table({}) is None
