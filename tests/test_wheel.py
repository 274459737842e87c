"""The built wheel is a package, not a checkout: installed on its own and run from an empty folder, it finds the
recipes and baselines it ships, and writes only where it is run.

The wheel is built from the repository (``pip wheel``: setup.py copies ``generators/`` and ``baselines/`` into
``voxbench/_shipped/``) and installed with ``--target`` into a folder put first on ``PYTHONPATH``, so that this
environment's dependencies serve it and the checkout's own ``voxbench`` does not.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if "__pycache__" not in p.parts}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(ROOT), "-w", str(tmp / "dist")],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = (tmp / "dist").glob("voxbench-*.whl")
    target = tmp / "site"
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    empty = tmp / "empty"
    empty.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "VOXBENCH_DATA_DIR": str(tmp / "data")}
    env.pop("VOXBENCH_DEBUG", None)
    return target, empty, env


def _voxbench(args, installed, timeout=900):
    target, empty, env = installed
    done = subprocess.run(
        [sys.executable, "-m", "voxbench.cli", *args],
        cwd=empty,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert done.returncode == 0, f"voxbench {' '.join(args)}:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def test_the_wheel_carries_the_recipes_and_baselines_and_is_the_voxbench_imported(installed):
    target, empty, env = installed
    shipped = target / "voxbench" / "_shipped"
    assert (shipped / "generators" / "forest-mini.toml").is_file()
    assert (shipped / "baselines" / "pointnet" / "weights" / "forest-mini" / "weights-small.pt").is_file()
    where = subprocess.run(
        [sys.executable, "-c", "import voxbench; print(voxbench.__file__)"],
        cwd=empty,
        env=env,
        capture_output=True,
        text=True,
    )
    assert where.stdout.strip().startswith(str(target)), where.stdout + where.stderr


@pytest.fixture(scope="module")
def generated(installed):
    """``voxbench generate modelnet40-uniform-mini`` by name from the empty folder: (its output, site-packages' files
    before)."""
    before = _files(installed[0])
    return _voxbench(["generate", "modelnet40-uniform-mini", "-q"], installed), before


def test_from_an_empty_folder_a_recipe_by_name_and_a_shipped_baseline(installed, generated):
    target, empty, _ = installed
    out, before = generated
    assert "content hash" in out
    assert "zero keeps the estimator contract" in _voxbench(["check", "baselines/zero"], installed)
    assert _files(target) == before  # nothing written into site-packages
    assert _files(empty) == set()  # the dataset went to VOXBENCH_DATA_DIR, nothing else here


def test_a_submission_goes_under_the_working_folder_and_is_not_replaced_without_overwrite(installed, generated):
    target, empty, env = installed
    args = ["evaluate", "--estimator", "baselines/mean_d2d", "--data", "voxbench/modelnet40-uniform-mini-v2"]
    _voxbench(args, installed)
    assert (
        empty / "leaderboard" / "quick" / "submissions" / "mean_d2d-modelnet40-uniform-mini" / "record.json"
    ).is_file()
    again = subprocess.run(
        [sys.executable, "-m", "voxbench.cli", *args], cwd=empty, env=env, capture_output=True, text=True, timeout=900
    )
    assert again.returncode == 2 and "--overwrite replaces it" in again.stderr
    _voxbench([*args, "--overwrite"], installed)
