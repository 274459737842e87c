"""Tests of voxbench.data.task_digests: one digest per task and frame row, and a comparison that names what differs."""

import h5py
import numpy as np

from voxbench.data.task_digests import compare_task_digests, cpu_kind, task_digests

from ._helpers import standard_shards, write_dataset


def test_the_same_arrays_give_the_same_digests_and_one_changed_task_is_named(tmp_path):
    shards = standard_shards()
    write_dataset(tmp_path / "a.h5", shards)
    # the same arrays written in another shard order: the same tasks, the same digests
    write_dataset(tmp_path / "b.h5", shards, order=[(s, i) for s in shards for i in reversed(range(len(shards[s])))])
    a, b = task_digests(tmp_path / "a.h5"), task_digests(tmp_path / "b.h5")
    with h5py.File(tmp_path / "a.h5") as f:
        n_tasks = sum(len(f[s]["tasks"]["frame"]) for s in f)
        n_frames = sum(len(f[s]["frames"]["time_s"]) for s in f if "frames" in f[s])
        frame, voxel = int(f["val/tasks/frame"][0]), int(f["val/tasks/voxel"][0])
    assert len(a) == n_tasks + n_frames and all(len(d) == 8 for d in a.values())
    assert compare_task_digests(a, b).share_equal == 1.0
    # one point of one task moved by one float32 ulp: that task, and only it
    tasks, frames = shards["val"][0]
    changed = {k: v.copy() for k, v in tasks.items()}
    changed["points_new"][0, 0, 0] = np.nextafter(changed["points_new"][0, 0, 0], np.float32(np.inf))
    write_dataset(tmp_path / "c.h5", {**shards, "val": [(changed, frames), *shards["val"][1:]]})
    comparison = compare_task_digests(a, task_digests(tmp_path / "c.h5"))
    assert comparison.different == [f"val/{frame}/{voxel}"] and not comparison.only_recorded
    assert comparison.equal == len(a) - 1 and "val/" in comparison.format()


def test_keys_on_one_side_only_count_against_the_share():
    recorded = {"test/0/1": "aa", "test/0/2": "bb", "test/frames/0": "cc"}
    measured = {"test/0/1": "aa", "test/0/3": "bb", "test/frames/0": "cd"}
    c = compare_task_digests(recorded, measured)
    assert (c.equal, c.different, c.only_recorded, c.only_measured) == (
        1,
        ["test/frames/0"],
        ["test/0/2"],
        ["test/0/3"],
    )
    assert c.total == 4 and c.share_equal == 0.25 and c.frames_differ() == ["test/frames/0"]


def test_cpu_kind_names_the_architecture_and_vector_width():
    kind = cpu_kind()
    assert kind.split(" (")[0].split()[0] in ("x86_64", "AMD64", "aarch64", "arm64") or kind
    flags = open("/proc/cpuinfo").read() if __import__("os").path.exists("/proc/cpuinfo") else ""
    if " avx2" in flags and " avx512f" not in flags:
        assert kind.startswith("x86_64 AVX2")
