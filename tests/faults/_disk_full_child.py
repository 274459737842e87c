"""Child process of the disk-full tests: writes shards under a real file size limit (RLIMIT_FSIZE).

usage: python _disk_full_child.py PATH MODE LIMIT_BYTES
MODE "shards": the limit is set first, then the shards are written (one of them hits it);
"finalize": every shard is written, then the limit is set and the dataset finalised.
Prints "error <type>: <message>" for the error raised and exits 3, or "finished <hash>".
"""

import os
import resource
import signal
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _shards import METADATA, SHARDS  # noqa: E402

from voxbench.data import DatasetWriter  # noqa: E402


def limit(n_bytes: int) -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG, as a full disk does
    resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))


def main() -> None:
    path, mode, n_bytes = sys.argv[1], sys.argv[2], int(sys.argv[3])
    if mode == "shards":
        limit(n_bytes)
    try:
        w = DatasetWriter(path, METADATA)
        for i, (tasks, frames) in enumerate(SHARDS):
            w.write_shard("train", i, tasks, frames)
            print("done", i, flush=True)
        if mode == "finalize":
            limit(n_bytes)
        print("finished", w.finalize(), flush=True)
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        print(f"error {type(exc).__name__}: {exc}", flush=True)
        sys.exit(3)


if __name__ == "__main__":
    main()
