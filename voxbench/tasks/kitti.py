"""The kitti family: tasks cut from any folder in the KITTI odometry layout (see :mod:`voxbench.kitti`).

A unit is one scan pair of a sequence (:func:`kitti_pair`), cut into the keyframe's voxels as a scene pair is
(:func:`voxbench.tasks.pairs.cut_voxels`, :func:`build_kitti_unit`); the causes that need the scene's meshes
and motions are NaN. Also the family's dataset metadata (:func:`kitti_metadata`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voxbench import exact
from voxbench.recipes import Recipe
from voxbench.tasks.pairs import (
    PairPlacements,
    _check_pair_index,
    cut_voxels,
    empty_pair_unit,
    make_grid,
    pair_frame_table,
    pair_placements,
)
from voxbench.tasks.units import Unit, dominant_label, fill_labels, finish_tasks, grouped_mean, unit_rng


#: Neighbours of a return whose covariance gives its local normal (the kitti family's incidence).
NORMAL_NEIGHBOURS = 10


def local_incidence(points: np.ndarray, k: int = NORMAL_NEIGHBOURS) -> np.ndarray:
    """Incidence angle of each return from its local normal -> (P,) float64, rad in [0, pi/2].

    points: (P, 3) float, sensor frame (the beam of a return runs from the origin to it), m. The
    normal of a return is the least-variance axis of its ``k`` nearest returns (itself included);
    the incidence is the angle between that normal and the beam, ``arccos(|n . p| / |p|)``. What
    the scene family reads from the mesh (``Scan.incidence_rad``), estimated from the points alone.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < k:
        return np.full(len(pts), np.nan)
    _, nb = cKDTree(pts).query(pts, k=k)
    local = pts[nb] - pts[nb].mean(axis=1, keepdims=True)  # (P, k, 3)
    cov = np.einsum("pki,pkj->pij", local, local)
    normal = exact.eigh3(cov)[1][:, :, 0]  # eigenvalues ascending: the first axis is the normal
    beam = pts / np.maximum(np.linalg.norm(pts, axis=1, keepdims=True), 1e-12)
    return exact.arccos(np.clip(np.abs(np.einsum("pi,pi->p", normal, beam)), 0.0, 1.0))


@dataclass
class KittiPair(PairPlacements):
    """One scan pair of a ``kitti``-family recipe, as :func:`build_kitti_unit` cuts it into tasks.

    points_ref: (P, 3) float64 keyframe points, its velodyne frame (the .bin's float32 values), m;
    points_new: (Q, 3) the new scan's, its velodyne frame. labels_ref, labels_new: (P,), (Q,) uint32
    SemanticKITTI-style labels or None. T_world_keyframe, T_world_new: (4, 4) velodyne poses
    (``Tr^-1 P Tr`` of the poses file); the placements (``T_key_new``, ``T_perturbation``, ``T_init``,
    ``T_correction``, ``T_residual``, ``T_converged``, ``T_converged_correction``) have the meaning of
    :class:`ScanPair`'s and come from the same random streams. grid, voxelization: as there.
    sequence: the KITTI sequence number; keyframe_scan: the keyframe's scan index; time_s: its time
    (``times.txt``, or ``keyframe_scan / 10`` s without one); speed_mps: the pose difference over the
    pair divided by its time difference; space: the folder's :class:`voxbench.kitti.LabelSpace`.
    """

    points_ref: np.ndarray
    points_new: np.ndarray
    labels_ref: np.ndarray | None
    labels_new: np.ndarray | None
    T_world_keyframe: np.ndarray
    T_world_new: np.ndarray
    grid: object
    voxelization: object
    frame_index: int
    sequence: int
    keyframe_scan: int
    time_s: float
    speed_mps: float
    space: object


def kitti_root(recipe: Recipe):
    """The folder a kitti-family recipe reads: ``source.path``, relative to the recipe file's folder."""
    from pathlib import Path

    root = Path(recipe.source.path).expanduser()
    if not root.is_absolute() and recipe.path and Path(recipe.path).is_file():
        root = Path(recipe.path).resolve().parent / root
    return root


def kitti_sequences(recipe: Recipe, split: str) -> tuple:
    """The sequence ids (``"07"``) of a kitti-family recipe's split."""
    from voxbench.data.kitti import sequence_id

    key = {"test": "sequences", "train": "train_sequences", "val": "val_sequences"}[split]
    return tuple(sequence_id(s) for s in getattr(recipe.source, key))


def kitti_pair(recipe: Recipe, split: str, index: int) -> KittiPair:
    """Scan pair ``index`` of a kitti-family recipe's split, read from its folder.

    The keyframe is scan ``k`` of the split's sequence ``i`` (``i, k = divmod(index,
    source.frames_per_sequence)``), the new scan ``k + source.frame_stride``: the numbering of
    :func:`scan_pair`. ``T_key_new`` comes from the ground-truth poses, ``T_perturbation`` and
    ``T_residual`` from the unit's stream, as the scene family draws them (the same seed and index
    give the same perturbations). Raises :class:`voxbench.kitti.KittiFormatError` naming the file
    for a bad folder, a sequence without poses, or a pair past the sequence's last scan.
    """
    from voxbench.data.kitti import KittiFormatError, cached_sequence, label_space

    _check_pair_index(recipe, "kitti", "kitti_pair", split, index)
    src = recipe.source
    which, k = divmod(int(index), src.frames_per_sequence)
    root = kitti_root(recipe)
    seq = cached_sequence(root, kitti_sequences(recipe, split)[which])
    poses = seq.need_poses()
    j = k + src.frame_stride
    if j >= len(seq):
        raise KittiFormatError(
            f"{root / 'sequences' / seq.sequence}: pair {index} of split {split!r} needs scan {j}, "
            f"the sequence has {len(seq)} (scans 0-{len(seq) - 1}); lower source.frames_per_sequence "
            f"or splits.{split}"
        )
    points_ref, points_new = seq.points(k), seq.points(j)
    placements = pair_placements(recipe, split, index, exact.matmul(exact.rigid_inverse(poses[k]), poses[j]))
    T_key_new = placements["T_key_new"]
    times = seq.times if seq.times is not None else np.arange(len(seq)) / 10.0
    dt = float(times[j] - times[k])
    speed = exact.norm(T_key_new[:3, 3]) / dt if dt > 0 else float("nan")
    grid = make_grid(recipe)
    return KittiPair(
        points_ref=points_ref,
        points_new=points_new,
        labels_ref=seq.labels(k, len(points_ref)),
        labels_new=seq.labels(j, len(points_new)),
        T_world_keyframe=poses[k],
        T_world_new=poses[j],
        **placements,
        grid=grid,
        voxelization=grid.fit(points_ref),
        frame_index=int(index),
        sequence=int(seq.sequence),
        keyframe_scan=k,
        time_s=float(times[k]),
        speed_mps=speed,
        space=label_space(root),
    )


def build_kitti_unit(recipe: Recipe, split: str, index: int) -> Unit:
    """``kitti``: one scan pair of a KITTI-layout folder (:func:`kitti_pair`) cut into keyframe voxels.

    The voxels, points, ``U``, ``L``, ``t_true`` and D2D estimates are the scene family's
    (:func:`cut_voxels`, the same placements). Causes: ``range_m`` as there; ``incidence_rad`` from
    local normals (:func:`local_incidence`); with ``labels/`` ``class_id`` (dominant class of the
    keyframe's returns, in the folder's label space), ``foliage_share`` and ``moving_share``, else
    NaN (``class_id`` -1). ``overlap`` and ``sweep_smear_m`` need the scene's meshes and motions:
    NaN, unavailable, never invented.
    """
    n = recipe.dataset.points_per_voxel
    rng = unit_rng(recipe, split, index)
    pair = kitti_pair(recipe, split, index)
    cut = cut_voxels(recipe, pair, rng)
    keep, dropped = cut.keep, cut.dropped
    frames = pair_frame_table(pair, pair.T_world_keyframe, pair.T_world_new, cut, n)
    if len(keep) == 0:
        return empty_pair_unit(frames, n, dropped)
    K, nan = len(keep), np.full(len(keep), np.nan)
    values = {
        **cut.values,
        "overlap": nan,
        "sweep_smear_m": nan,
        "incidence_rad": grouped_mean(local_incidence(pair.points_ref), cut.v_ref, K),
    }
    if pair.labels_ref is None:
        values.update(moving_share=nan, foliage_share=nan, class_id=np.full(K, -1))
    else:
        space, both_v = pair.space, np.concatenate([cut.v_ref, cut.v_new])
        both = np.concatenate([pair.labels_ref, pair.labels_new])
        values.update(
            moving_share=grouped_mean(space.moving_mask(both).astype(np.float64), both_v, K),
            foliage_share=grouped_mean(space.foliage_mask(both).astype(np.float64), both_v, K),
            class_id=dominant_label(space.classes(pair.labels_ref), cut.v_ref, K, len(space.names)),
        )
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, K, n), frames, dropped)


def kitti_metadata(recipe: Recipe) -> dict:
    """The dataset metadata fields of a kitti-family dataset: the label space's class names, the causes it cannot
    compute, and the source folder's own record (an export's voxbench.json) when it has one. (Its grid is the
    recipe's and it has no simulated sensor: its record in :mod:`voxbench.families` says so.)"""
    import json

    from voxbench.data.kitti import VOXBENCH_JSON, label_space

    root = kitti_root(recipe)
    record = json.loads((root / VOXBENCH_JSON).read_text()) if (root / VOXBENCH_JSON).is_file() else None
    return {
        "class_names": list(label_space(root).names),
        "unavailable_causes": ["overlap", "sweep_smear_m"],
        "kitti_source": {
            "voxbench_export": None
            if record is None
            else {k: record.get(k) for k in ("dataset_id", "content_hash", "split", "compensation", "sensor")}
        },
        "provenance": {"kitti_folder": str(root)},
    }  # the folder's path is not part of the content hash
