"""Two processes at once: two runs into one leaderboard folder, generation, release folder, data folder or
checkpoint folder, and two processes filling one cache. Each either works (one valid result) or the second stops
at once with :class:`~voxbench.data.locks.LockBusy` naming the lock and the other process; nothing waits."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from voxbench.data.locks import LockBusy, hold_lock
from voxbench.data.release import canonical_release_file, publish, releases_dir

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "baselines"))
from _baseline_data import shadowed_dataset  # noqa: E402

HOLD = """import sys, time
from voxbench.data.locks import folder_lock, hold_lock
lock = folder_lock(sys.argv[2], "x") if sys.argv[1] == "folder" else hold_lock(sys.argv[2], "x")
with lock:
    print("held", flush=True)
    time.sleep(600)
"""


def _env(tmp_path: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "VOXBENCH_DEBUG": ""}


class _Holder:
    """A child process holding a lock (``kind`` "folder": :func:`folder_lock` of ``path``, else :func:`hold_lock`)."""

    def __init__(self, tmp_path: Path, kind: str, path: Path):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", HOLD, kind, str(path)], stdout=subprocess.PIPE, text=True, env=_env(tmp_path)
        )
        assert self.proc.stdout.readline().strip() == "held"

    def __enter__(self):
        return self.proc

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait(30)


def _voxbench(tmp_path: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "voxbench.cli", *args],
        capture_output=True,
        text=True,
        env=_env(tmp_path),
        timeout=timeout,
        cwd=ROOT,
    )


def test_a_second_holder_stops_at_once_naming_the_lock_and_the_first_and_a_killed_holder_blocks_nothing(tmp_path):
    lock = tmp_path / "a.lock"
    with _Holder(tmp_path, "lock", lock) as first:
        start = time.perf_counter()
        with pytest.raises(LockBusy) as busy:
            with hold_lock(lock, "the thing"):
                pass
        assert time.perf_counter() - start < 2
        assert f"pid {first.pid}: python -c" in str(busy.value) and str(lock) in str(busy.value)
        assert busy.value.lock == lock and busy.value.holder.startswith(f"pid {first.pid}")
        first.send_signal(signal.SIGKILL)
        first.wait(30)
    with hold_lock(lock, "the thing") as held:  # kill -9 released it: no stale lock
        assert held.read_text().startswith(f"pid {os.getpid()}")
    assert not lock.exists()


def test_a_second_leaderboard_into_one_out_stops_at_once_and_writes_nothing(tmp_path):
    out = tmp_path / "lb"
    first = subprocess.Popen(
        [sys.executable, "-m", "voxbench.cli", "leaderboard", "--quick", "--out", str(out), "--workers", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=_env(tmp_path),
        cwd=ROOT,
        start_new_session=True,
    )
    try:
        lock = out / ".voxbench.lock"
        deadline = time.time() + 60
        while not (lock.exists() and lock.read_text().strip()) and time.time() < deadline:
            time.sleep(0.1)
        second = _voxbench(tmp_path, "leaderboard", "--quick", "--out", str(out), "--workers", "1")
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(30)
    assert second.returncode == 2 and "Traceback" not in second.stderr
    assert re.search(
        rf"the leaderboard folder {re.escape(str(out))} is in use by another process \(pid {first.pid}: python -m "
        r"voxbench.cli leaderboard --quick",
        second.stderr,
    ), second.stderr
    assert not (out / "README.md").exists() and not (out / "results.csv").exists()


def _tiny_recipe(tmp_path: Path, test: int) -> Path:
    text = (ROOT / "generators" / "modelnet40-lidar-mini.toml").read_text()
    for key, value in dict(train=0, val=0, test=test, shard_size=2).items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    path = tmp_path / "tiny.toml"
    path.write_text(text.replace('name = "modelnet40-lidar-mini"', 'name = "tiny"'))
    return path


def test_two_generate_runs_into_one_data_folder_give_one_valid_dataset(tmp_path):
    from voxbench.data import open_dataset

    recipe, data = _tiny_recipe(tmp_path, test=24), tmp_path / "data"
    env = {**_env(tmp_path), "VOXBENCH_DATA_DIR": str(data)}
    cmd = [sys.executable, "-m", "voxbench.cli", "generate", str(recipe), "-q"]
    runs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    ended = [(p.wait(120), p.stderr.read(), p.pid) for p in runs]
    assert sorted(code for code, _, _ in ended) in ([0, 0], [0, 2]), ended
    for code, err, _ in ended:
        if code == 2:  # refused at once, naming the other run and its command; or started after it finished
            other = next(pid for c, _, pid in ended if c == 0)
            assert re.search(
                rf"being generated by another run \(pid {other}: python -m voxbench.cli generate", err
            ) or ("exists; pass overwrite=True" in err), err
    output = data / "voxbench" / "tiny-v3.h5"
    with open_dataset(output, verify=True) as ds:
        assert len(ds["test"]) > 0
    assert sorted(p.name for p in output.parent.iterdir()) == ["tiny-v3.h5"]


@pytest.fixture
def release(tmp_path, object_dataset) -> Path:
    folder = tmp_path / "release"
    publish(object_dataset, folder, splits=["test"])
    return folder


def test_a_fetch_while_another_fetches_into_the_data_folder_stops_at_once(tmp_path, release):
    data = tmp_path / "data"
    with _Holder(tmp_path, "folder", releases_dir(data)) as first:
        run = _voxbench(tmp_path, "fetch", str(release), "--data-dir", str(data), "-q")
    assert run.returncode == 2 and f"in use by another process (pid {first.pid}" in run.stderr, run.stderr
    assert sorted(p.name for p in releases_dir(data).iterdir()) == [".voxbench.lock"]  # the killed holder's


def test_two_fetches_of_one_release_at_once_leave_one_checked_file(tmp_path, release):
    data = tmp_path / "data"
    cmd = [sys.executable, "-m", "voxbench.cli", "fetch", str(release), "--data-dir", str(data), "-q"]
    runs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=_env(tmp_path)) for _ in range(2)]
    ended = [(p.wait(120), p.stderr.read()) for p in runs]
    assert 0 in [c for c, _ in ended], ended
    for code, err in ended:
        assert code == 0 or (code == 2 and "the releases folder" in err and "in use by another process" in err), err
    files = sorted(p.name for p in releases_dir(data).iterdir())
    assert files == ["envtest-objects-v0.h5", "envtest-objects-v0.h5.release.json"], files
    assert canonical_release_file(releases_dir(data) / files[0], verify=True) is not None


def test_a_publish_while_another_publishes_into_the_folder_stops_at_once(tmp_path, object_dataset):
    out = tmp_path / "release"
    with _Holder(tmp_path, "lock", out.with_name("release.lock")) as first:
        run = _voxbench(tmp_path, "publish", str(object_dataset), "--out", str(out), "--splits", "test")
    assert run.returncode == 2 and f"the release folder {out} is in use by another process (pid {first.pid}" in (
        run.stderr
    ), run.stderr
    assert not out.exists()


def test_a_train_while_another_trains_into_the_checkpoint_folder_stops_at_once(tmp_path):
    shadowed_dataset(tmp_path / "d.h5", n_train=20, n_val=5, n_test=5)
    out = tmp_path / "prior"
    with _Holder(tmp_path, "folder", out) as first:
        run = _voxbench(tmp_path, "train", "baselines/prior", "--data", str(tmp_path / "d.h5"), "--out", str(out))
    assert run.returncode == 2 and f"the checkpoint folder {out} is in use by another process (pid {first.pid}" in (
        run.stderr
    ), run.stderr
    assert sorted(p.name for p in out.iterdir()) == [".voxbench.lock"]  # the killed holder's


MESH_FILLER = """import sys
import numpy as np
from voxbench.scenes.mesh_cache import cache_dir, cache_path, cached_arrays
from voxbench.scenes.modelnet import load_off
def parse_off(p):
    mesh = load_off(p)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
path = sys.argv[1]
where = cache_path(__import__("pathlib").Path(path), cache_dir())
want = parse_off(path)
for _ in range(25):
    where.unlink(missing_ok=True)
    v, f = cached_arrays(path, parse_off)
    assert np.array_equal(v, want[0]) and np.array_equal(f, want[1])
"""


def test_two_processes_filling_one_mesh_cache_entry_read_only_whole_entries(tmp_path):
    from voxbench.scenes.mesh_cache import cache_path

    off = tmp_path / "cube.off"
    grid = np.stack(np.meshgrid(np.arange(30), np.arange(30), indexing="ij"), -1).reshape(-1, 2)
    verts = np.c_[grid, np.zeros(len(grid))]
    faces = [(i * 30 + j, i * 30 + j + 1, (i + 1) * 30 + j) for i in range(29) for j in range(29)]
    off.write_text(
        f"OFF\n{len(verts)} {len(faces)} 0\n"
        + "".join(f"{x} {y} {z}\n" for x, y, z in verts)
        + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
    )
    env = {**_env(tmp_path), "VOXBENCH_CACHE_DIR": str(tmp_path / "cache")}
    runs = [
        subprocess.Popen([sys.executable, "-c", MESH_FILLER, str(off)], stderr=subprocess.PIPE, text=True, env=env)
        for _ in range(2)
    ]
    ended = [(p.wait(120), p.stderr.read()) for p in runs]
    assert all(code == 0 for code, _ in ended), ended
    where = cache_path(off, tmp_path / "cache" / "meshes")
    assert sorted(p.name for p in where.parent.iterdir()) in ([], [where.name])
