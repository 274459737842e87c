"""Benchmark: finalising a dataset file with gzip chunks encoded on threads, against HDF5's own filters.

``DatasetWriter.finalize`` consolidates the staged shards into the final file. With gzip, HDF5 runs
its filters (shuffle, deflate, Fletcher-32) one chunk at a time under h5py's lock:
``finalize(encode_threads=0)``, the baseline. By default the chunks are encoded on a thread per core
(``voxbench.data.chunks.RowWriter``) while the parent reads and hashes the next rows. Both finalise
copies of the same staging file of real forest scan pairs, interleaved, best of ``--repeats``; the
content hashes must agree.

    python benchmarks/bench_finalize.py [--pairs 120] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_generate import _recipe  # noqa: E402

from voxbench.data import DatasetWriter  # noqa: E402
from voxbench.generate import build_shard, dataset_metadata, shard_plan  # noqa: E402


def stage(recipe, path: Path) -> Path:
    """Build every shard of ``recipe`` in this process and stage it for ``path`` (no finalise): the staging file."""
    writer = DatasetWriter(path, dataset_metadata(recipe), resume=False)
    for split, shard, units in shard_plan(recipe):
        unit = build_shard(recipe, split, units)
        writer.write_shard(split, shard, unit.tasks, unit.frames, dropped=unit.dropped)
    writer.close()
    return writer.tmp_path


def finalize_copy(staging: Path, metadata: dict, out: Path, encode_threads) -> tuple[float, str]:
    """Finalise a copy of ``staging`` into ``out`` -> (seconds, content hash)."""
    shutil.copyfile(staging, out.with_name(out.name + ".tmp"))
    writer = DatasetWriter(out, metadata, overwrite=True)
    t = time.perf_counter()
    digest = writer.finalize(encode_threads=encode_threads)
    seconds = time.perf_counter() - t
    out.unlink()
    return seconds, digest


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=120, help="forest train pairs staged (10-pair shards)")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    recipe = _recipe("forest", args.pairs, 10)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        staging = stage(recipe, tmp / "staged.h5")
        print(f"staged {args.pairs} pairs in {time.perf_counter() - t:.1f} s: {staging.stat().st_size / 1e6:.0f} MB")
        metadata = dataset_metadata(recipe)
        best = {"HDF5's filters, one thread (before)": float("inf"), "chunks encoded on threads (now)": float("inf")}
        hashes = set()
        for _ in range(args.repeats):
            for label, threads in zip(best, (0, None)):
                seconds, digest = finalize_copy(staging, metadata, tmp / "final.h5", threads)
                best[label] = min(best[label], seconds)
                hashes.add(digest)
        if len(hashes) != 1:
            raise SystemExit(f"the two finalisations gave different content hashes: {sorted(hashes)}")
        base = best["HDF5's filters, one thread (before)"]
        for label, seconds in best.items():
            print(f"  {label:38s} {seconds:6.2f} s   {base / seconds:4.2f}x")
        print(f"content hash {hashes.pop()[:16]}... (the same both ways)")


if __name__ == "__main__":
    main()
