"""Scan-level D2D registration (ICET's Gauss-Newton on voxel distributions) with a voxel-filter hook.

Two solvers share one model. :func:`solve_scan_points` is ICET's: it takes the two scans and
the keyframe's voxelisation and, at every step, moves the new scan by the current pose and
re-assigns its points to the keyframe's voxels (what the scene benchmark and Table II use);
the voxel filter runs once, at a stated iteration (ICET's 7), on the voxels as re-binned
there. :func:`solve_scan` keeps the correspondences of a frame already cut into voxels at the
initial estimate (:class:`ScanVoxels`; the Gymnasium environment's solver) and finds the rigid
correction ``T`` (4x4, keyframe frame) that aligns the new scan as placed; its filter runs
after a preliminary convergence, as in the paper's Experiment II:

    solution = solve_scan_points(points_ref, points_new, voxelization, T_init)                   # ICET, no rejection
    solution = solve_scan_points(points_ref, points_new, voxelization, T_init, voxel_filter=sigma2_filter)
    solution, errors = register_scan_pair(pair, voxel_filter=combine_filters(sigma2_filter, dnn_filter))
    solution = solve_scan(voxels, voxel_filter=sigma2_filter)                                  # fixed correspondences
    rows = solve_scan_variants(points_ref, points_new, voxelization, T_init, {"2-sigma": dict(voxel_filter=sigma2_filter)})

:func:`solve_scan_variants` gives several :func:`solve_scan_points` of one pair (one per filter, as
Table II's rows), each equal to its solve alone, their common steps taken once.

Both report ICET's predicted covariance ``(H^T W H)^-1`` and a robust (sandwich) covariance
from the residuals at convergence; :func:`solution_nees` scores an error against either.

The model, per voxel ``j`` (ICET, McDermott & Rife): the new scan is moved by
``x -> R x + t`` and the residual is ``y_j = L_j U_j^T (mean_ref_j - (R mean_new_j + t))``
on the compact axes only (rows masked by ``L`` dropped), weighted by the inverse of the
projected covariance of the *means*,
``L U^T (cov_ref / count_ref + R cov_new R^T / count_new) U L^T``.
ICET weights each voxel by the covariance of its mean, so the point counts divide the
point covariances when they are given; without counts the covariances are used as they
are (then the predicted covariance is that of a one-point-per-voxel scan: too large by the
typical count, but the estimate is the same when all voxels hold alike counts).

The parameters are ``(tx, ty, tz, rx, ry, rz)``: a Gauss-Newton step ``(dt, dr)`` updates
``R <- Exp(dr) R`` (a small rotation about the keyframe origin, composed with scipy's
``Rotation``) and ``t <- t + dt``; the predicted covariance is the inverse of ``H^T W H``
over the kept voxels in that order (m, rad). The condition check eigen-decomposes
``H^T W H`` with the rotation part scaled by the RMS distance of the voxels from the origin
(so that both parts are in metres of displacement) and drops the directions whose
eigenvalue ratio to the largest is below ``condition_threshold``: no update is made along
them, the covariance is 0 along them (it is the pseudo-inverse on the kept directions;
their variance is unbounded) and they are reported in ``dropped_directions``.

Where :func:`solve_scan_points` differs from ICET's code (``python/ICET_spherical.py``,
``main_2``): the covariances of the means divide by the counts ``n`` (ICET: ``n - 1``); the
filter runs once and its rejections hold (ICET re-runs its DNN test at every step from 7 on, on
voxels it then re-admits); the steps run to convergence, not a fixed ``niter``; the moving-object
test keeps ICET's residual threshold and leaves out its yaw comparison (see :func:`moving_voxels`).

A voxel filter is any callable ``voxel_filter(voxels: ScanVoxels, preliminary: ScanSolution)
-> keep (V,) bool``; :func:`sigma2_filter` (Magnusson's residual test), :func:`monitor_filter`
(the paper's DNN monitor statistic around any translation estimator) and
:func:`combine_filters` (logical AND) build them.

Where things are (this ``__init__`` imports nothing, so that importing one module loads only what it needs):
:mod:`~voxbench.scan.voxels` (:class:`ScanVoxels`, :class:`ScanSolution`), :mod:`~voxbench.scan.solver` (the model and
:func:`solve_scan`), :mod:`~voxbench.scan.settings` (:class:`SolverSettings`), :mod:`~voxbench.scan.icet`
(:func:`solve_scan_points`, :func:`solve_scan_variants`), :mod:`~voxbench.scan.rebin` and :mod:`~voxbench.scan.steps`
(the re-binning and the step loop), :mod:`~voxbench.scan.filters` (every voxel filter),
:mod:`~voxbench.scan.covariance` (pair errors, NEES), :mod:`~voxbench.scan.frames` (:func:`register_scan_pair`,
:func:`register_frames`), :mod:`~voxbench.scan.moving`, :mod:`~voxbench.scan.influence`, :mod:`~voxbench.scan.peers`,
and Table II: :mod:`~voxbench.scan.names`, :mod:`~voxbench.scan.rows`, :mod:`~voxbench.scan.table`,
:mod:`~voxbench.scan.summary`, :mod:`~voxbench.scan.tuning`, :mod:`~voxbench.scan.sweeps`.
"""
