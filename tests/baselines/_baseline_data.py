"""Small synthetic voxbench datasets for the estimator and baseline tests, written with the real DatasetWriter."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from voxbench.data import DatasetWriter, open_dataset
from voxbench.data.schema import FRAME_FIELDS
from voxbench.estimators import synthetic_tasks


def frames_table(tasks: dict) -> dict:
    """One frames row per frame of ``tasks`` (frame ids 0..F-1): T_correction = the frame's t_true, identity rotation."""
    frame = tasks["frame"]
    n = int(frame.max()) + 1
    rows = {f.name: np.zeros((n, *f.shape), dtype=f.dtype) for f in FRAME_FIELDS}
    for name in ("T_correction", "T_world_keyframe", "T_world_new", "T_perturbation"):
        rows[name][:] = np.eye(4)
    first = np.unique(frame, return_index=True)[1]
    rows["T_correction"][:, :3, 3] = tasks["t_true"][first]
    rows["n_voxels"][:] = np.bincount(frame, minlength=n)
    return rows


def write_dataset(path: Path, splits: dict[str, dict], name: str = "estimator-test", **metadata) -> Path:
    """Write ``{split: tasks}`` (synthetic tasks, frame ids 0..F-1 per split) as one shard each; return the path.
    ``metadata``: more keys of the metadata record (e.g. ``definition_digest``)."""
    n_points = next(iter(splits.values()))["points_ref"].shape[1]
    meta = {
        "dataset_id": f"voxbench/{name}-v1",
        "recipe": f'name = "{name}"\n',
        "seed": 0,
        "family": "objects",
        "sensor": "synthetic",
        "grid": {"kind": "cartesian", "edge_m": 2.0},
        "points_per_voxel": n_points,
        "bias_threshold_m": 0.05,
        **metadata,
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        writer = DatasetWriter(path, meta, resume=False, compression=None)
        for split, tasks in splits.items():
            writer.write_shard(split, 0, tasks, frames_table(tasks))
        writer.finalize()
    return Path(path)


def shadowed_dataset(
    path: Path,
    *,
    n_train: int,
    n_val: int,
    n_test: int,
    seed: int = 0,
    n_points: int = 32,
    t_sigma_m: float = 0.25,
    shadowed_share: float = 1.0,
):
    """A dataset of object tasks, ``shadowed_share`` of them shadowed (the new scan sees half of each
    object), the rest fully seen (shadowed ones last); returns the open VoxelDataset."""
    rng = np.random.default_rng(seed)

    def make(n):
        k = int(round(n * shadowed_share))
        parts = [
            synthetic_tasks(m, 1, rng, n_points=n_points, shadowed=sh, t_sigma_m=t_sigma_m)
            for m, sh in ((n - k, False), (k, True))
            if m
        ]
        out = {f: np.concatenate([p[f] for p in parts]) for f in parts[0]}
        out["frame"] = np.arange(n, dtype=np.int32)
        return out

    write_dataset(path, {"train": make(n_train), "val": make(n_val), "test": make(n_test)})
    return open_dataset(path)


def compact_rms(translation: np.ndarray, arrays: dict) -> float:
    """RMS over tasks of |L U^T (translation - t_true)|, m."""
    e = np.einsum("bji,bj->bi", arrays["U"], translation - arrays["t_true"]) * arrays["L"]
    return float(np.sqrt((e**2).sum(axis=1).mean()))
