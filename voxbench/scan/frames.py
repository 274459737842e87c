"""A scan pair solved end to end and scored (:func:`register_scan_pair`), and every frame of a TaskBatch solved
(:func:`register_frames`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from voxbench.scan.covariance import PairErrors, _correction_jacobian, _correction_to_pose, pair_errors
from voxbench.scan.icet import solve_scan_points
from voxbench.scan.rebin import scan_voxels_at
from voxbench.scan.settings import _default_points_per_voxel
from voxbench.scan.solver import solve_scan
from voxbench.scan.voxels import ScanSolution, ScanVoxels, VoxelFilter, _take_batch


def register_scan_pair(
    pair,
    *,
    voxel_filter: VoxelFilter | None = None,
    rebin: bool = True,
    rng: np.random.Generator | None = None,
    **options,
) -> tuple[ScanSolution, PairErrors]:
    """Solve one scan pair end to end and score it.

    pair: a :class:`voxbench.tasks.ScanPair` (or any object with ``points_ref`` (P, 3) keyframe frame,
    ``points_new`` (Q, 3) new sensor frame, ``voxelization``, ``T_init`` and ``T_key_new`` (4, 4)).
    rebin: True, :func:`solve_scan_points` (ICET, re-binned at every step); False, the fixed
    correspondences at ``T_init`` (:func:`scan_voxels_at` + :func:`solve_scan`, the filter after the
    preliminary convergence), reported as a pose too (its covariances carried to the pose's
    parameters). options: go to :func:`solve_scan_points` (or, without ``rebin``, ``min_points`` and
    ``points_per_voxel`` to :func:`scan_voxels_at` and the rest to :func:`solve_scan`).
    Returns (ScanSolution with ``T`` the new sensor's pose in the keyframe frame, :class:`PairErrors`
    of ``T`` against ``pair.T_key_new``).
    """
    T_init = np.asarray(pair.T_init, dtype=np.float64)
    if rebin:
        sol = solve_scan_points(
            pair.points_ref, pair.points_new, pair.voxelization, T_init, voxel_filter=voxel_filter, rng=rng, **options
        )
        return sol, pair_errors(sol.T, pair.T_key_new)
    cut = {k: options.pop(k) for k in ("min_points", "points_per_voxel", "frame") if k in options}
    if voxel_filter is not None:
        cut.setdefault("points_per_voxel", _default_points_per_voxel())
    voxels, idx = scan_voxels_at(pair.points_ref, pair.points_new, pair.voxelization, T_init, rng=rng, **cut)
    c = solve_scan(voxels, voxel_filter=voxel_filter, **options)
    kept = np.zeros(pair.voxelization.n_voxels, dtype=bool)
    kept[idx[c.kept]] = True
    dropped = _correction_jacobian(c.T, T_init) @ c.dropped_directions
    dropped = dropped / np.maximum(np.linalg.norm(dropped, axis=0), 1e-300)
    sol = dataclasses.replace(
        c,
        T=c.T @ T_init,
        kept=kept,
        preliminary_T=c.preliminary_T @ T_init,
        dropped_directions=dropped,
        covariance=_correction_to_pose(c.covariance, c.T, T_init),
        covariance_sandwich=_correction_to_pose(c.covariance_sandwich, c.T, T_init),
    )
    return sol, pair_errors(sol.T, pair.T_key_new)


# --------------------------------------------------------------------------------------
# many frames
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameSolutions:
    """Solutions of several frames: frame (F,) int ids, T (F, 4, 4), covariance (F, 6, 6),
    n_kept (F,) int voxels kept, solutions: the F :class:`ScanSolution`."""

    frame: np.ndarray
    T: np.ndarray
    covariance: np.ndarray
    n_kept: np.ndarray
    solutions: tuple


def register_frames(
    batch, *, voxel_filter: VoxelFilter | None = None, use_counts: bool = True, **solver_options
) -> FrameSolutions:
    """Solve every frame of a TaskBatch-like ``batch`` (its ``frame`` field groups the voxels).

    Frames come out in ascending id, to be compared with the frames table's ``T_correction``
    rows of those ids (:func:`voxbench.evaluation.trajectory_metrics`). ``solver_options`` go
    to :func:`solve_scan`.
    """
    frame = np.asarray(batch.frame)
    order = np.argsort(frame, kind="stable")
    ids, starts = np.unique(frame[order], return_index=True)
    groups = np.split(order, starts[1:])
    sols = tuple(
        solve_scan(
            ScanVoxels.from_batch(_take_batch(batch, g), use_counts=use_counts),
            voxel_filter=voxel_filter,
            **solver_options,
        )
        for g in groups
    )
    return FrameSolutions(
        frame=ids,
        T=np.stack([s.T for s in sols]),
        covariance=np.stack([s.covariance for s in sols]),
        n_kept=np.array([int(s.kept.sum()) for s in sols]),
        solutions=sols,
    )
