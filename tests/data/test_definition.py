"""The definition digest (voxbench.definition): a dataset's identity, apart from the content hash of its bytes."""

import hashlib
import json
import re
from pathlib import Path

import h5py
import pytest

import voxbench.definition as definition
from voxbench.data import DatasetCorruptError, open_dataset, validate_metadata
from voxbench.definition import GENERATOR_VERSION, canonical_definition, definition_digest
from voxbench.recipes import parse_recipe

GENERATORS = Path(__file__).resolve().parents[2] / "generators"

TINY = """
[dataset]
name = "tiny-uniform"
version = 3
family = "modelnet-uniform"
seed = 5
description = "two lines of text"

[splits]
test = 4
"""

# A scene recipe (forest-mini as it was at version 1), kept here: the recipes in generators/ change with their versions.
FOREST = """\
# Forest highway at 11-22 m/s (mini: for tests and the quick start)
[dataset]
name = "forest-mini"
version = 1
family = "scene"
seed = 3
points_per_voxel = 100
bias_threshold_m = 0.05
description = "Forest highway at 11-22 m/s (mini: for tests and the quick start)"

[splits]
# units are scan pairs; a sequence is scene.frames_per_sequence consecutive pairs in one scene
train = 6
val = 2
test = 4
shard_size = 2

[scene]
generator = "forest"
speed_mps = [11.0, 22.0]
frames_per_sequence = 6
frame_stride = 1
params = { length_m = 80.0 }
scan_rate_hz = 10.0
compensation = "ego"  # each return moved by the true sensor motion to its sweep start, as KITTI odometry's scans

[sensor]
preset = "hdl64e"

[perturbation]
# the scan-level initial estimate, where a scan solve starts (frames table: T_perturbation)
translation_sigma_m = [0.2, 0.2, 0.05]
rotation_sigma_deg = [0.1, 0.1, 0.5]
# the residual of a converged solve: the per-voxel tasks are binned there (frames table: T_correction)
residual_translation_sigma_m = [0.02, 0.02, 0.01]
residual_rotation_sigma_deg = [0.02, 0.02, 0.05]

[grid]
kind = "spherical"
fid = 50
elevation_min_deg = -25.0
elevation_max_deg = 3.0
min_range_m = 3.0
min_points = 50
"""


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    for name in ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR"):
        monkeypatch.setenv(name, str(tmp_path / name.lower()))


def test_the_digest_of_a_tiny_recipe_by_hand():
    # the sections a modelnet-uniform dataset reads, every default written out; no description; integral floats as ints
    by_hand = {
        "generator_version": 2,
        "recipe": {
            "dataset": {
                "name": "tiny-uniform",
                "version": 3,
                "family": "modelnet-uniform",
                "seed": 5,
                "points_per_voxel": 100,
                "bias_threshold_m": 0.05,
            },
            "splits": {"train": 0, "val": 0, "test": 4, "shard_size": 64},
            "objects": {
                "source": "procedural",
                "classes": [],
                "modelnet_val_fraction": 0.1,
                "scale_min": [0.3, 0.3, 1],
                "scale_range": [2, 2, 5],
                "random_yaw": True,
                "random_tilt_deg": 0,
            },
            "motion": {
                "translation_sigma_m": [0.3, 0.3, 0.3],
                "velocity_sigma_mps": [10, 10, 0.3],
                "dt_s": 0.1,
                "sensor_moves": False,
                "sensor_velocity_sigma_mps": [0, 0, 0],
                "min_distance_m": 3.5,
                "max_distance_m": 12,
                "surface_noise_m": 0,
            },
        },
    }
    assert GENERATOR_VERSION == 2
    assert canonical_definition(parse_recipe(TINY)) == by_hand
    text = json.dumps(by_hand, sort_keys=True, separators=(",", ":"))
    expected = hashlib.sha256(b"voxbench-definition-v1\n" + text.encode()).hexdigest()
    assert definition_digest(parse_recipe(TINY)) == expected
    assert definition_digest(TINY) == expected  # TOML text is loaded


def test_reformatting_the_toml_keeps_the_digest():
    original = FOREST
    base = definition_digest(parse_recipe(original))
    # the same recipe: no comments, sections and keys in another order, defaults written out, 11 for 11.0
    lines = [line.split("#", 1)[0].rstrip() for line in original.splitlines()]
    stripped = "\n".join(line for line in lines if line.strip())
    assert stripped != original and definition_digest(stripped) == base
    reordered = """
[grid]
min_points = 50
fid = 50
kind = "spherical"

[scene]
compensation = "ego"
frame_stride = 1
speed_mps = [11, 22.0]
frames_per_sequence = 6
generator = "forest"
params = { length_m = 80 }

[splits]
shard_size = 2
test = 4
val = 2
train = 6

[dataset]
description = "reworded"
bias_threshold_m = 0.050
points_per_voxel = 100
seed = 3
family = "scene"
version = 1
name = "forest-mini"

[sensor]
preset = "hdl64e"

[perturbation]
translation_sigma_m = [0.2, 0.2, 0.05]
rotation_sigma_deg = [0.1, 0.1, 0.5]

[objects]
scale_min = [9.0, 9.0, 9.0]  # a section this family does not read
"""
    assert parse_recipe(reordered).as_dict(used_only=True) != parse_recipe(original).as_dict(used_only=True)  # text
    assert definition_digest(reordered) == base


@pytest.mark.parametrize(
    "old, new",
    [
        ("seed = 3", "seed = 4"),
        ("test = 4", "test = 5"),
        ("params = { length_m = 80.0 }", "params = { length_m = 80.5 }"),
        ('preset = "hdl64e"', 'preset = "vlp16"'),
        ("version = 1", "version = 2"),
    ],
)
def test_one_field_changes_the_digest(old, new):
    text = FOREST
    assert old in text
    assert definition_digest(text.replace(old, new)) != definition_digest(text)


def test_the_generator_version_changes_the_digest(monkeypatch):
    recipe = parse_recipe(TINY)
    base = definition_digest(recipe)
    assert definition_digest(recipe, generator_version=GENERATOR_VERSION + 1) != base
    monkeypatch.setattr(definition, "GENERATOR_VERSION", GENERATOR_VERSION + 1)  # the bump the docstring asks for
    assert definition_digest(recipe) == definition_digest(recipe, generator_version=GENERATOR_VERSION + 1) != base
    assert definition.definition_metadata(recipe)["generator_version"] == GENERATOR_VERSION + 1
    with pytest.raises(ValueError, match="generator_version must be a non-negative integer"):
        definition_digest(recipe, generator_version=-1)


def test_a_folder_counts_as_a_folder_wherever_it_lies():
    modelnet = TINY.replace("[splits]", '[objects]\nsource = "{}"\n\n[splits]')
    here = definition_digest(modelnet.format("/data/ModelNet40"))
    assert here == definition_digest(modelnet.format("/mnt/other/disk/modelnet40_off"))
    assert here != definition_digest(modelnet.format("procedural"))
    assert canonical_definition(modelnet.format("/data/ModelNet40"))["recipe"]["objects"]["source"] == "<folder>"
    kitti = """
[dataset]
name = "kitti-x"
family = "kitti"
[splits]
test = 2
[source]
path = "{}"
sequences = [0]
frames_per_sequence = 2
"""
    a = definition_digest(kitti.format("/home/a/kitti"))
    assert a == definition_digest(kitti.format("relative/kitti-copy"))
    assert a != definition_digest(
        kitti.format("/home/a/kitti").replace("frames_per_sequence = 2", "frame_stride = 2\nframes_per_sequence = 2")
    )


def test_generate_writes_the_digest_and_it_enters_the_content_hash(tmp_path):
    from voxbench.generate import generate

    text = (GENERATORS / "modelnet40-uniform-mini.toml").read_text()
    for key, value in {"train": 4, "val": 2, "test": 3}.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    (tmp_path / "r.toml").write_text(text)
    path = tmp_path / "d.h5"
    summary = generate(tmp_path / "r.toml", path, progress=False)
    with open_dataset(path, verify=True) as ds:
        assert ds.metadata["definition_digest"] == definition_digest(text)
        assert ds.metadata["generator_version"] == GENERATOR_VERSION
        assert ds.content_hash == summary.content_hash
    # another digest in the file is another content: verify refuses it
    with h5py.File(path, "r+") as f:
        meta = json.loads(f.attrs["metadata"])
        meta["definition_digest"] = "0" * 64
        f.attrs["metadata"] = json.dumps(meta)
    with pytest.raises(DatasetCorruptError, match="content hash mismatch"):
        open_dataset(path, verify=True)


def test_metadata_checks_the_new_keys():
    from ._helpers import make_metadata

    assert validate_metadata(make_metadata(definition_digest="a" * 64, generator_version=2))["generator_version"] == 2
    with pytest.raises(ValueError, match="definition_digest.*64 hex digits"):
        validate_metadata(make_metadata(definition_digest="abc"))
    with pytest.raises(ValueError, match="generator_version.*non-negative integer"):
        validate_metadata(make_metadata(generator_version="2"))
