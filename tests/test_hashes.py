"""Every ``generators/*-mini.toml`` recipe generates the dataset whose content hash is recorded here.

The values were computed after the platform-independent arithmetic of ``voxbench.exact`` (dataset
versions 2; ``modelnet40-lidar`` 3) and hold on any x86-64 CPU: ``tests/test_platform.py`` checks
them under other numeric code paths of the machine it runs on. They must stay the same through any
change that is not meant to change the data (a change that is meant to must update them, bump the
recipes' versions or ``voxbench.definition.GENERATOR_VERSION``, and say so). One recipe per test:
the slowest takes about 20 s on one shared core. ``kitti-mini`` reads a KITTI odometry folder,
which is not in the repository: its dataset depends on the folder given, so it has no recorded
hash (its format is tested in tests/test_kitti.py on a folder made by hand).
"""

from pathlib import Path

import pytest

from voxbench.generate import generate
from voxbench.recipes import load_recipe

GENERATORS = Path(__file__).resolve().parents[1] / "generators"
NOT_RECORDED = {"kitti-mini": "reads a KITTI odometry folder that is not in the repository"}

CONTENT_HASHES = {
    "city-mini": "8647903f8c3e10a1b2efa69d760772b37da47a64baf4bfd952e59b453486b1b3",
    "control-static-mini": "a9216be6963377ca030605bd5d3b6da25e93457c2de35b63ba7e3e36ba5f4386",
    "forest-cv-mini": "ab9db53a4328144d05a5db689ed4b32e4bb74866c43125ff205d2e4f6118208a",
    "forest-foliage-15cm-mini": "c13533b5f2300b2111ec65329b426a5e965ca488c9887982bb18f711a0012504",
    "forest-foliage-30cm-mini": "23e0c272b70cfae19e7b6d9bf22eb319a22d3618e2ca81355fc7d89edf9557bd",
    "forest-foliage-45cm-mini": "add9d7aeeb8ee4bcfe08fb51f54e7f1ebaea62bd739e2025bee9f257ae210d19",
    "forest-foliage-60cm-mini": "f3c82383fb7340432f2d35307779556d5ea91d70e62bb0bf27420828eda1252e",
    "forest-mini": "1c5cf8eacc47866c69f2a9c7a4c21b01acdb3255a736679382e4bc52c065835a",
    "forest-raw-mini": "8c51b77e51d1fdab436846d4f0211f1bf5a593832a8548cc954b47680ddce492",
    "forest-speed-05-mini": "3f6784e9b531676abab414fa48f9e910cbb836a0f3b0bfe2b6d77887df89f83a",
    "forest-speed-10-mini": "a672843832e7e42c37bd803591bb589ead1fb63bebbf4a5a5309f7cad8f4c44a",
    "forest-speed-20-mini": "111e3c1a188b0c2770d63d9ac10e1a3e3269c2e9c8b44ad88074d55fcd5d4d55",
    "forest-speed-30-mini": "9d7353a4f8083ee732e956a92039687f33e4d63702ccf72cd4bf0ece61097432",
    "modelnet40-lidar-mini": "ecaa3603b1f57aa768807e9f254292c7e665ab4b75298025ac9ab1edb7a4f2d3",
    "modelnet40-uniform-mini": "1d2ad351d46276c65f64dd091fe61760d86a76a518691c6ca58d9a961939418b",
    "residential-mini": "4747dabd276bf6d8923fdf283ff7b98119425bc4a19dc9ad4a8d331c8f54d0a7",
}


def test_every_mini_recipe_has_a_recorded_hash():
    minis = {p.stem for p in GENERATORS.glob("*-mini.toml")}
    assert minis == set(CONTENT_HASHES) | set(NOT_RECORDED)


@pytest.mark.parametrize("name", sorted(CONTENT_HASHES))
def test_mini_recipe_content_hash_is_the_recorded_one(name, tmp_path):
    summary = generate(load_recipe(GENERATORS / f"{name}.toml"), tmp_path / f"{name}.h5", progress=False)
    assert summary.content_hash == CONTENT_HASHES[name], f"{name}: the dataset changed"
