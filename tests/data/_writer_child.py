"""Child process for the kill tests: writes the standard train shards and SIGKILLs itself mid-write.

usage: python _writer_child.py PATH MODE COUNT
MODE "create": die at the COUNT-th h5py create_dataset of shard 2; "flush": at its COUNT-th file flush;
"none": write shards 0.. until killed from outside (prints "done <i>" after each shard).
"""

import os
import signal
import sys

import h5py

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _helpers import make_metadata, make_shards  # noqa: E402

from voxbench.data import DatasetWriter  # noqa: E402


def arm(mode: str, count: int) -> None:
    target = {"create": (h5py.Group, "create_dataset"), "flush": (h5py.File, "flush")}[mode]
    original = getattr(*target)
    calls = [0]

    def wrapped(self, *args, **kwargs):
        calls[0] += 1
        if calls[0] == count:
            os.kill(os.getpid(), signal.SIGKILL)
        return original(self, *args, **kwargs)

    setattr(*target, wrapped)


def main() -> None:
    path, mode, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    sizes = [(5, 2), (7, 3), (4, 1), (6, 2)] if mode != "none" else [(100, 5)] * 10
    shards = make_shards(1, sizes)
    w = DatasetWriter(path, make_metadata())
    for i, (tasks, frames) in enumerate(shards):
        if i == 2 and mode != "none":
            arm(mode, count)
        w.write_shard("train", i, tasks, frames)
        print("done", i, flush=True)
    print("finished", flush=True)


if __name__ == "__main__":
    main()
