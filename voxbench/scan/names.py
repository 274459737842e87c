"""Table II's row names and columns: the D2D rows, the peers, the floor, and the rows run at another filter
iteration (:func:`at_iteration`)."""

from __future__ import annotations


from voxbench.scan import peers as peer_methods

# the D2D rows of :func:`standard_filters`
D2D_NONE, D2D_SIGMA2, D2D_DNN, D2D_ORACLE = "D2D no rejection", "D2D 2-sigma", "D2D 2-sigma + DNN", "D2D oracle"
D2D_MOVING = "D2D ICET moving + 2-sigma"
D2D_KERNEL = "D2D Geman-McClure"
#: The rows whose voxels first pass the consensus test at T_init (:class:`voxbench.scan.moving.ConsensusFilter`, the
#: solver's ``pre_filter``): alone, before 2-sigma, before 2-sigma + DNN, and with the Geman-McClure kernel.
D2D_CONSENSUS = "D2D consensus"
D2D_CONSENSUS_SIGMA2 = "D2D consensus + 2-sigma"
D2D_CONSENSUS_DNN = "D2D consensus + 2-sigma + DNN"
D2D_CONSENSUS_KERNEL = "D2D consensus + Geman-McClure"
CONSENSUS_ROWS = (D2D_CONSENSUS, D2D_CONSENSUS_SIGMA2, D2D_CONSENSUS_DNN, D2D_CONSENSUS_KERNEL)
#: A row option (not the solver's): the consensus pre-filter's threshold, m; :func:`_d2d_rows` turns it into
#: ``pre_filter=ConsensusFilter(threshold)``.
CONSENSUS_OPTION = "consensus_threshold_m"
#: The floor of every Table II: the initial estimate itself, as if no method ran.
INIT_ROW = "T_init (no registration)"
#: The solver options of the robust-kernel row (:func:`~voxbench.scan.icet.solve_scan_points`); its scale is
#: chosen on the validation split (:mod:`voxbench.scan.tuning`) where the table is tuned, else this 5 cm.
KERNEL_OPTIONS = {"robust_kernel": "geman-mcclure", "kernel_scale_m": 0.05}
#: The earlier iterations the 2-sigma and DNN filters also run at (where the residual is still large), beside
#: ICET's 7 (the rows :data:`D2D_SIGMA2` and :data:`D2D_DNN`, the ones reported as the paper's).
EARLY_FILTER_ITERATIONS = (2, 4)


def at_iteration(row: str, iteration: int) -> str:
    """The name of a filtered row run at another filter iteration: ``"D2D 2-sigma @ iteration 2"``."""
    return f"{row} @ iteration {iteration}"


#: The rows that reject voxels without the truth and without a setting tuned on the test frames.
FILTERED_ROWS = (
    D2D_SIGMA2,
    D2D_DNN,
    D2D_MOVING,
    D2D_CONSENSUS,
    D2D_CONSENSUS_SIGMA2,
    D2D_CONSENSUS_DNN,
    *(at_iteration(row, k) for k in EARLY_FILTER_ITERATIONS for row in (D2D_SIGMA2, D2D_DNN)),
)
#: The peer rows: each method of :data:`voxbench.scan.peers.METHODS` on the pair, and KISS-ICP as an odometry.
ODOMETRY_METHODS = {"kiss-icp-odometry": "kiss-icp"}
PEERS: tuple[str, ...] = (*peer_methods.METHODS, *ODOMETRY_METHODS)
#: One row of :func:`run_scan_table`: (column, meaning).
COLUMNS = {
    "dataset": "the recipe's dataset name (e.g. forest-mini)",
    "compensation": "the recipe's motion compensation (none, ego, constant-velocity)",
    "split": "the split the frame is from",
    "frame": "row of the split's frames table (the scan pair's unit index)",
    "sequence": "sequence of the frame",
    "speed_mps": "sensor speed at the keyframe, m/s",
    "method": "D2D filter name (a key of filters) or peer method",
    "kind": "d2d, peer (one pair), odometry (over the sequence) or floor (the initial estimate, no method)",
    "forward_m": "t_est - t_true along the keyframe's x (forward), m",
    "lateral_m": "the same along y (left), m",
    "vertical_m": "the same along z (up), m",
    "translation_m": "norm of the translation error, m",
    "rotation_rad": "angle of R_est R_true^T, rad",
    "ms": "wall time of the pair on one thread, ms (D2D: the keyframe's grid.fit + the solve, filter included; "
    "peers: preprocessing of both scans + the registration; odometry: the whole run / scans registered)",
    "n_voxels": "D2D: keyframe voxels used by the final step (NaN for peers)",
    "n_rejected": "D2D: voxels the filters rejected, the pre-filter's included (NaN for peers)",
    "n_pre_rejected": "D2D: voxels the pre-filter (the consensus test at T_init) rejected (NaN for peers)",
    "iterations": "Gauss-Newton steps (D2D) or the peer's iterations (NaN where it reports none)",
    "converged": "the method's convergence flag (NaN where it reports none)",
    "failure": "True when the D2D solve failed (no voxel with a compact axis left; its covariances are NaN)",
    "failure_reason": "why, or empty",
    "nees_icet": "D2D: NEES of the 6-dof error against ICET's covariance (H^T W H)^-1 (NaN for peers, failures)",
    "dof_icet": "D2D: its degrees of freedom (rank of the covariance)",
    "nees_sandwich": "D2D: NEES against the sandwich (robust) covariance from the residuals at convergence",
    "dof_sandwich": "D2D: its degrees of freedom",
    "nees_icet_translation": "D2D: NEES of the translation error (3 dof) against ICET's covariance",
    "nees_sandwich_translation": "D2D: the same against the sandwich covariance",
    "regeneration_checked": "whether the pair was checked against the stored dataset",
}

#: A D2D row's estimated pose (4, 4), keyframe frame: carried beside the :data:`COLUMNS` (``df.attrs["poses"]`` of
#: :func:`~voxbench.scan.table.run_scan_table`), so a submission's rows can be re-scored from its poses.
POSE_KEY = "T_est"

#: The D2D rows :func:`standard_filters` takes validation-chosen options for (:mod:`voxbench.scan.tuning`'s grids).
TUNABLE_ROWS = (D2D_SIGMA2, D2D_DNN, D2D_KERNEL, D2D_CONSENSUS)
