"""What the scene and kitti families share: a scan pair's placements and its cut into the keyframe's voxels.

The grid of the recipe (:func:`make_grid`), the placements drawn for a pair (:class:`PairPlacements`,
:func:`pair_placements`: the scan-level ``T_init`` and the converged placement the tasks are binned at), the
truth of a voxel (:func:`translation_at`), the voxel cut (:func:`cut_voxels`) and the pair's frames-table row
(:func:`pair_frame_table`, read back by :func:`frame_poses`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench import d2d, exact
from voxbench.data.schema import FRAME_FIELDS
from voxbench.pose import make_pose
from voxbench.recipes import Recipe
from voxbench.sampling import draw_key, sample_per_voxel
from voxbench.tasks.units import SPLIT_KEYS, Unit, empty_unit, unit_rng


def make_grid(recipe: Recipe):
    """The recipe's voxel grid."""
    from voxbench.voxels import CartesianGrid, SphericalGrid

    g = recipe.grid
    if g.kind == "cartesian":
        return CartesianGrid(edge_m=g.edge_m, min_points=g.min_points)
    return SphericalGrid(
        fid=g.fid,
        elevation_span_rad=(np.deg2rad(g.elevation_min_deg), np.deg2rad(g.elevation_max_deg)),
        min_range_m=g.min_range_m,
        gap_m=g.gap_m,
        pad_m=g.pad_m,
        min_points=g.min_points,
    )


def random_perturbation(sigma_t_m, sigma_rot_deg, rng: np.random.Generator) -> np.ndarray:
    """A small random rigid transform (4, 4): translation ~ N(0, sigma_t^2), roll/pitch/yaw ~ N(0, sigma^2)."""
    rot = Rotation.from_euler("xyz", np.deg2rad(np.asarray(sigma_rot_deg) * rng.standard_normal(3))).as_matrix()
    return make_pose(rot, np.asarray(sigma_t_m) * rng.standard_normal(3))


def perturbed_placement(T_keyframe_new: np.ndarray, T_perturbation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the new scan is placed, and the correction that undoes the perturbation.

    T_keyframe_new: (4, 4) true pose of the new sensor in the keyframe frame.
    T_perturbation: (4, 4) initial-estimate error, applied in the new sensor's frame.
    Returns ``T_init = T_keyframe_new @ T_perturbation`` (the pose the new scan is placed by)
    and ``T_correction`` with ``T_correction @ T_init = T_keyframe_new``: applied to the
    placed points (keyframe frame), it aligns them with the keyframe.
    """
    T_init = exact.matmul(T_keyframe_new, T_perturbation)
    return T_init, exact.matmul(T_keyframe_new, exact.rigid_inverse(T_init))


def translation_at(T_correction: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Displacement (B, 3) that ``T_correction`` gives each of ``points`` (B, 3): R p + t - p.

    At a voxel's new-scan mean this is ``t_true``: adding it to the new points moves
    their mean exactly where the rigid correction moves it.
    """
    return exact.transform(points, T_correction) - points


_PERTURBATION_STREAM = 4  # a scan pair's T_perturbation and T_residual (after the streams of voxbench.tasks.units)


@dataclass
class PairPlacements:
    """The true pose of a scan pair and the placements drawn for it (scene and kitti families).

    T_key_new: (4, 4) true pose of the new sensor in the keyframe frame (reference times).
    T_perturbation: (4, 4) scan-level initial-estimate error (new sensor frame).
    T_init: (4, 4) ``T_key_new @ T_perturbation``, where a scan-level solve starts.
    T_correction: (4, 4) ``T_key_new @ inv(T_init)``: applied to the scan placed by ``T_init``, aligns it.
    T_residual: (4, 4) the placement error of the per-voxel tasks (``perturbation.residual_*`` times
        the pair's ``placement_scale``).
    T_converged: (4, 4) ``T_key_new @ T_residual``, the placement the per-voxel tasks are binned at.
    T_converged_correction: (4, 4) ``T_key_new @ inv(T_converged)``; the frames table's ``T_correction``.
    placement_scale: the factor drawn for this pair (``perturbation.placement_scale``, log-uniform).
    placement_sigma_m: ``placement_scale * residual_translation_sigma_m[0]``, the pair's horizontal
        placement sigma, m (the frames table's ``placement_sigma_m``; its band: :func:`voxbench.evaluation.placement_band`).
    """

    T_key_new: np.ndarray
    T_perturbation: np.ndarray
    T_init: np.ndarray
    T_correction: np.ndarray
    T_residual: np.ndarray
    T_converged: np.ndarray
    T_converged_correction: np.ndarray
    placement_scale: float
    placement_sigma_m: float


def placement_scale(scale_range, rng: np.random.Generator) -> float:
    """A factor log-uniform over ``scale_range`` = (min, max), one uniform drawn from ``rng``; ``min`` itself,
    nothing drawn, when the two are equal (so a recipe with a constant scale draws what it drew before the
    range existed)."""
    lo, hi = float(scale_range[0]), float(scale_range[1])
    if lo == hi:
        return lo
    log_lo, log_hi = exact.log(np.float64(lo)), exact.log(np.float64(hi))
    return float(exact.exp(log_lo + rng.random() * (log_hi - log_lo)))


def pair_placements(recipe: Recipe, split: str, index: int, T_key_new: np.ndarray) -> dict:
    """The :class:`PairPlacements` fields of unit ``index``: ``T_perturbation``, the placement scale, then
    ``T_residual`` drawn from the unit's own stream (``perturbation.*``), composed with the true ``T_key_new`` (4, 4)."""
    pert = recipe.perturbation
    rng = unit_rng(recipe, split, index, _PERTURBATION_STREAM)
    T_pert = random_perturbation(pert.translation_sigma_m, pert.rotation_sigma_deg, rng)
    scale = placement_scale(pert.placement_scale, rng)
    T_res = random_perturbation(
        scale * np.asarray(pert.residual_translation_sigma_m), scale * np.asarray(pert.residual_rotation_sigma_deg), rng
    )
    T_init, T_corr = perturbed_placement(T_key_new, T_pert)
    T_conv, T_conv_corr = perturbed_placement(T_key_new, T_res)
    return {
        "T_key_new": T_key_new,
        "T_perturbation": T_pert,
        "T_init": T_init,
        "T_correction": T_corr,
        "T_residual": T_res,
        "T_converged": T_conv,
        "T_converged_correction": T_conv_corr,
        "placement_scale": scale,
        "placement_sigma_m": scale * float(pert.residual_translation_sigma_m[0]),
    }


def _check_pair_index(recipe: Recipe, family: str, caller: str, split: str, index: int) -> None:
    """The family, split and pair index a scan-pair builder was asked for, checked: ValueError or IndexError naming them."""
    if recipe.dataset.family != family:
        raise ValueError(
            f"{recipe.path}: {caller} needs a {family}-family recipe, got family {recipe.dataset.family!r}"
        )
    if split not in SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; expected one of {list(SPLIT_KEYS)}")
    size = getattr(recipe.splits, split)
    if not 0 <= int(index) < size:
        raise IndexError(f"{recipe.path}: scan pair {index} outside split {split!r} of {size} pairs")


def frame_poses(frames: dict, row: int) -> dict:
    """The poses of row ``row`` of a scene split's frames table (``VoxelSplit.frames()``) -> dict of (4, 4).

    ``T_key_new`` (true pose of the new sensor in the keyframe frame), ``T_init`` (the scan-level
    initial estimate, ``T_key_new @ T_perturbation``), ``T_init_correction``
    (``T_key_new @ inv(T_init)``, :attr:`ScanPair.T_correction`), ``T_residual`` and
    ``T_converged`` (the tasks' placement, whose correction is the table's ``T_correction``).
    """
    T_key_new = exact.matmul(exact.rigid_inverse(frames["T_world_keyframe"][row]), frames["T_world_new"][row])
    T_init = exact.matmul(T_key_new, frames["T_perturbation"][row])
    T_converged = exact.matmul(exact.rigid_inverse(frames["T_correction"][row]), T_key_new)
    return {
        "T_key_new": T_key_new,
        "T_init": T_init,
        "T_init_correction": exact.matmul(T_key_new, exact.rigid_inverse(T_init)),
        "T_converged": T_converged,
        "T_residual": exact.matmul(exact.rigid_inverse(T_key_new), T_converged),
    }


@dataclass
class VoxelCut:
    """A scan pair cut into the keyframe's voxels, everything but the causes (shared by the scene and kitti families).

    values: task field -> (K, ...) array for every field of ``TASK_FIELDS`` but the causes and the
    derived truth (:func:`fill_labels`); keep: (K,) int64 keyframe voxel ids kept; v_ref: (P,) int64,
    row in ``keep`` of each keyframe point (-1: none); v_new: (Q,) the same for the placed new scan;
    dropped: reason -> voxels dropped.
    """

    values: dict
    keep: np.ndarray
    v_ref: np.ndarray
    v_new: np.ndarray
    dropped: dict


def cut_voxels(recipe: Recipe, pair, rng: np.random.Generator) -> VoxelCut:
    """The voxel tasks of one scan pair: statistics, ``U``, ``L``, N sampled points, ``t_true``, D2D.

    pair: a :class:`ScanPair` or any object with ``points_ref`` (P, 3) keyframe frame, ``points_new``
    (Q, 3) new sensor frame, ``T_converged`` (the placement of the new scan), ``T_converged_correction``
    and ``voxelization`` (``grid.fit(points_ref)``). The new scan is placed by ``T_converged`` and put
    in the keyframe's voxels; voxels with fewer than ``grid.min_points`` points in either scan are
    dropped; ``recipe.dataset.points_per_voxel`` points are sampled from each scan by ``rng`` (keyframe
    first); ``t_true`` is the correction's displacement at each voxel's new-scan mean.
    """
    from voxbench.voxels import compact_mask, eigen_axes, voxel_statistics

    n, vox = recipe.dataset.points_per_voxel, pair.voxelization
    # the tasks' new scan where a converged solver sees it: the truth composed with the residual
    x_ref = pair.points_ref
    x_new = exact.transform(pair.points_new, pair.T_converged)
    # put the new scan in the keyframe's voxels
    vox_new = vox.assign(x_new)
    n_vox = len(vox.centers)
    s_ref = voxel_statistics(x_ref, vox.voxel_of, n_vox)
    s_new = voxel_statistics(x_new, vox_new, n_vox)
    # keep voxels with enough points in both scans
    keep = np.flatnonzero((s_ref.count >= recipe.grid.min_points) & (s_new.count >= recipe.grid.min_points))
    dropped = {"too_few_points": int(n_vox - len(keep))}
    if n_vox == 0:  # why a scan pair gives no candidate at all (counted once per pair; the reasons of an empty split)
        reason = (
            "keyframe_without_returns"
            if len(x_ref) == 0
            else f"keyframe_without_a_voxel_of_{recipe.grid.min_points}_points"
        )
        dropped[reason] = 1
    remap = np.full(n_vox + 1, -1, dtype=np.int64)  # the last slot: points in no voxel (also when there is none)
    remap[keep] = np.arange(len(keep))
    v_ref, v_new = remap[np.where(vox.voxel_of < 0, n_vox, vox.voxel_of)], remap[np.where(vox_new < 0, n_vox, vox_new)]
    if len(keep) == 0:
        return VoxelCut({}, keep, v_ref, v_new, dropped)
    eigvals, U = eigen_axes(s_ref.cov[keep])
    mean_ref, mean_new = s_ref.mean[keep], s_new.mean[keep]
    L = compact_mask(vox.subset(keep), mean_ref, eigvals, U)
    # sample N points per voxel in each scan, in the voxel-local frame
    i_ref = sample_per_voxel(vox.voxel_of, keep, n, draw_key(rng), ids=vox.cell[keep])
    i_new = sample_per_voxel(vox_new, keep, n, draw_key(rng), ids=vox.cell[keep])
    p_ref = x_ref[i_ref] - mean_ref[:, None, :]
    p_new = x_new[i_new] - mean_ref[:, None, :]
    # truth: the residual correction's displacement at the new points' mean
    t_true = translation_at(pair.T_converged_correction, mean_new)
    values = {
        "points_ref": p_ref,
        "points_new": p_new,
        "U": U,
        "eigvals": eigvals,
        "L": L,
        "mean_ref": mean_ref,
        "mean_new": mean_new,
        "cov_ref": s_ref.cov[keep],
        "cov_new": s_new.cov[keep],
        "bounds_lo": vox.bounds_lo[keep],
        "bounds_hi": vox.bounds_hi[keep],
        "center": vox.centers[keep],
        "d2d_full": d2d.d2d_estimate(mean_ref, mean_new),
        "d2d_sampled": p_ref.mean(axis=1) - p_new.mean(axis=1),
        "count_ref": s_ref.count[keep],
        "count_new": s_new.count[keep],
        "frame": np.zeros(len(keep)),
        "voxel": keep,
        "t_true": t_true,
        "range_m": np.linalg.norm(mean_ref, axis=1),
    }
    return VoxelCut(values, keep, v_ref, v_new, dropped)


def frame_table(row: dict, n_points: int) -> dict:
    """One frames-table row (field -> value) as (1, ...) arrays of ``FRAME_FIELDS``' dtypes."""
    return {
        f.name: np.asarray(row[f.name], dtype=f.dtype).reshape(1, *f.concrete_shape(n_points)) for f in FRAME_FIELDS
    }


def pair_frame_table(pair, T_world_keyframe: np.ndarray, T_world_new: np.ndarray, cut: VoxelCut, n: int) -> dict:
    """The one-row frames table of a scan pair cut into ``cut`` (scene and kitti families): its placements,
    the keyframe's and new scan's world poses (4, 4), time, speed, voxels kept and dropped, sequence."""
    return frame_table(
        {
            "T_correction": pair.T_converged_correction,
            "T_world_keyframe": T_world_keyframe,
            "T_world_new": T_world_new,
            "T_perturbation": pair.T_perturbation,
            "time_s": pair.time_s,
            "speed_mps": pair.speed_mps,
            "n_voxels": len(cut.keep),
            "n_dropped": cut.dropped["too_few_points"],
            "sequence": pair.sequence,
            "placement_sigma_m": pair.placement_sigma_m,
        },
        n,
    )


def empty_pair_unit(frames: dict, n: int, dropped: dict) -> Unit:
    """A scan pair without a task: its frames row is kept (the pair exists), ``dropped`` says why."""
    unit = empty_unit(n, True, dropped)
    unit.frames = frames
    return unit
