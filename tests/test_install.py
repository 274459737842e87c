"""A non-editable install of voxbench, run from a checkout, reads that checkout: ``pip install .`` (into a target
folder, dependencies from the running environment) and ``voxbench leaderboard --quick`` with the checkout as the
working directory. The leaderboard's roots (``generators/``, ``baselines/``, ``leaderboard/``) are found from the
working directory, never from the installed package's location (site-packages has none of them).

The checkout here is a copy whose suite recipes are shrunk to a few tasks and scan pairs (the real ``--quick`` run
takes minutes), so the test also shows that the run reads the copy's recipes, not the repository's.
"""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd

from voxbench.data import open_dataset
from voxbench.leaderboard import CONTROL, SUITE
from voxbench.recipes import load_recipe

ROOT = Path(__file__).resolve().parents[1]
TINY_OBJECTS = dict(train=24, val=12, test=12, shard_size=12)
TINY_SCENES = dict(train=1, val=1, test=1, shard_size=1, frames_per_sequence=1)


def _shrink(text: str, values: dict) -> str:
    for key, value in values.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    return re.sub(r"length_m = [0-9.]+", "length_m = 50.0", text)


def _checkout(folder: Path) -> Path:
    """A copy of the checkout's baselines and of the suite's -mini recipes, shrunk."""
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(ROOT / "baselines", folder / "baselines", ignore=ignore)
    (folder / "generators").mkdir(parents=True)
    for base in (*SUITE, CONTROL):
        text = (ROOT / "generators" / f"{base}-mini.toml").read_text()
        sizes = TINY_OBJECTS if base.startswith("modelnet") else TINY_SCENES
        (folder / "generators" / f"{base}-mini.toml").write_text(_shrink(text, sizes))
    return folder


def _install(tmp_path: Path) -> Path:
    """``pip install --no-deps .`` of a copy of the package source into ``tmp_path/site`` (not editable)."""
    src = tmp_path / "src"
    shutil.copytree(ROOT / "voxbench", src / "voxbench", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    site = tmp_path / "site"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(site),
            str(src),
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    return site


def test_pip_install_then_voxbench_leaderboard_quick_from_the_checkout(tmp_path):
    site = _install(tmp_path)
    assert not (site / "generators").exists() and not (site / "baselines").exists()
    checkout = _checkout(tmp_path / "checkout")
    env = {**os.environ, "PYTHONPATH": str(site), "VOXBENCH_DATA_DIR": str(tmp_path / "data"), "OMP_NUM_THREADS": "1"}
    where = subprocess.run(
        [sys.executable, "-c", "import voxbench; print(voxbench.__file__)"],
        cwd=checkout,
        env=env,
        capture_output=True,
        text=True,
    )
    assert Path(where.stdout.strip()).is_relative_to(site), where  # the installed copy, not the repository
    command = [sys.executable, str(site / "bin" / "voxbench")]  # the console script pip wrote
    run = subprocess.run(
        [*command, "leaderboard", "--quick", "--scan-frames", "1"],
        cwd=checkout,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    out = checkout / "leaderboard" / "quick"
    assert (out / "README.md").is_file()
    df = pd.read_csv(out / "results.csv")
    assert set(df["dataset"]) == {f"{base}-mini" for base in (*SUITE, CONTROL)}
    for base in SUITE:  # the copy's recipes were read: their shrunk test splits
        dataset_id = load_recipe(checkout / "generators" / f"{base}-mini.toml").dataset_id  # voxbench/<name>-v<N>
        with open_dataset(tmp_path / "data" / f"{dataset_id}.h5") as ds:
            assert len(ds["test"]) == TINY_OBJECTS["test"] or not base.startswith("modelnet")
            assert ds.metadata["recipe"] == (checkout / "generators" / f"{base}-mini.toml").read_text()
    assert "checkpoints/pointnet" in (out / "README.md").read_text()  # trained here and kept under out/
