"""Every ``generators/*-mini.toml`` recipe generates the dataset whose content hash is recorded here.

The values were computed after the platform-independent arithmetic of ``voxbench.exact`` (dataset
versions 2; ``modelnet40-lidar`` 3; the families with a frames table 3, for the frames table's
``placement_sigma_m`` and the placements across the solve) and hold on any x86-64 CPU: ``tests/test_platform.py`` checks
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
    "city-mini": "1b7d8187cc6c1e2cc2c62a06371e9f2072be70956213f647282261b07f0ffd2d",
    "control-static-mini": "0eed1fadba306c3ace2c0966b9135bdcc8f1fb5b7a415375f8c359c1336bb46f",
    "forest-cv-mini": "94b915fa947a46717b1e2abdbb7a9be48f41ed5466f1789a7c0a3e7978c4126e",
    "forest-foliage-15cm-mini": "1449c02e9e22f336622ca3b0f19ad1e18638d7cd807cced6a2ff3cdd6f2a2918",
    "forest-foliage-30cm-mini": "3688338ce51411c84a3637ba0a495521d38f713ceb50490775be2a39118d01c9",
    "forest-foliage-45cm-mini": "f57179238860fb75524adac7c0c219d9ad0bd09ebfd4231ae866acea5f620c76",
    "forest-foliage-60cm-mini": "2dbbfe9805b0d4915e8b85a7214932dde9e7cf329f38b8a4c9e45fe32fd0205b",
    "forest-mini": "fef093acef73aa1093893a335b69856fe636db043c73cfd359e383239c3cdf71",
    "forest-raw-mini": "9bbbcc1b0b64cf29f6cb84c2e72e98a1980c9116a319a2be9e5c11453cbcb8b4",
    "forest-speed-05-mini": "1c560a001e0646ea972dd845177a45dedb53ad4255579e4f8f658f4e0d6ef922",
    "forest-speed-10-mini": "c144c2d4f554967a9fdb946198b3ad25293795c1ef9f55f23308f6ce516d9ed8",
    "forest-speed-20-mini": "95bcd6909bffb0d64025b61b4ee6f5b7c73d0e5fa3457bb893f072c14eff40a1",
    "forest-speed-30-mini": "bb2f2c85e8e9442add9c51d1f9f83ee99f8c67e13397536ccd14869bf4718146",
    "modelnet40-lidar-mini": "ecaa3603b1f57aa768807e9f254292c7e665ab4b75298025ac9ab1edb7a4f2d3",
    "modelnet40-uniform-mini": "1d2ad351d46276c65f64dd091fe61760d86a76a518691c6ca58d9a961939418b",
    "residential-mini": "760c03611e0950feeb781909633c23e2700ab9837dd16f37f3b299207eb2c5a6",
}


def test_every_mini_recipe_has_a_recorded_hash():
    minis = {p.stem for p in GENERATORS.glob("*-mini.toml")}
    assert minis == set(CONTENT_HASHES) | set(NOT_RECORDED)


@pytest.mark.parametrize("name", sorted(CONTENT_HASHES))
def test_mini_recipe_content_hash_is_the_recorded_one(name, tmp_path):
    summary = generate(load_recipe(GENERATORS / f"{name}.toml"), tmp_path / f"{name}.h5", progress=False)
    assert summary.content_hash == CONTENT_HASHES[name], f"{name}: the dataset changed"
