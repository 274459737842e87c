"""Every ``generators/*-mini.toml`` recipe generates the dataset whose content hash is recorded here.

The values were computed on main before the restructuring of issue 14 and must stay the same through any change
that is not meant to change the data (a change that is meant to must update them and say so). One recipe per test:
the slowest takes about 20 s on one shared core. ``kitti-mini`` reads a KITTI odometry folder, which is not in the
repository: its dataset depends on the folder given, so it has no recorded hash (its format is tested in
tests/test_kitti.py on a folder made by hand).
"""

from pathlib import Path

import pytest

from voxbench.generate import generate
from voxbench.recipes import load_recipe

GENERATORS = Path(__file__).resolve().parents[1] / "generators"
NOT_RECORDED = {"kitti-mini": "reads a KITTI odometry folder that is not in the repository"}

CONTENT_HASHES = {
    "city-mini": "d19593594b9111228e8cb08fbcc51ea186fc8534c872de570bf2db4ab185e3aa",
    "control-static-mini": "d7f90d14f7046d6ba110f5c2e504bd6ac7b2cd134d4364847a2f8e7f49cbdb95",
    "forest-cv-mini": "7339973052cc74454f65112dad39ab94e442111f95f8f32cc8cd590a8e983129",
    "forest-foliage-15cm-mini": "3e46b2d226874a2ef5fd2b889b0bda5c87846d301b0d51afdf87d187bf6feab2",
    "forest-foliage-30cm-mini": "b32f1662dde6a9648055f59df54147b7be804a48d6a951af6cf394ae4b2dc825",
    "forest-foliage-45cm-mini": "1c1b7f9fe4b72ec0ae140c2f9586190ebdf81e8432cca2a5461b521511ffd206",
    "forest-foliage-60cm-mini": "e7550e31e34159e8ce55d1a34b25b7976d46391fe1e8dcd21bc2f0cd8be2ac53",
    "forest-mini": "b39fde26d82c565a56147e73d954946d9f314df511c85423bf9a04ec64957e99",
    "forest-raw-mini": "d2d2cfd4920ac362914a4f7160accd27f42aea7ee6a76df5590be3635757608f",
    "forest-speed-05-mini": "c576d735ea38548a971471a838e8a5341f85f17329bea5391f14d47cb9a76511",
    "forest-speed-10-mini": "5e18642a6351de5dc6a19f130e0d20ff5e9841764d6cb3f13cf44318b14fc76e",
    "forest-speed-20-mini": "b4c2717b5a8e73b1fe961d3ffb3c8c57ec9ad5e668ed43894ac8725ef9f8c289",
    "forest-speed-30-mini": "28459937908becb4b193956cb5d5e221a111a8aea9aed8790feda12c3a04e8ae",
    "modelnet40-lidar-mini": "5f9bd996e560847a86b4ea10b75085459a73f8fccf8bebd5193325b916e303e3",
    "modelnet40-uniform-mini": "14f75ad4aebaa59ca05d68985bef2d69836e1d6d4d7f35623b3bb312a7767844",
    "residential-mini": "de8fc0cbb57a0ee58a1d603c25c8625098c3a8fe749f2a0e61b2c619d859bf11",
}


def test_every_mini_recipe_has_a_recorded_hash():
    minis = {p.stem for p in GENERATORS.glob("*-mini.toml")}
    assert minis == set(CONTENT_HASHES) | set(NOT_RECORDED)


@pytest.mark.parametrize("name", sorted(CONTENT_HASHES))
def test_mini_recipe_content_hash_is_the_recorded_one(name, tmp_path):
    summary = generate(load_recipe(GENERATORS / f"{name}.toml"), tmp_path / f"{name}.h5", progress=False)
    assert summary.content_hash == CONTENT_HASHES[name], f"{name}: the dataset changed"
