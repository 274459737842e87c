"""Per-task digests of a dataset, and what a CPU kind is: how two regenerations of one recipe are compared.

The content hash (:mod:`voxbench.data.hashing`) is one number for a whole file: one ray that an AVX-512 kernel of
Embree decides differently from an AVX2 one changes it. The per-task digests say *where* two files differ: one
short digest per task, keyed by (split, frame, voxel), and one per row of the frames table, so that a comparison
gives the share of tasks that are the same bit for bit and names the ones that are not.

Digest of a task: the first :data:`DIGEST_HEX` hex digits of the sha256 of ``b"voxbench-task-v1\\n"`` followed by
each task field's little-endian bytes, in schema order (:data:`voxbench.data.schema.TASK_FIELDS`); of a frame, the
same over :data:`~voxbench.data.schema.FRAME_FIELDS` with ``b"voxbench-frame-v1\\n"``. Keys: ``"<split>/<frame>/
<voxel>"`` (a second task of one (frame, voxel), which generated data never has, gets ``"#1"`` appended) and
``"<split>/frames/<frame>"``.
"""

from __future__ import annotations

import hashlib
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from voxbench.data.schema import FRAME_FIELDS, TASK_FIELDS

DIGEST_HEX = 8


def _row_digests(preamble: bytes, arrays: dict, fields) -> list[str]:
    names = [f.name for f in fields if f.name in arrays]
    n = len(arrays[names[0]]) if names else 0
    rows = [np.ascontiguousarray(arrays[name]).reshape(n, -1) for name in names]
    rows = [r.astype(r.dtype.newbyteorder("<"), copy=False) for r in rows]
    out = []
    for i in range(n):
        h = hashlib.sha256(preamble)
        for r in rows:
            h.update(r[i].tobytes())
        out.append(h.hexdigest()[:DIGEST_HEX])
    return out


def task_digests(path: str | Path) -> dict[str, str]:
    """{key: digest} of every task and every frame row of the dataset file at ``path`` (see the module docstring)."""
    import h5py

    digests: dict[str, str] = {}
    with h5py.File(path, "r") as f:
        for split in sorted(f):
            group = f[split]
            if "tasks" in group:
                tasks = {name: group["tasks"][name][()] for name in group["tasks"]}
                for key_frame, key_voxel, d in zip(
                    tasks["frame"], tasks["voxel"], _row_digests(b"voxbench-task-v1\n", tasks, TASK_FIELDS)
                ):
                    key = f"{split}/{int(key_frame)}/{int(key_voxel)}"
                    if key in digests:  # a (frame, voxel) twice (not in generated data): the later gets "#<k>"
                        key = next(f"{key}#{k}" for k in range(1, len(digests) + 2) if f"{key}#{k}" not in digests)
                    digests[key] = d
            if "frames" in group:
                frames = {name: group["frames"][name][()] for name in group["frames"]}
                for i, d in enumerate(_row_digests(b"voxbench-frame-v1\n", frames, FRAME_FIELDS)):
                    digests[f"{split}/frames/{i}"] = d
    return digests


@dataclass
class DigestComparison:
    """Two sets of task digests side by side: keys in both and equal, in both and different, on one side only."""

    equal: int
    different: list[str] = field(default_factory=list)
    only_recorded: list[str] = field(default_factory=list)
    only_measured: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        """Keys on either side."""
        return self.equal + len(self.different) + len(self.only_recorded) + len(self.only_measured)

    @property
    def share_equal(self) -> float:
        """Share of the keys of either side that are on both and equal (1.0 for two empty sets)."""
        return self.equal / self.total if self.total else 1.0

    def frames_differ(self) -> list[str]:
        """The frame rows (not tasks) that differ or are on one side only."""
        return [k for k in (*self.different, *self.only_recorded, *self.only_measured) if "/frames/" in k]

    def format(self, limit: int = 10) -> str:
        """A few lines: the share equal, then up to ``limit`` keys of each kind of difference."""
        lines = [f"{self.equal} of {self.total} tasks and frames equal ({100 * self.share_equal:.2f} %)"]
        for what, keys in (
            ("differ", self.different),
            ("recorded only", self.only_recorded),
            ("generated only", self.only_measured),
        ):
            if keys:
                more = f" (+{len(keys) - limit} more)" if len(keys) > limit else ""
                lines.append(f"  {what}: {', '.join(keys[:limit])}{more}")
        return "\n".join(lines)


def compare_task_digests(recorded: dict[str, str], measured: dict[str, str]) -> DigestComparison:
    """Compare two ``{key: digest}`` maps (:func:`task_digests`), key by key."""
    both = recorded.keys() & measured.keys()
    different = sorted(k for k in both if recorded[k] != measured[k])
    return DigestComparison(
        equal=len(both) - len(different),
        different=different,
        only_recorded=sorted(recorded.keys() - measured.keys()),
        only_measured=sorted(measured.keys() - recorded.keys()),
    )


def cpu_kind() -> str:
    """The kind of CPU as far as a dataset's bits go: the architecture, and on x86-64 the widest vector
    instruction set that Embree's and numpy's kernels pick (``"x86_64 AVX-512"``, ``"x86_64 AVX2"``, ``"x86_64 SSE"``),
    with the CPU's model name where the system gives it."""
    machine = platform.machine() or "unknown"
    flags: set[str] = set()
    model = ""
    if os.path.exists("/proc/cpuinfo"):
        try:
            with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
                for line in f:
                    key, _, value = line.partition(":")
                    key = key.strip()
                    if key == "flags" and not flags:
                        flags = set(value.split())
                    elif key == "model name" and not model:
                        model = value.strip()
                    if flags and model:
                        break
        except OSError:
            pass
    kind = machine
    if machine in ("x86_64", "AMD64") and flags:
        # Embree's AVX-512 kernels need the SKX set: F, CD, DQ, BW, VL
        if {"avx512f", "avx512dq", "avx512cd", "avx512bw", "avx512vl"} <= flags:
            kind = f"{machine} AVX-512"
        elif "avx2" in flags:
            kind = f"{machine} AVX2"
        else:
            kind = f"{machine} SSE"
    return f"{kind} ({model})" if model else kind
