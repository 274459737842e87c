"""Small datasets for the fault-injection tests: the environment tests' self-consistent writers, reused."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_ENV_DATA = Path(__file__).resolve().parents[1] / "envs" / "conftest.py"
_spec = importlib.util.spec_from_file_location("voxbench_tests_env_data", _ENV_DATA)
env_data = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(env_data)


@pytest.fixture(scope="session")
def object_dataset(tmp_path_factory) -> Path:
    """A 12-task object-family dataset (split 'test'), ``voxbench/envtest-objects-v0``."""
    return env_data.write_object_dataset(tmp_path_factory.mktemp("faults") / "objects.h5")


@pytest.fixture(scope="session")
def scene_dataset(tmp_path_factory) -> Path:
    """A scene-family dataset: 2 sequences x 3 frames x 10-15 voxels (split 'test')."""
    return env_data.write_scene_dataset(tmp_path_factory.mktemp("faults") / "scene.h5")
