"""Record what each ``generators/*-mini.toml`` recipe generates: ``python -m tests.record_minis [NAME ...]``.

Writes ``tests/recorded/<name>.json``: the content hash, the CPU kind it was made on
(:func:`voxbench.data.task_digests.cpu_kind`), the fingerprint, and the per-task digests
(:func:`voxbench.data.task_digests.task_digests`, grouped by split and frame: ``{"<split>/<frame>":
"<voxel>:<digest> ..."}``). Run it after a change that is meant to change the data (and say so in the commit);
``tests/test_hashes.py`` compares against these files.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import h5py

from voxbench.data.task_digests import cpu_kind, task_digests
from voxbench.generate import generate
from voxbench.recipes import load_recipe

ROOT = Path(__file__).resolve().parents[1]
RECORDED = Path(__file__).resolve().parent / "recorded"
NOT_RECORDED = {"kitti-mini": "reads a KITTI odometry folder that is not in the repository"}


def grouped(digests: dict[str, str]) -> dict[str, str]:
    """``{"split/frame/voxel": d}`` -> ``{"split/frame": "voxel:d voxel:d ..."}`` (frames rows under "split/frames")."""
    out: dict[str, list[str]] = {}
    for key, d in digests.items():
        split, frame, item = key.split("/")
        group = f"{split}/frames" if frame == "frames" else f"{split}/{frame}"
        out.setdefault(group, []).append(f"{item}:{d}")
    return {k: " ".join(v) for k, v in sorted(out.items())}


def ungrouped(record: dict[str, str]) -> dict[str, str]:
    """The inverse of :func:`grouped`."""
    out = {}
    for group, items in record.items():
        split, frame = group.split("/")
        for item in items.split():
            key, _, d = item.partition(":")
            out[f"{split}/frames/{key}" if frame == "frames" else f"{split}/{frame}/{key}"] = d
    return out


def record(name: str, workdir: Path) -> dict:
    path = workdir / f"{name}.h5"
    summary = generate(load_recipe(ROOT / "generators" / f"{name}.toml"), path, progress=False)
    with h5py.File(path, "r") as f:
        fingerprint = json.loads(f.attrs["metadata"])["fingerprint"]
    return {
        "recipe": name,
        "content_hash": summary.content_hash,
        "cpu": cpu_kind(),
        "fingerprint": fingerprint,
        "digests": grouped(task_digests(path)),
    }


def main(names: list[str]) -> None:
    names = names or sorted(p.stem for p in (ROOT / "generators").glob("*-mini.toml") if p.stem not in NOT_RECORDED)
    RECORDED.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            rec = record(name, Path(tmp))
            (RECORDED / f"{name}.json").write_text(json.dumps(rec, indent=1, sort_keys=True) + "\n")
            print(
                f"{name}: {rec['content_hash']} ({sum(len(v.split()) for v in rec['digests'].values())} tasks and frames)"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
