"""Small seeded datasets for the voxbench.data tests (imported by the tests and by the writer child process)."""

from __future__ import annotations

import numpy as np

from voxbench.data.schema import FRAME_FIELDS, TASK_FIELDS, empty_tasks

N_POINTS = 8


def make_metadata(**overrides) -> dict:
    """A valid generator metadata record for a tiny dataset (8 points per voxel)."""
    meta = {
        "dataset_id": "voxbench/unit-test-v0",
        "recipe": 'name = "unit-test"\nseed = 7\n',
        "seed": 7,
        "family": "forest",
        "sensor": "vlp16",
        "grid": {"kind": "cartesian", "edge_m": 2.0},
        "points_per_voxel": N_POINTS,
        "bias_threshold_m": 0.05,
        "class_names": ["unlabeled", "ground", "trunk", "foliage"],
    }
    meta.update(overrides)
    return meta


def make_tasks(rng: np.random.Generator, n: int, n_frames: int | None, n_points: int = N_POINTS) -> dict:
    """Random values for every task field; ``frame`` indexes ``n_frames`` frames (or the tasks themselves)."""
    tasks = empty_tasks(n, n_points)
    for f in TASK_FIELDS:
        a = tasks[f.name]
        if a.dtype == bool:
            a[...] = rng.random(a.shape) < 0.5
        elif np.issubdtype(a.dtype, np.integer):
            a[...] = rng.integers(0, 4, size=a.shape)
        else:
            a[...] = rng.normal(size=a.shape)
    tasks["frame"][:] = rng.integers(0, n_frames, n) if n_frames else np.arange(n)
    return tasks


def make_frames(rng: np.random.Generator, m: int) -> dict:
    """Random values for every frame field."""
    frames = {}
    for f in FRAME_FIELDS:
        shape = (m, *f.shape)
        if np.issubdtype(np.dtype(f.dtype), np.integer):
            frames[f.name] = rng.integers(0, 100, size=shape).astype(f.dtype)
        else:
            frames[f.name] = rng.normal(size=shape).astype(f.dtype)
    return frames


def make_shards(seed: int, sizes, with_frames: bool = True) -> list[tuple[dict, dict | None]]:
    """One (tasks, frames) pair per shard; ``sizes`` is [(n_tasks, n_frames), ...]."""
    rng = np.random.default_rng(seed)
    out = []
    for n, m in sizes:
        frames = make_frames(rng, m) if with_frames else None
        out.append((make_tasks(rng, n, m if with_frames else None), frames))
    return out


TRAIN_SIZES = [(5, 2), (7, 3), (4, 1), (6, 2)]
VAL_SIZES = [(3, 1), (4, 2)]


def standard_shards():
    """The shards of the standard test dataset: train 4 shards (22 tasks), val 2 shards (7 tasks)."""
    return {"train": make_shards(1, TRAIN_SIZES), "val": make_shards(2, VAL_SIZES)}


def write_dataset(path, shards: dict, order=None, metadata=None, **writer_kwargs) -> str:
    """Write ``{split: [(tasks, frames), ...]}`` with shards in ``order`` (list of (split, i)); return the hash."""
    from voxbench.data import DatasetWriter

    if order is None:
        order = [(s, i) for s in shards for i in range(len(shards[s]))]
    w = DatasetWriter(path, metadata or make_metadata(), **writer_kwargs)
    for split, i in order:
        tasks, frames = shards[split][i]
        w.write_shard(split, i, tasks, frames)
    return w.finalize()


def expected_split(shards: list[tuple[dict, dict | None]]) -> tuple[dict, dict | None]:
    """The split's arrays as the finished file must hold them: shard order, ``frame`` offset by earlier frames."""
    tasks, frames = {}, None
    offsets = np.cumsum([0] + [len(fr["T_correction"]) if fr is not None else len(t["frame"]) for t, fr in shards])
    for f in TASK_FIELDS:
        parts = [t[f.name] + offsets[k] if f.name == "frame" else t[f.name] for k, (t, _) in enumerate(shards)]
        tasks[f.name] = np.concatenate(parts).astype(f.dtype)
    if shards[0][1] is not None:
        frames = {f.name: np.concatenate([fr[f.name] for _, fr in shards]) for f in FRAME_FIELDS}
    return tasks, frames
