"""ICET's re-binning solver: :func:`solve_scan_points` (one solve) and :func:`solve_scan_variants` (several solves
of one pair, e.g. Table II's rows, their common steps taken once)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Callable

import numpy as np
from voxbench.scan.rebin import KeyframeVoxels, keyframe_voxels
from voxbench.scan.settings import SOLVE_OPTIONS
from voxbench.scan.steps import VariantResult, _RunOptions, _SolveState, _advance
from voxbench.scan.voxels import ScanSolution, VoxelFilter
from voxbench.scan.settings import SolverSettings


def solve_scan_points(
    points_ref,
    points_new,
    voxelization,
    T_init,
    settings: SolverSettings | None = None,
    *,
    voxel_filter: VoxelFilter | None = None,
    pre_filter: VoxelFilter | None = None,
    rng: np.random.Generator | None = None,
    frame: int = 0,
    keyframe: KeyframeVoxels | None = None,
    **options,
) -> ScanSolution:
    """Register a new scan to a keyframe as ICET does: the new scan re-binned into the keyframe's voxels at every step.

    points_ref: (P, 3) float keyframe points, keyframe frame, m; points_new: (Q, 3) float new-scan
    points, NEW sensor frame, m; voxelization: ``grid.fit(points_ref)``; T_init: (4, 4) initial pose of
    the new sensor in the keyframe frame; settings: a :class:`~voxbench.scan.settings.SolverSettings` (default:
    ICET's), its fields described below; options: fields of :class:`~voxbench.scan.settings.SolverSettings` in place of
    those of ``settings`` (``solve_scan_points(..., remove_moving=True)`` is
    ``solve_scan_points(..., SolverSettings(remove_moving=True))``; TypeError for another name). Each Gauss-Newton step places the new scan by the current
    pose (``points_new @ R.T + t``), re-assigns its points to the keyframe voxels
    (``voxelization.assign``), recomputes the new scan's voxel statistics (the keyframe's are fixed),
    drops voxels with fewer than ``min_points`` points in either scan (default: the grid's), and
    takes one step of :func:`solve_scan`'s model (same residuals, weights, condition check).

    voxel_filter: ``f(voxels, preliminary) -> keep`` run once, after ``filter_iteration`` steps
    (ICET's ``start_filter_iter`` = 7; at convergence if that comes sooner), on the voxels with
    enough points as re-binned there: ``voxels`` is a :class:`ScanVoxels` placed by the current pose
    (keyframe frame) whose ``batch`` is a :class:`~voxbench.estimators.TaskBatch` of them
    (``points_per_voxel`` points each, default 100, drawn by ``rng``, or evenly spaced in scan order
    without one; ``frame`` its frame id; ``voxel`` the keyframe voxel ids), and ``preliminary`` has
    ``T`` = identity (the correction from that placement), ``T_placement`` = the pose, ``kept`` = the
    voxels the step used. The voxels it rejects (by keyframe voxel) stay out until the end.
    pre_filter: a second voxel filter, run once before the first step on the voxels placed by ``T_init`` (without
    a batch: ``voxels.batch`` is None; ``preliminary.T_placement`` is ``T_init``), so that what it decides does not
    depend on any step of the solve (e.g. :class:`voxbench.scan.moving.ConsensusFilter`, which finds moving actors
    from the voxels' own translations); its rejections also stay out until the end, and ``voxel_filter`` still
    runs at ``filter_iteration``. Runs with equal pre-filters (``==``) share their steps in
    :func:`solve_scan_variants`.
    remove_moving: ICET's moving-object rejection (:func:`moving_voxels` with ``moving_threshold_m``),
    re-evaluated at every step from ``moving_start_iteration`` (ICET: 4) on, before the step.
    robust_kernel: None (ICET: least squares) or ``"geman-mcclure"``: every step is iteratively
    re-weighted, each voxel's ``W_j`` times :func:`geman_mcclure_weights` of its compact residual at
    the current pose with scale ``kernel_scale_m`` (m, required: wider than the initial error, or the
    solve stays near ``T_init``; narrower than the outliers' residuals), from the first step on (not ICET's; what
    point-based registration does against moving objects: KISS-ICP's kernel, GICP's correspondence
    distance). The covariances are then those of the weighted system.
    kernel_start_m: None, or the kernel's scale at the first step (m, >= ``kernel_scale_m``), halved at every step
    down to ``kernel_scale_m`` (graduated non-convexity): a start wider than the initial error keeps the solve
    out of the narrow kernel's traps, the narrow end rejects the outliers near convergence.
    information_cap: None (ICET) or a multiple ``c >= 1``: at every step no voxel's information (``trace W_j``, the
    precision of its mean along its compact axes) may exceed ``c`` times the median voxel's; those above are
    down-weighted to it (:func:`information_cap_weights`), so a few dense, precise voxels (a car's flat panels)
    cannot carry the solve. With a kernel too, the two weights multiply.
    tol: convergence on the step, m (rotation counted at the voxels' RMS range), or on a pose that
    comes back within ``tol`` of one of the last :data:`CYCLE_STEPS` (a limit cycle: points swapping
    voxels back and forth); max_iterations: steps in all. keyframe: a :func:`keyframe_voxels` of
    the same points and voxelisation, to reuse across solves of one pair (e.g. one per filter;
    :func:`solve_scan_variants` also shares their steps up to the filter).

    Returns a :class:`ScanSolution`: ``T`` the pose of the new sensor in the keyframe frame (compare
    with ``T_key_new``), ``covariance`` ICET's ``(H^T W H)^-1`` and ``covariance_sandwich`` the robust
    ``(H^T W H)^-1 (sum_j H_j^T W_j r_j r_j^T W_j H_j) (H^T W H)^-1`` with ``m / (m - 6)`` (m compact
    residual rows), both from the last step's residuals; ``kept`` (V,) the voxels of the last step,
    ``rejected`` (V,) the filter's, ``moving`` (V,) the last moving test's, ``preliminary_T`` the pose
    when the filter ran, ``filter_iteration`` the steps done then. When no voxel with a compact axis
    is left (e.g. the filter rejected all), ``failure`` says so, ``converged`` is False and the
    covariances are NaN.
    """
    settings = (settings if settings is not None else SolverSettings()).replaced(**options)
    run = {"voxel_filter": voxel_filter, "pre_filter": pre_filter, "rng": rng, **settings.options()}
    runs = _solve_runs(points_ref, points_new, voxelization, T_init, {None: run}, frame=frame, keyframe=keyframe)
    return runs[None].solution


def solve_scan_variants(
    points_ref,
    points_new,
    voxelization,
    T_init,
    variants: Mapping[str, Mapping],
    *,
    rng_factory: Callable[[], np.random.Generator] | None = None,
    frame: int = 0,
    keyframe: KeyframeVoxels | None = None,
    **common,
) -> dict[str, VariantResult]:
    """Several :func:`solve_scan_points` of one scan pair (e.g. one per filter), their common steps taken once.

    points_ref (P, 3) keyframe frame, points_new (Q, 3) new sensor frame, m; voxelization
    ``grid.fit(points_ref)``; T_init (4, 4) the initial pose of the new sensor in the keyframe frame;
    frame, keyframe: as in :func:`solve_scan_points`. variants: ``{name: options}``, each a dict of
    :data:`SOLVE_OPTIONS` (``voxel_filter``, ``remove_moving``, ``robust_kernel``, ...); common: options of
    every variant (a variant's own win). rng_factory: called once per variant for its ``rng`` (the draws
    of its filter's batch; e.g. ``lambda: np.random.default_rng(seed)``); without it each variant's
    ``rng`` option is used (one generator may not serve two variants: their draws would interleave).

    The keyframe's statistics are computed once per ``min_points`` (or taken from ``keyframe``).
    Variants alike in ``tol``, ``condition_threshold``, ``robust_kernel`` / ``kernel_scale_m``, ``information_cap``,
    ``pre_filter`` (equal ones) and the keyframe take their steps as one solve until they part: a variant whose filter runs goes on alone
    from there (its filter sees voxels of its own; when several filters run at the same step and their
    ``rng`` are in the same state, the batch is drawn once and each filter gets a copy), one that ends
    (convergence, ``max_iterations``) leaves, and the moving-object test parts those that run it
    differently. Others run apart from step 0 on the same keyframe.

    Returns ``{name: VariantResult}`` in the order of ``variants``: ``solution`` equal, field by field, to
    ``solve_scan_points(points_ref, points_new, voxelization, T_init, **common, **variants[name],
    rng=rng_factory(), frame=frame, keyframe=keyframe)``, and ``seconds`` the wall time that solve
    would have taken (s: keyframe, shared steps and its own). Raises as that call would (TypeError for
    an unknown option), before any step.
    """
    runs = {}
    for name, variant in variants.items():
        options = {**common, **variant}
        unknown = sorted(set(options) - set(SOLVE_OPTIONS))
        if unknown:
            raise TypeError(f"solve_scan_variants: variant {name!r}: unknown option {unknown[0]!r}")
        if rng_factory is not None:
            if "rng" in options:
                raise ValueError(f"solve_scan_variants: variant {name!r} has an rng and rng_factory is given")
            options["rng"] = rng_factory()
        runs[name] = {**SOLVE_OPTIONS, **options}
    rngs = [id(o["rng"]) for o in runs.values() if o["rng"] is not None]
    if len(set(rngs)) < len(rngs):
        raise ValueError("solve_scan_variants: one rng serves two variants; give each its own (rng_factory)")
    return _solve_runs(points_ref, points_new, voxelization, T_init, runs, frame=frame, keyframe=keyframe)


def _solve_runs(points_ref, points_new, voxelization, T_init, runs: dict, *, frame: int, keyframe) -> dict:
    """The solves of :func:`solve_scan_variants` (``runs``: key -> every option of :data:`SOLVE_OPTIONS`), checked
    in :func:`solve_scan_points`'s order; the runs that share a keyframe and a trajectory step as one until they
    part (:func:`_advance`). Returns key -> :class:`VariantResult`."""
    kfs = _keyframes(points_ref, voxelization, runs, keyframe)
    pts, T0 = _checked_scan(points_ref, points_new, voxelization, T_init, keyframe)
    checked = {key: _RunOptions.checked(frame=frame, **opts) for key, opts in runs.items()}
    groups = {}  # (keyframe, trajectory) -> (keyframe, seconds to build it, [(key, options)])
    for key, o in checked.items():
        kf, seconds = (keyframe, 0.0) if keyframe is not None else kfs[runs[key]["min_points"]]
        groups.setdefault((id(kf), o.trajectory), (kf, seconds, []))[2].append((key, o))
    done = {}
    for kf, seconds, members in groups.values():
        work = [(_SolveState(kf, pts, T0, seconds), members)]
        while work:
            work += _advance(*work.pop(), done)
    return {key: done[key] for key in runs}


def _keyframes(points_ref, voxelization, runs: dict, keyframe) -> dict:
    """The keyframe's statistics once per ``min_points`` of ``runs`` (none when ``keyframe`` is given): min_points ->
    (KeyframeVoxels, seconds to build it)."""
    kfs = {}
    for opts in runs.values():
        if keyframe is None and opts["min_points"] not in kfs:
            start = time.perf_counter()
            kf = keyframe_voxels(points_ref, voxelization, min_points=opts["min_points"])
            kfs[opts["min_points"]] = (kf, time.perf_counter() - start)
    return kfs


def _checked_scan(points_ref, points_new, voxelization, T_init, keyframe) -> tuple[np.ndarray, np.ndarray]:
    """The new scan's points (Q, 3) and ``T_init`` (4, 4) as float64, checked (and ``keyframe`` against the pair)."""
    if keyframe is not None and (keyframe.voxelization is not voxelization or len(keyframe.points) != len(points_ref)):
        raise ValueError("solve_scan_points: keyframe was built from another voxelization or point set")
    pts = np.asarray(points_new, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"solve_scan_points: points_new has shape {pts.shape}, expected (Q, 3)")
    T0 = np.asarray(T_init, dtype=np.float64)
    if T0.shape != (4, 4) or not np.isfinite(T0).all():
        raise ValueError(f"solve_scan_points: T_init must be a finite (4, 4) pose, got shape {T0.shape}")
    return pts, T0
