"""The regeneration check: a scan pair regenerated from its recipe must be the stored dataset's frame.

Table II (:mod:`voxbench.scan.table`) and the KITTI export (:mod:`voxbench.kitti`) regenerate each pair from its
recipe (:func:`voxbench.tasks.scan_pair`) and compare it with the dataset it claims to be (:func:`check_pair`: the
frames table's poses, and the per-voxel means and counts of that frame's tasks), so a dataset made by another
recipe or code is refused rather than scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Tolerances of the regeneration check (:func:`check_pair`): pose entries (m, or rotation-matrix entries); the
#: means (m) of a voxel whose point counts agree; the share of voxels that must agree (kept in both, same counts).
POSE_ATOL = 1e-9
MEAN_ATOL_M = 1e-5
MIN_AGREEING_SHARE = 0.99


class RegenerationError(ValueError):
    """A regenerated scan pair differs from the stored dataset's frame; the message names both."""


@dataclass
class StoredSplit:
    """What :func:`check_pair` compares a regenerated pair with: one split of a scene dataset.

    where: ``"<dataset id> (<path>), split <name>"`` for messages; frames: the frames table
    (``VoxelSplit.frames()``, rows = frame index); tasks: ``frame``, ``voxel`` (keyframe voxel id),
    ``mean_ref``, ``mean_new`` (keyframe frame, m), ``count_ref``, ``count_new`` per task;
    rows_of: frame -> (n,) int task rows of that frame, in stored order.
    """

    where: str
    frames: dict
    tasks: dict
    rows_of: dict

    @classmethod
    def load(cls, dataset, split: str) -> "StoredSplit":
        """The split ``split`` of ``dataset`` (a path or an id); raises naming the file or split when absent."""
        from voxbench.data import open_dataset

        with open_dataset(dataset) as ds:
            where = f"{ds.metadata.get('dataset_id', '?')} ({ds.path}), split {split!r}"
            if split not in ds.splits:
                raise ValueError(f"{where}: no such split; splits: {ds.splits}")
            frames = ds[split].frames()
            if not frames:
                raise ValueError(f"{where}: no frames table (not a scene dataset)")
            tasks = ds[split].arrays(["frame", "voxel", "mean_ref", "mean_new", "count_ref", "count_new"])
        order = np.argsort(tasks["frame"], kind="stable")
        ids, starts = np.unique(tasks["frame"][order], return_index=True)
        rows_of = dict(zip(ids.tolist(), np.split(order, starts[1:])))
        return cls(where, frames, tasks, rows_of)


def check_pair(pair, stored: StoredSplit, *, min_points: int) -> None:
    """Raise :class:`RegenerationError` unless a regenerated pair is the stored dataset's frame ``pair.frame_index``.

    The same frame regenerated on another machine may differ from the stored one in the last bits of its points, so
    a point on a voxel boundary may fall on the other side (a voxel's count differs by one, or a voxel kept in one
    and dropped in the other); another recipe or code moves the poses and most voxels. The rule:

    1. poses: the frames table's (:func:`voxbench.tasks.frame_poses`: ``T_key_new``, ``T_init``, ``T_converged``)
       equal the pair's to ``POSE_ATOL`` (1e-9) per entry;
    2. voxels: of the keyframe voxels kept by either (those with ``min_points`` points in both scans, the new scan
       placed by ``T_converged``), at least ``MIN_AGREEING_SHARE`` (99 %) agree: kept by both with the same point
       counts in both scans;
    3. means: on the voxels that agree (the same points), the means of both scans equal the stored ones to
       ``MEAN_ATOL_M`` (1e-5 m: float rounding of the points, nothing a recipe changes).

    The message names the dataset, the split and the frame, and what differs.
    """
    from voxbench.tasks import frame_poses
    from voxbench.voxels import voxel_statistics

    row = int(pair.frame_index)
    where = f"{stored.where}, frame {row}"
    n_frames = len(stored.frames["T_world_keyframe"])
    if not 0 <= row < n_frames:
        raise RegenerationError(f"{where}: the frames table has {n_frames} rows")
    poses = frame_poses(stored.frames, row)
    for name in ("T_key_new", "T_init", "T_converged"):
        diff = float(np.abs(np.asarray(getattr(pair, name)) - poses[name]).max())
        if not diff <= POSE_ATOL:
            raise RegenerationError(
                f"{where}: the regenerated pair's {name} differs from the frames table's by {diff:.3g} "
                f"(tolerance {POSE_ATOL:g}); the dataset was made by another recipe or code: regenerate it"
            )
    vox = pair.voxelization
    V = vox.n_voxels
    s_ref = voxel_statistics(pair.points_ref, vox.voxel_of, V)
    placed = pair.points_new @ pair.T_converged[:3, :3].T + pair.T_converged[:3, 3]
    s_new = voxel_statistics(placed, vox.assign(placed), V)
    keep = np.flatnonzero((s_ref.count >= min_points) & (s_new.count >= min_points))
    rows = stored.rows_of.get(row, np.zeros(0, dtype=np.int64))
    t = {k: v[rows] for k, v in stored.tasks.items()}
    voxel = np.asarray(t["voxel"], dtype=np.int64)
    in_both = np.isin(voxel, keep)
    at = np.searchsorted(keep, voxel[in_both])
    same_counts = (s_ref.count[keep][at] == t["count_ref"][in_both]) & (
        s_new.count[keep][at] == t["count_new"][in_both]
    )
    n_union = len(np.union1d(keep, voxel))
    n_agree = int(same_counts.sum())
    if n_union and n_agree < MIN_AGREEING_SHARE * n_union:
        raise RegenerationError(
            f"{where}: the regenerated pair and the dataset agree on {n_agree} of {n_union} voxels "
            f"({100 * n_agree / n_union:.1f}%, at least {100 * MIN_AGREEING_SHARE:g}% must: kept by both with the same "
            f"point counts): {len(keep) - int(in_both.sum())} kept here only, {len(voxel) - int(in_both.sum())} in the "
            f"dataset only, {int(in_both.sum()) - n_agree} with other counts; the scans differ: regenerate the dataset"
        )
    agree = np.flatnonzero(in_both)[same_counts]
    at = at[same_counts]
    for name, ours, theirs in (
        ("mean_ref", s_ref.mean[keep][at], t["mean_ref"][agree]),
        ("mean_new", s_new.mean[keep][at], t["mean_new"][agree]),
    ):
        diff = float(np.abs(ours - theirs).max(initial=0.0))
        if not diff <= MEAN_ATOL_M:
            raise RegenerationError(
                f"{where}: the regenerated pair's {name} differs by {diff:.3g} m (tolerance {MEAN_ATOL_M:g}) in a "
                "voxel of the same points; the scans differ: regenerate the dataset"
            )
