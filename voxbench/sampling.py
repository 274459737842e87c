"""Keyed per-voxel draws: which points of a voxel a task (or a filter's batch) shows, the same whatever else the scan
holds (one owner for the task builder and the solver's filter batches)."""

from __future__ import annotations

import numpy as np

from voxbench import kernels


def sample_per_voxel(
    voxel_of: np.ndarray, voxels: np.ndarray, n: int, key: int, ids: np.ndarray | None = None
) -> np.ndarray:
    """Indices of ``n`` points drawn from each of ``voxels``, each voxel's draws keyed by its identity.

    voxel_of: (P,) int, voxel of each point (-1: none). voxels: (V,) int, voxel ids to sample.
    key: the draw's key (an int in [0, 2**63), one per unit and point set). ids: (V,) int, what
    names each voxel whatever else the scan holds (its grid cell; default ``voxels``).
    Returns (V, n) int64 indices into the points. A voxel with at least ``n`` points is
    sampled without replacement; a smaller one keeps all its points and fills the rest
    by drawing with replacement (its count is stored, so estimators can tell). A voxel's
    sample depends on its own points (in index order), ``key`` and its id only: a point
    that lands in another voxel changes those two voxels' samples and no other.
    """
    voxels = np.asarray(voxels, dtype=np.int64)
    ids = voxels if ids is None else np.asarray(ids, dtype=np.int64)
    pos = np.full(int(max(voxel_of.max(initial=-1), voxels.max(initial=-1))) + 2, -1, dtype=np.int64)
    pos[voxels] = np.arange(len(voxels))
    slot = np.where(voxel_of >= 0, pos[np.maximum(voxel_of, 0)], -1)
    member = np.flatnonzero(slot >= 0)
    members = member[np.argsort(slot[member], kind="stable")]  # by voxel, each in index order
    counts = np.bincount(slot[member], minlength=len(voxels))
    if np.any(counts == 0):
        raise ValueError("sample_per_voxel: a requested voxel has no points")
    starts = np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64)
    return kernels.keyed_sample(members, starts, counts.astype(np.int64), ids.astype(np.uint64), int(n), int(key))


def draw_key(rng: np.random.Generator) -> int:
    """A key for :func:`sample_per_voxel` (and other keyed draws): one draw of ``rng``, whatever follows."""
    return int(rng.integers(0, 2**63, dtype=np.int64))
