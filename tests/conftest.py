"""Suite-wide settings: the tests keep their mesh cache out of the user's home."""

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _mesh_cache_in_a_temporary_folder(tmp_path_factory):
    # worker processes the tests start inherit the variable
    old = os.environ.get("VOXBENCH_CACHE_DIR")
    os.environ["VOXBENCH_CACHE_DIR"] = str(tmp_path_factory.mktemp("voxbench-cache"))
    yield
    if old is None:
        os.environ.pop("VOXBENCH_CACHE_DIR", None)
    else:
        os.environ["VOXBENCH_CACHE_DIR"] = old
