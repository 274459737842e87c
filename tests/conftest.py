"""Suite-wide settings: nothing the user has in their home, data folder or cache changes a result.

Before any test module is imported, ``HOME``, ``VOXBENCH_DATA_DIR`` and ``VOXBENCH_CACHE_DIR`` point
at empty folders of this run (worker processes the tests start inherit them), so a dataset the
user generated in ``~/.voxbench/datasets`` is never seen. Each test then gets its own ``HOME``
and, unless a module fixture chose them for its tests, its own empty data and cache folders.
"""

import os
import tempfile
from pathlib import Path

import pytest

ISOLATED = ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR")
_saved: dict[str, str | None] = {}
_session_dirs: dict[str, str] = {}


def pytest_configure(config):
    root = Path(tempfile.mkdtemp(prefix="voxbench-tests-"))
    for name, sub in zip(ISOLATED, ("home", "data", "cache")):
        (root / sub).mkdir()
        _saved[name] = os.environ.get(name)
        _session_dirs[name] = os.environ[name] = str(root / sub)


def pytest_unconfigure(config):
    for name, old in _saved.items():
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


@pytest.fixture(autouse=True)
def _own_home_and_data_folder(tmp_path_factory, monkeypatch):
    own = tmp_path_factory.mktemp("own")
    (own / "home").mkdir()
    monkeypatch.setenv("HOME", str(own / "home"))
    for name, sub in (("VOXBENCH_DATA_DIR", "data"), ("VOXBENCH_CACHE_DIR", "cache")):
        if os.environ.get(name) == _session_dirs[name]:
            # a module fixture that set its own folder keeps it; every other test starts empty
            monkeypatch.setenv(name, str(own / sub))
    yield
