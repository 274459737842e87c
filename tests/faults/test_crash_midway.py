"""A crash in the middle: ``kill -9`` of a process while it writes the leaderboard's CSVs or a checkpoint, and
truncated cache entries. No truncated file is read back under its final name; a rerun gives the same files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "baselines"))
from _baseline_data import shadowed_dataset  # noqa: E402

# the child: installs a kill -9 at the chosen point (the n-th call of a writer), then runs the real code
KILLER = """import os, signal, sys
from pathlib import Path
import pandas as pd
what, n = sys.argv[1], int(sys.argv[2])
calls = [0]

def die_at_call():
    calls[0] += 1
    return calls[0] == n

real_to_csv, real_replace, real_write_text = pd.DataFrame.to_csv, os.replace, Path.write_text

def to_csv(self, path=None, **kw):
    if path is not None and what == "to_csv" and die_at_call():  # half of this file written, then killed
        text = real_to_csv(self, None, **kw)
        with open(path, "w") as f:
            f.write(text[: len(text) // 2])
            f.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    return real_to_csv(self, path, **kw)

def replace(src, dst):
    if what == "replace" and die_at_call():
        os.kill(os.getpid(), signal.SIGKILL)
    return real_replace(src, dst)

def write_text(self, text, *a, **kw):
    if what == "write_text" and die_at_call():
        with open(self, "w") as f:
            f.write(text[: len(text) // 2])
            f.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    return real_write_text(self, text, *a, **kw)

pd.DataFrame.to_csv, os.replace, Path.write_text = to_csv, replace, write_text
exec(sys.argv[3])
"""

CSVS = """from types import SimpleNamespace
from voxbench.leaderboard.run import _write_csvs
rejected = [SimpleNamespace(folder=f"sub-{i}", reason="x" * 60) for i in range(300)]
_write_csvs(Path(sys.argv[4]), [], [], rejected, [])
"""


def _killed(what: str, n: int, code: str, *args: str) -> None:
    run = subprocess.run(
        [sys.executable, "-c", KILLER, what, str(n), code, *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        cwd=ROOT,
        timeout=120,
    )
    assert run.returncode == -9, run.stderr  # it was killed at that point


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


@pytest.mark.parametrize("what, n", [("to_csv", 1), ("to_csv", 2), ("replace", 1), ("replace", 2)])
def test_the_leaderboard_csvs_killed_midway_are_old_or_whole_and_a_rerun_gives_the_same_files(tmp_path, what, n):
    clean, out = tmp_path / "clean", tmp_path / "out"
    code = CSVS.replace("sys.argv[4]", "sys.argv[4]")
    subprocess.run([sys.executable, "-c", KILLER, "none", "0", code, str(clean)], check=True, cwd=ROOT, timeout=120)
    reference = _files(clean)
    assert sorted(reference) == ["rejected_submissions.csv", "results.csv"]
    _killed(what, n, code, str(out))
    for name, data in _files(out).items():  # whatever is under a final name is the whole file
        assert data == reference[name], f"{name} is not the whole file after a kill at {what} #{n}"
    subprocess.run([sys.executable, "-c", KILLER, "none", "0", code, str(out)], check=True, cwd=ROOT, timeout=120)
    assert _files(out) == reference
    assert [p.name for p in out.iterdir() if p.is_dir()] == []  # the killed run's staging folder is gone


TRAIN = """from voxbench.training import train
train("baselines/prior", sys.argv[4], seed=0, out=sys.argv[5], progress=False)
"""


@pytest.mark.parametrize("what, n", [("write_text", 1), ("replace", 1)])
def test_train_killed_midway_leaves_no_half_checkpoint_and_a_rerun_completes(tmp_path, what, n):
    from voxbench.training import train

    data = tmp_path / "d.h5"
    shadowed_dataset(data, n_train=20, n_val=5, n_test=5)
    out = tmp_path / "prior"
    reference = train("baselines/prior", data, seed=0, out=tmp_path / "clean", progress=False)
    _killed(what, n, TRAIN, str(data), str(out))
    state = out / "prior.json"
    if state.exists():  # the whole file or none
        assert json.loads(state.read_text())["mean_translation_m"] == reference["mean_translation_m"]
    card = train("baselines/prior", data, seed=0, out=out, progress=False)
    assert card["mean_translation_m"] == reference["mean_translation_m"]
    assert sorted(p.name for p in out.iterdir()) == ["prior.json"]


def _off(path: Path) -> Path:
    path.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n")
    return path


@pytest.mark.parametrize("keep", [0, 10, 0.5])
def test_a_truncated_mesh_cache_entry_is_parsed_again(tmp_path, monkeypatch, keep):
    from voxbench.scenes import mesh_cache
    from voxbench.scenes.modelnet import load_off

    monkeypatch.setenv("VOXBENCH_CACHE_DIR", str(tmp_path / "cache"))
    off = _off(tmp_path / "m.off")

    def parse(p):
        mesh = load_off(p)
        return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)

    want = mesh_cache.cached_arrays(off, parse)
    entry = mesh_cache.cache_path(off, mesh_cache.cache_dir())
    data = entry.read_bytes()
    entry.write_bytes(data[: int(keep * len(data)) if isinstance(keep, float) else keep])
    got = mesh_cache.cached_arrays(off, parse)
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    assert entry.read_bytes() == data  # written again, whole


@pytest.mark.parametrize("keep", [0, 10, 0.5])
def test_a_truncated_prediction_cache_entry_is_computed_again(tmp_path, monkeypatch, object_dataset, keep):
    from voxbench.data import open_dataset
    from voxbench.estimators import load
    from voxbench.leaderboard import cache

    monkeypatch.setenv("VOXBENCH_CACHE_DIR", str(tmp_path / "cache"))
    weights = next((ROOT / "baselines" / "pointnet" / "weights").glob("modelnet40-lidar-mini/weights-small.pt"))
    est = load(str(ROOT / "baselines" / "pointnet"), weights=str(weights))
    with open_dataset(object_dataset) as ds:
        split = ds["test"]
        want = cache.cached_translations(est, split, split_name="test", content_hash=ds.content_hash)
        entry = cache.predictions_dir() / f"{cache.prediction_key(est, 'test', ds.content_hash)}.npy"
        data = entry.read_bytes()
        entry.write_bytes(data[: int(keep * len(data)) if isinstance(keep, float) else keep])
        got = cache.cached_translations(est, split, split_name="test", content_hash=ds.content_hash)
    assert np.array_equal(got, want) and entry.read_bytes() == data
