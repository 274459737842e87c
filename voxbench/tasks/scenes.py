"""The scene family (forest, city, residential: the paper's Experiment II and KITTI voxels): scan pairs of a drive.

Scene family, one scan pair, top to bottom (see :func:`scan_pair` and :func:`build_scene_unit`):
scene -> trajectory -> keyframe and new scans -> motion compensation (``scene.compensation``)
-> voxelise the keyframe -> place the new scan where a converged solver sees it (the true
pose composed with a small residual perturbation) -> put its points in the keyframe's voxels
-> statistics, ``U``, ``L`` -> drop thin voxels -> sample N points per voxel -> truth, D2D
estimates, bias label, causes.

Per-voxel scene tasks are cut where the voxel filter sees them, near convergence (the paper
runs it from ICET's iteration 7): the new scan is placed by ``T_keyframe_new @ T_residual``,
``T_residual`` a random error of converged size (``perturbation.residual_*``), and ``t_true``
is the displacement of the residual correction at each voxel's new-scan mean. The scan-level
initial estimate ``T_init = T_keyframe_new @ T_perturbation`` (``perturbation.translation_sigma_m``,
``rotation_sigma_deg``), where a scan solve starts, is in the frames table and in
:class:`ScanPair`.

How the sweeps are motion compensated (and the reference times): :mod:`voxbench.tasks.compensation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from voxbench import exact
from voxbench.recipes import Recipe
from voxbench.scenes.base import FOLIAGE_CLASS_IDS, SEMANTIC_ID
from voxbench.tasks.compensation import compensated_points, compensation_velocity, scan_smear
from voxbench.tasks.pairs import (
    PairPlacements,
    _check_pair_index,
    cut_voxels,
    empty_pair_unit,
    make_grid,
    pair_frame_table,
    pair_placements,
)
from voxbench.tasks.units import (
    _SCAN_STREAM,
    _SCENE_STREAM,
    _TRAJECTORY_STREAM,
    Unit,
    dominant_label,
    fill_labels,
    finish_tasks,
    grouped_mean,
    recipe_sensor,
    surface_keys,
    unit_rng,
)


_SCENE_CACHE: dict = {}


def _build_scene_and_trajectory(recipe: Recipe, split: str, sequence: int):
    from voxbench.scenes.registry import scene_generator
    from voxbench.scenes.trajectories import drive_scene

    sc = recipe.scene
    make = scene_generator(sc.generator)
    scene_seed = int(unit_rng(recipe, split, sequence, _SCENE_STREAM).integers(2**31))
    scene = make(scene_seed, **sc.params)
    duration = sc.start_s + (sc.frames_per_sequence + sc.frame_stride + 1) / sc.scan_rate_hz  # + one sweep
    speed = sc.speed_mps[0] if sc.speed_mps[0] == sc.speed_mps[1] else tuple(sc.speed_mps)
    # along the road, in the ego lane, at the road's height (the scene's info says where those are)
    trajectory = drive_scene(
        scene,
        duration,
        speed_profile_mps=speed,
        mount_height_m=recipe_sensor(recipe).mount_height_m,
        rng=unit_rng(recipe, split, sequence, _TRAJECTORY_STREAM),
    )
    return scene, trajectory


def scene_and_trajectory(recipe: Recipe, split: str, sequence: int):
    """The scene and sensor trajectory of one sequence (built once per process and cached)."""
    key = (recipe.text, split, sequence)
    if key not in _SCENE_CACHE:
        if len(_SCENE_CACHE) >= 2:  # a worker moves through sequences in order: keep the latest
            _SCENE_CACHE.pop(next(iter(_SCENE_CACHE)))
        _SCENE_CACHE[key] = _build_scene_and_trajectory(recipe, split, sequence)
    return _SCENE_CACHE[key]


_SCAN_CACHE: dict = {}


def sequence_scan(recipe: Recipe, split: str, sequence: int, scan_index: int):
    """Scan ``scan_index`` of a sequence; its noise comes from its own stream, so the scan is
    the same whether it serves as a keyframe or as a new scan."""
    key = (recipe.text, split, sequence, scan_index)
    if key not in _SCAN_CACHE:
        from voxbench.sim.lidar import simulate_scan

        scene, trajectory = scene_and_trajectory(recipe, split, sequence)
        stream = _SCAN_STREAM + 1000 * (1 + sequence)
        rng = unit_rng(recipe, split, scan_index, stream)
        t0 = recipe.scene.start_s + scan_index / recipe.scene.scan_rate_hz
        if len(_SCAN_CACHE) > 4:
            _SCAN_CACHE.pop(next(iter(_SCAN_CACHE)))
        _SCAN_CACHE[key] = simulate_scan(scene, recipe_sensor(recipe), trajectory, t0, rng)
    return _SCAN_CACHE[key]


@dataclass
class ScanPair(PairPlacements):
    """One scan pair of the scene family, as :func:`build_scene_unit` cuts it into tasks.

    points_ref: (P, 3) float64, keyframe returns, keyframe sensor frame at its reference time
        (``key_scan.t0``), with the recipe's motion compensation (``compensation``), m.
    points_new: (Q, 3) float64, new-scan returns, new sensor frame at its reference time, same
        compensation, m. The new scan placed by a pose T is ``points_new @ T[:3, :3].T + T[:3, 3]``
        (keyframe frame).
    The placements (``T_key_new``, ``T_perturbation``, ``T_init``, ``T_correction``, ``T_residual``,
    ``T_converged``, ``T_converged_correction``): see :class:`PairPlacements`.
    grid: the recipe's grid (:func:`make_grid`); voxelization: ``grid.fit(points_ref)``.
    key_scan, new_scan: the raw :class:`voxbench.sim.lidar.Scan` s (``actor``, ``semantic``, ``time_s``...,
        row for row with ``points_ref`` / ``points_new``).
    scene, trajectory: the sequence's scene and sensor trajectory (``T_world_sensor``).
    frame_index: row of the split's frames table (the unit index); sequence: its sequence;
    keyframe_scan: index of the keyframe scan in the sequence; time_s: keyframe reference time, s;
    speed_mps: sensor speed then, m/s; compensation: the recipe's mode.
    """

    points_ref: np.ndarray
    points_new: np.ndarray
    grid: object
    voxelization: object
    key_scan: object
    new_scan: object
    scene: object
    trajectory: object
    frame_index: int
    sequence: int
    keyframe_scan: int
    time_s: float
    speed_mps: float
    compensation: str


def scan_pair(recipe: Recipe, split: str, index: int) -> ScanPair:
    """Scan pair ``index`` of ``split`` (a scene-family recipe), deterministic from the recipe.

    The pair's keyframe is scan ``k`` of sequence ``s`` (``s, k = divmod(index,
    scene.frames_per_sequence)``), the new scan is ``k + scene.frame_stride``; both are motion
    compensated by ``scene.compensation``. ``T_perturbation`` and ``T_residual`` come from the
    unit's own stream. These are the scans, poses and voxels :func:`build_scene_unit` cuts into
    tasks (row ``index`` of the split's frames table). Raises ValueError for another family or
    split, IndexError for an index outside the split.
    """
    _check_pair_index(recipe, "scene", "scan_pair", split, index)
    sc = recipe.scene
    sequence, k = divmod(int(index), sc.frames_per_sequence)
    interval = 1.0 / sc.scan_rate_hz
    # scene, trajectory and the two scans, motion compensated
    scene, trajectory = scene_and_trajectory(recipe, split, sequence)
    key, new = sequence_scan(recipe, split, sequence, k), sequence_scan(recipe, split, sequence, k + sc.frame_stride)
    points_ref = compensated_points(key, trajectory, sc.compensation, interval)
    points_new = compensated_points(new, trajectory, sc.compensation, interval)
    # the true pose, the scan-level initial estimate and the converged placement
    placements = pair_placements(recipe, split, index, exact.matmul(exact.rigid_inverse(key.pose), new.pose))
    grid = make_grid(recipe)
    return ScanPair(
        points_ref=points_ref,
        points_new=points_new,
        **placements,
        grid=grid,
        voxelization=grid.fit(points_ref),
        key_scan=key,
        new_scan=new,
        scene=scene,
        trajectory=trajectory,
        frame_index=int(index),
        sequence=sequence,
        keyframe_scan=k,
        time_s=float(key.t0),
        speed_mps=exact.norm(trajectory.velocity_at([key.t0])[0]),
        compensation=sc.compensation,
    )


def build_scene_unit(recipe: Recipe, split: str, index: int) -> Unit:
    """One scan pair of a sequence (:func:`scan_pair`), cut into keyframe voxels (see the module docstring)."""
    sc, n = recipe.scene, recipe.dataset.points_per_voxel
    rng = unit_rng(recipe, split, index)
    # the two compensated scans, the true pose and the placements
    pair = scan_pair(recipe, split, index)
    key, new = pair.key_scan, pair.new_scan
    cut = cut_voxels(recipe, pair, rng)
    keep, dropped = cut.keep, cut.dropped
    frames = pair_frame_table(pair, key.pose, new.pose, cut, n)
    if len(keep) == 0:
        return empty_pair_unit(frames, n, dropped)
    # causes
    v_ref, v_new = cut.v_ref, cut.v_new
    both_v = np.concatenate([v_ref, v_new])
    moving = np.concatenate([key.actor >= 0, new.actor >= 0]).astype(np.float64)
    foliage = np.isin(np.concatenate([key.semantic, new.semantic]), list(FOLIAGE_CLASS_IDS)).astype(np.float64)
    seen_again = np.isin(surface_keys(key.triangle, key.actor), surface_keys(new.triangle, new.actor)).astype(
        np.float64
    )
    interval = 1.0 / sc.scan_rate_hz
    smear = [
        scan_smear(
            scan,
            pair.scene,
            pair.trajectory,
            v,
            len(keep),
            compensation_velocity(scan, pair.trajectory, sc.compensation, interval),
        )
        for scan, v in ((key, v_ref), (new, v_new))
    ]
    values = {
        **cut.values,
        "moving_share": grouped_mean(moving, both_v, len(keep)),
        "overlap": grouped_mean(seen_again, v_ref, len(keep)),
        "foliage_share": grouped_mean(foliage, both_v, len(keep)),
        "incidence_rad": grouped_mean(key.incidence_rad, v_ref, len(keep)),
        "class_id": dominant_label(key.semantic, v_ref, len(keep), len(SEMANTIC_ID)),
        "sweep_smear_m": np.maximum(*smear),
    }
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, len(keep), n), frames, dropped)


def scene_metadata(recipe: Recipe) -> dict:
    """The dataset metadata fields of the scene family: the semantic classes' names, in the order of ``class_id``."""
    from voxbench.scenes.base import SEMANTIC_CLASSES

    return {"class_names": list(SEMANTIC_CLASSES)}
