"""The scan-level benchmark (Table II): D2D with voxel filters and the peer methods on the same scan pairs.

One row per (frame, method). Each frame is a scan pair of a scene recipe's split, regenerated
from the recipe (:func:`voxbench.tasks.scan_pair`: the same scans, motion compensated as the
recipe's ``[scene] compensation`` says) and checked against the stored dataset
(:func:`check_pair`: the frames table's poses, and the per-voxel means and counts of that
frame's tasks), then registered from the pair's ``T_init`` by

- ICET's D2D solver that re-bins the new scan at every step, once per voxel filter of ``filters``
  (:func:`standard_filters`: no rejection, 2-sigma, 2-sigma + DNN, the oracle), the filter run
  once at ICET's iteration 7 (or the row's ``filter_iteration``, e.g. one chosen on validation by
  :mod:`voxbench.tuning`) on the voxels as re-binned there; the rows are solved together
  (:func:`voxbench.registration.solve_scan_variants`: the steps they share are taken once, and
  each row is the solve, and the time, it would be alone);
- the peers of :mod:`voxbench.peers` on the pair: small_gicp GICP and VGICP, KISS-ICP;
- KISS-ICP as an odometry over the sequence's scans (its own prediction, adaptive threshold and
  local map), scored on its relative pose over each pair (the first :data:`ODOMETRY_WARMUP_FRAMES`
  pairs of a run as a row of their own) and, over the whole run, by :func:`odometry_summary`;
- a peer may also be a :class:`PeerRow`: a row of its own name run with settings of its own;

and scored against the pair's true ``T_key_new``. :func:`summarize` gives per method the RMS
forward / translation / rotation error, the median time and the mean NEES, each with a 95 %
bootstrap interval over frames:

    filters = standard_filters(hybrid, bias_threshold_m=recipe.dataset.bias_threshold_m)
    df = run_scan_table("generators/forest-mini.toml", filters=filters, max_frames=6)
    summary = summarize(df)
"""

from __future__ import annotations

import contextlib
import pickle
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from voxbench import evaluation as ev
from voxbench.evaluation import BOOTSTRAP_SEED
from voxbench import peers as peer_methods
from voxbench import pool
from voxbench.d2d import DEFAULT_BIAS_THRESHOLD_M, bias_label
from voxbench.moving import DEFAULT_CONSENSUS_THRESHOLD_M, ConsensusFilter
from voxbench.regeneration import (  # noqa: F401 - part of this module's API
    MEAN_ATOL_M,
    MIN_AGREEING_SHARE,
    POSE_ATOL,
    RegenerationError,
    StoredSplit,
    check_pair,
)
from voxbench.registration import (
    DEFAULT_FILTER_ITERATION,
    ScanSolution,
    ScanVoxels,
    VoxelFilter,
    combine_filters,
    monitor_filter,
    pair_errors,
    sigma2_filter,
    solution_nees,
    solve_scan_variants,
)

# the D2D rows of :func:`standard_filters`
D2D_NONE, D2D_SIGMA2, D2D_DNN, D2D_ORACLE = "D2D no rejection", "D2D 2-sigma", "D2D 2-sigma + DNN", "D2D oracle"
D2D_MOVING = "D2D ICET moving + 2-sigma"
D2D_KERNEL = "D2D Geman-McClure"
#: The rows whose voxels first pass the consensus test at T_init (:class:`voxbench.moving.ConsensusFilter`, the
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
#: The solver options of the robust-kernel row (:func:`~voxbench.registration.solve_scan_points`); its scale is
#: chosen on the validation split (:mod:`voxbench.tuning`) where the table is tuned, else this 5 cm.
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
#: The peer rows: each method of :data:`voxbench.peers.METHODS` on the pair, and KISS-ICP as an odometry.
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


# --------------------------------------------------------------------------------------
# voxel filters
# --------------------------------------------------------------------------------------


def oracle_filter(T_key_new, threshold_m: float = DEFAULT_BIAS_THRESHOLD_M) -> VoxelFilter:
    """The truth as a voxel filter: rejects the voxels whose D2D estimate is biased where the filter runs.

    T_key_new: (4, 4) true pose of the new sensor in the keyframe frame. At the filter iteration
    :func:`~voxbench.registration.solve_scan_points` hands the filter the voxels placed by the
    current pose ``P = preliminary.T_placement`` (keyframe frame). The correction that would align
    them is ``C = T_key_new @ inv(P)``; each voxel's true translation is the displacement ``C``
    gives its new-scan mean, ``t_true = R_C mean_new + t_C - mean_new`` (as the dataset's
    ``t_true``); a voxel is biased when ``|L U^T (d2d_full - t_true)| > threshold_m``
    (:func:`voxbench.d2d.bias_label`, ``d2d_full = mean_ref - mean_new``: the dataset's label,
    computed at the filter's own placement instead of the tasks'). Biased voxels are rejected;
    so what is left is what no filter can remove (the sampling of the surfaces by the scan
    pattern, the voxel means' noise). Returns ``f(voxels, preliminary) -> keep (V,) bool``.
    """
    T_true = np.asarray(T_key_new, dtype=np.float64)
    if T_true.shape != (4, 4):
        raise ValueError(f"oracle_filter: T_key_new has shape {T_true.shape}, expected (4, 4)")

    def oracle(voxels: ScanVoxels, preliminary: ScanSolution) -> np.ndarray:
        if preliminary.T_placement is None:
            raise ValueError(
                "oracle_filter: the preliminary solution has no T_placement; the oracle runs inside "
                "solve_scan_points (re-binned voxels placed by the current pose)"
            )
        C = T_true @ np.linalg.inv(preliminary.T_placement)
        t_true = voxels.mean_new @ C[:3, :3].T + C[:3, 3] - voxels.mean_new
        return ~bias_label(voxels.mean_ref - voxels.mean_new, t_true, voxels.U, voxels.L, threshold_m)

    return oracle


def _dnn_filter(dnn, monitor_threshold_m: float | None) -> VoxelFilter:
    """The DNN filter of ``dnn``: a hybrid filter (``as_voxel_filter()``, its own threshold) or a translation
    estimator (e.g. a PointNet) wrapped by :func:`~voxbench.registration.monitor_filter`."""
    if hasattr(dnn, "as_voxel_filter"):
        return dnn.as_voxel_filter(monitor_threshold_m)
    if hasattr(dnn, "predict") or callable(dnn):
        return monitor_filter(dnn, DEFAULT_BIAS_THRESHOLD_M if monitor_threshold_m is None else monitor_threshold_m)
    raise ValueError(f"standard_filters: dnn {dnn!r} has neither as_voxel_filter() nor predict()")


FilterFactory = Callable[[object], "VoxelFilter | None"]


class _Fixed:
    """A factory giving the same voxel filter for every pair (picklable, for the table's workers)."""

    def __init__(self, voxel_filter: VoxelFilter):
        self.voxel_filter = voxel_filter

    def __call__(self, pair) -> VoxelFilter:
        return self.voxel_filter


class _Sigma2AndDNN:
    """2-sigma AND the DNN filter of ``dnn`` (:func:`_dnn_filter`), built once per process (the filter itself is a
    closure; ``dnn``, a hybrid filter or an estimator, is what crosses to a worker)."""

    def __init__(self, dnn, monitor_threshold_m: float | None):
        self.dnn, self.monitor_threshold_m, self._both = dnn, monitor_threshold_m, None
        _dnn_filter(dnn, monitor_threshold_m)  # a dnn that is neither is refused here, before any pair

    def __call__(self, pair) -> VoxelFilter:
        if self._both is None:
            self._both = combine_filters(sigma2_filter, _dnn_filter(self.dnn, self.monitor_threshold_m))
        return self._both

    def __getstate__(self):
        return {**self.__dict__, "_both": None}


class _OracleOf:
    """The :func:`oracle_filter` of each pair's truth, at ``threshold_m``."""

    def __init__(self, threshold_m: float):
        self.threshold_m = threshold_m

    def __call__(self, pair) -> VoxelFilter:
        return oracle_filter(pair.T_key_new, self.threshold_m)


def standard_filters(
    dnn=None,
    *,
    bias_threshold_m: float = DEFAULT_BIAS_THRESHOLD_M,
    monitor_threshold_m: float | None = None,
    early_iterations: Iterable[int] = EARLY_FILTER_ITERATIONS,
    options: Mapping[str, Mapping] | None = None,
) -> dict[str, FilterFactory | None]:
    """The D2D rows of Table II: ``{name: factory(pair) -> voxel filter, or None for no rejection}``.

    ``D2D no rejection`` (None); ``D2D 2-sigma`` (:func:`~voxbench.registration.sigma2_filter`);
    ``D2D 2-sigma + DNN`` (2-sigma AND the DNN filter), only when ``dnn`` is given: the hybrid
    filter around the dataset's PointNet (an object with ``as_voxel_filter(threshold)``, e.g.
    ``baselines/hybrid_filter``'s with its threshold picked on val; ``monitor_threshold_m``
    overrides it) or a translation estimator whose monitor statistic is thresholded at
    ``monitor_threshold_m`` (default 0.05 m); ``D2D ICET moving + 2-sigma`` (ICET's own
    moving-object rejection, ``remove_moving=True`` from its start iteration, then 2-sigma);
    :data:`D2D_KERNEL` (no filter; every step re-weighted by a Geman-McClure kernel on the voxels'
    compact residuals, :data:`KERNEL_OPTIONS`);
    ``D2D oracle`` (:func:`oracle_filter` with the pair's truth and ``bias_threshold_m``, the
    recipe's ``dataset.bias_threshold_m``). The 2-sigma and 2-sigma + DNN rows run at ICET's iteration 7; for each
    of ``early_iterations`` (default :data:`EARLY_FILTER_ITERATIONS`) they run there too, as rows
    :func:`at_iteration` names (the DNN sees the voxels where the residual is still large). A value may also be ``(factory, solver options)``:
    options of :func:`~voxbench.registration.solve_scan_points` for that row only. The factories
    pickle (with ``dnn``), so :func:`run_scan_table` can send them to its workers.

    The :data:`CONSENSUS_ROWS` run the consensus test at ``T_init`` first (:class:`voxbench.moving.ConsensusFilter`
    as the solver's ``pre_filter``, threshold :data:`CONSENSUS_OPTION`): :data:`D2D_CONSENSUS` alone, then before
    2-sigma, before 2-sigma + DNN (with ``dnn``) and with the kernel; each combination takes its parts' settings
    (the consensus row's threshold, the 2-sigma / DNN row's iteration, the kernel row's scale).

    options: {row: solver options} for :data:`D2D_SIGMA2`, :data:`D2D_DNN`, :data:`D2D_KERNEL` and
    :data:`D2D_CONSENSUS`, the settings chosen on the validation split (:meth:`voxbench.tuning.Tuning.d2d_options`):
    a row whose ``filter_iteration`` is chosen runs there, and its :func:`at_iteration` rows then cover the others of
    ``early_iterations`` and 7.
    """
    options = {row: dict(o) for row, o in (options or {}).items()}
    unknown = sorted(set(options) - set(TUNABLE_ROWS))
    if unknown:
        raise ValueError(f"standard_filters: options for {unknown[0]!r}; tunable rows: {', '.join(TUNABLE_ROWS)}")
    early_iterations = tuple(early_iterations)

    def row(name: str, factory):
        own = options.get(name, {})
        spec = (factory, own) if own else factory
        at = own.get("filter_iteration", DEFAULT_FILTER_ITERATION)
        others = dict.fromkeys((*early_iterations, DEFAULT_FILTER_ITERATION)) if early_iterations else {}
        extra = {at_iteration(name, k): (factory, {**own, "filter_iteration": k}) for k in others if k != at}
        return {name: spec, **extra}

    sigma2 = _Fixed(sigma2_filter)
    both = _Sigma2AndDNN(dnn, monitor_threshold_m) if dnn is not None else None
    filters: dict = {D2D_NONE: None, **row(D2D_SIGMA2, sigma2)}
    if both is not None:
        filters.update(row(D2D_DNN, both))
    filters[D2D_MOVING] = (sigma2, {"remove_moving": True})
    kernel = {**KERNEL_OPTIONS, **options.get(D2D_KERNEL, {})}
    filters[D2D_KERNEL] = (None, kernel)
    consensus = {CONSENSUS_OPTION: DEFAULT_CONSENSUS_THRESHOLD_M, **options.get(D2D_CONSENSUS, {})}
    iteration = {
        row: {"filter_iteration": options.get(row, {}).get("filter_iteration", DEFAULT_FILTER_ITERATION)}
        for row in (D2D_SIGMA2, D2D_DNN)
    }
    filters[D2D_CONSENSUS] = (None, consensus)
    filters[D2D_CONSENSUS_SIGMA2] = (sigma2, {**consensus, **iteration[D2D_SIGMA2]})
    if both is not None:
        filters[D2D_CONSENSUS_DNN] = (both, {**consensus, **iteration[D2D_DNN]})
    filters[D2D_CONSENSUS_KERNEL] = (None, {**consensus, **kernel})
    filters[D2D_ORACLE] = _OracleOf(bias_threshold_m)
    return filters


#: The D2D rows :func:`standard_filters` takes validation-chosen options for (:mod:`voxbench.tuning`'s grids).
TUNABLE_ROWS = (D2D_SIGMA2, D2D_DNN, D2D_KERNEL, D2D_CONSENSUS)


# --------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------


@contextlib.contextmanager
def one_thread():
    """BLAS / OpenMP pools (threadpoolctl) and torch limited to one thread, restored after."""
    from threadpoolctl import threadpool_limits

    torch = sys.modules.get("torch")
    was = torch.get_num_threads() if torch is not None else None
    try:
        with threadpool_limits(1):
            if torch is not None:
                torch.set_num_threads(1)
            yield
    finally:
        if torch is not None:
            torch.set_num_threads(was)


def _error_fields(T, T_true) -> dict:
    e = pair_errors(T, T_true)
    return {
        "forward_m": e.forward_m,
        "lateral_m": e.lateral_m,
        "vertical_m": e.vertical_m,
        "translation_m": e.translation_m,
        "rotation_rad": e.rotation_rad,
    }


def _nees_fields(sol: ScanSolution, T_true) -> dict:
    out = {}
    for cov in ("icet", "sandwich"):
        for suffix, translation_only in (("", False), ("_translation", True)):
            try:
                n, dof = solution_nees(sol, T_true, covariance=cov, translation_only=translation_only)
            except ValueError:  # a failed solve: no finite covariance
                n, dof = np.nan, np.nan
            out[f"nees_{cov}{suffix}"] = n
            if not suffix:
                out[f"dof_{cov}"] = dof
    return out


def _frame_rng(seed: int, frame: int) -> np.random.Generator:
    """The generator of one frame's filter batches (the points a DNN sees), the same for every filter."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(frame),)))


def _init_row(pair) -> dict:
    """The :data:`INIT_ROW` floor of one pair: the error of its ``T_init``, no method run."""
    return {"method": INIT_ROW, "kind": "floor", **_error_fields(pair.T_init, pair.T_key_new), "ms": 0.0}


def _d2d_rows(pair, filters: Mapping, fit_ms: float, seed: int, solver_options: dict) -> list[dict]:
    """One row per entry of ``filters``: the re-binning solve of the pair with that filter (and row options), all
    solved together (:func:`~voxbench.registration.solve_scan_variants`: the steps they share taken once, each row
    the solve it would be alone and timed as if alone, ``fit_ms`` included)."""
    variants = {}
    for name, spec in filters.items():
        factory, row_options = spec if isinstance(spec, tuple) else (spec, {})
        row_options = dict(row_options)
        if CONSENSUS_OPTION in row_options:  # equal thresholds give equal filters: those rows share their steps
            row_options["pre_filter"] = ConsensusFilter(row_options.pop(CONSENSUS_OPTION))
        variants[name] = {**solver_options, **row_options, "voxel_filter": None if factory is None else factory(pair)}
    results = solve_scan_variants(
        pair.points_ref,
        pair.points_new,
        pair.voxelization,
        np.asarray(pair.T_init, dtype=np.float64),
        variants,
        rng_factory=lambda: _frame_rng(seed, pair.frame_index),
        frame=int(pair.frame_index),
    )
    rows = []
    for name, res in results.items():
        sol = res.solution
        rows.append(
            {
                "method": name,
                "kind": "d2d",
                **_error_fields(sol.T, pair.T_key_new),
                "ms": fit_ms + 1e3 * res.seconds,
                "n_voxels": int(sol.kept.sum()),
                "n_rejected": int(sol.rejected.sum()) if sol.rejected is not None else 0,
                "n_pre_rejected": int(sol.pre_rejected.sum()) if sol.pre_rejected is not None else 0,
                "iterations": sol.iterations,
                "converged": bool(sol.converged),
                "failure": sol.failure is not None,
                "failure_reason": sol.failure or "",
                **_nees_fields(sol, pair.T_key_new),
            }
        )
    return rows


@dataclass(frozen=True)
class PeerRow:
    """A peer row of Table II under a name of its own: ``method`` (one of :data:`PEERS`) run with ``settings`` (a
    mapping of ``voxbench/peers.toml``'s fields, or None: the table's ``settings``). A plain method name in a
    table's ``peers`` is ``PeerRow(method, method)``."""

    name: str
    method: str
    settings: Mapping | None = None


def peer_row(peer) -> PeerRow:
    """``peer`` (a method of :data:`PEERS` or a :class:`PeerRow`) as a :class:`PeerRow`; an unknown method is refused."""
    row = peer if isinstance(peer, PeerRow) else PeerRow(str(peer), str(peer))
    if row.method not in PEERS:
        raise ValueError(f"run_scan_table: unknown peer method {row.method!r}; known: {', '.join(PEERS)}")
    return row


def _peer_rows(pair, peers: Iterable, settings) -> list[dict]:
    """One row per pair peer of ``peers`` (methods or :class:`PeerRow`); the rows with the table's ``settings`` share
    small_gicp's preprocessing (:func:`voxbench.peers.register_pairs`), a row with settings of its own runs alone."""
    peers = [peer_row(p) for p in peers]
    shared = [p for p in peers if p.settings is None]
    results = {}
    if shared:
        out = peer_methods.register_pairs(
            [p.method for p in shared], pair.points_ref, pair.points_new, pair.T_init, settings
        )
        results.update({p.name: out[p.method] for p in shared})
    for p in peers:
        if p.settings is not None:
            results[p.name] = peer_methods.register_pair(
                p.method, pair.points_ref, pair.points_new, pair.T_init, p.settings
            )
    rows = []
    for name in (p.name for p in peers):
        res = results[name]
        rows.append(
            {
                "method": name,
                "kind": "peer",
                **_error_fields(res.T, pair.T_key_new),
                "ms": res.ms,
                "iterations": np.nan if res.iterations is None else res.iterations,
                "converged": np.nan if res.converged is None else bool(res.converged),
                "failure": False,
                "failure_reason": "",
            }
        )
    return rows


#: The first pairs of an odometry run, reported as a row of their own (``<row> (first 10 frames)``): KISS-ICP's
#: local map and adaptive threshold are still warming up there, which is not its steady state.
ODOMETRY_WARMUP_FRAMES = 10


def warmup_row(name: str) -> str:
    """The name of an odometry row's first :data:`ODOMETRY_WARMUP_FRAMES` pairs."""
    return f"{name} (first {ODOMETRY_WARMUP_FRAMES} frames)"


def _odometry_rows(recipe, split: str, peer: PeerRow, pairs: list[dict], scans: dict, settings) -> tuple[list, list]:
    """KISS-ICP over each sequence's scans from the first keyframe to the last new scan of ``pairs``.

    The scans are the pairs' (motion compensated by the recipe; with ``none`` the per-return times
    go in too and KISS-ICP deskews them itself); a scan between the frames used is simulated.
    The first motion it predicts is the first pair's ``T_init`` (for a stride of 1; else the true
    one-scan motion composed with that pair's perturbation), the start every other row has. The pairs within
    :data:`ODOMETRY_WARMUP_FRAMES` scans of the run's start are rows of :func:`warmup_row`'s name.
    Returns (rows, one :func:`voxbench.evaluation.odometry_errors` record per sequence: its APE, RPE and KITTI RTE).
    """
    from voxbench.tasks import compensated_points, scene_and_trajectory, sequence_scan

    sc = recipe.scene
    interval, stride = 1.0 / sc.scan_rate_hz, sc.frame_stride
    rows, trajectories = [], []
    for sequence in sorted({p["sequence"] for p in pairs}):
        mine = sorted((p for p in pairs if p["sequence"] == sequence), key=lambda p: p["keyframe_scan"])
        k0, k1 = mine[0]["keyframe_scan"], mine[-1]["keyframe_scan"] + stride
        points, times, poses = [], [], []
        for k in range(k0, k1 + 1):
            if (sequence, k) not in scans:
                scan = sequence_scan(recipe, split, sequence, k)
                _, trajectory = scene_and_trajectory(recipe, split, sequence)
                scans[(sequence, k)] = (
                    compensated_points(scan, trajectory, sc.compensation, interval),
                    scan.time_s if sc.compensation == "none" else None,
                    scan.pose,
                )
            p, t, pose = scans[(sequence, k)]
            points.append(p)
            times.append(t)
            poses.append(pose)
        first_motion = np.linalg.inv(poses[0]) @ poses[1] @ mine[0]["T_perturbation"]
        start = time.perf_counter()
        odo = peer_methods.odometry(
            ODOMETRY_METHODS[peer.method],
            points,
            settings if peer.settings is None else peer.settings,
            times=times if sc.compensation == "none" else None,
            initial_motion=first_motion,
        )
        ms = 1e3 * (time.perf_counter() - start) / max(len(points) - 1, 1)
        trajectories.append(
            {
                "dataset": recipe.dataset.name,
                "method": peer.name,
                "sequence": int(sequence),
                **ev.odometry_errors(np.asarray(odo), np.asarray(poses)),
            }
        )
        for p in mine:
            a, b = p["keyframe_scan"] - k0, p["keyframe_scan"] + stride - k0
            T = np.linalg.inv(odo[a]) @ odo[b]
            rows.append(
                {
                    **p["info"],
                    "method": peer.name if a >= ODOMETRY_WARMUP_FRAMES else warmup_row(peer.name),
                    "kind": "odometry",
                    **_error_fields(T, p["T_key_new"]),
                    "ms": ms,
                    "iterations": np.nan,
                    "converged": np.nan,
                    "failure": False,
                    "failure_reason": "",
                }
            )
    return rows, trajectories


def _resolve_recipe(recipe):
    from voxbench.recipes import Recipe, load_recipe

    return recipe if isinstance(recipe, Recipe) else load_recipe(recipe)


#: Frames of one call of a table's work (a worker's unit): small enough that the workers finish together.
FRAMES_PER_CALL = 8


@dataclass(frozen=True)
class _Table:
    """One scene table's settings, as each call of its work needs them (picklable: sent to the workers)."""

    recipe_text: str
    recipe_path: str
    split: str
    filters: Mapping
    pair_peers: tuple
    odometry_peers: tuple
    settings: object
    seed: int
    solver_options: dict
    dataset: str | None  # the stored dataset the pairs are checked against; None: not checked
    pipeline_frames: int | None  # KISS-ICP's own pipeline on the first that many pairs (None: all); see below
    pipeline: bool = False
    floor: bool = False  # the INIT_ROW floor of every pair


_RECIPES: dict = {}
_STORED: dict = {}


def _recipe_of(table: _Table):
    """The table's recipe, parsed once per process."""
    from voxbench.recipes import parse_recipe

    key = (table.recipe_text, table.recipe_path)
    if key not in _RECIPES:
        _RECIPES.clear()
        _RECIPES[key] = parse_recipe(table.recipe_text, path=table.recipe_path)
    return _RECIPES[key]


def _stored_of(table: _Table) -> StoredSplit | None:
    """The stored split the table's pairs are checked against, loaded once per process (the latest one kept)."""
    if table.dataset is None:
        return None
    key = (table.dataset, table.split)
    if key not in _STORED:
        _STORED.clear()
        _STORED[key] = StoredSplit.load(table.dataset, table.split)
    return _STORED[key]


def _pairs_call(table: _Table, frames: list[int], scans: dict | None = None) -> tuple[list[dict], list[dict]]:
    """The D2D and pair-peer rows of ``frames`` (one sequence's, ascending) -> (rows, what the odometry needs of each
    pair). ``scans``: where to keep the pairs' scans for the odometry, when it runs in this process."""
    from voxbench.tasks import scan_pair

    recipe, stored = _recipe_of(table), _stored_of(table)
    rows, done = [], []
    with one_thread():
        for frame in frames:
            pair = scan_pair(recipe, table.split, frame)
            if stored is not None:
                check_pair(pair, stored, min_points=recipe.grid.min_points)
            info = {
                "dataset": recipe.dataset.name,
                "compensation": recipe.scene.compensation,
                "split": table.split,
                "frame": frame,
                "sequence": pair.sequence,
                "speed_mps": pair.speed_mps,
                "regeneration_checked": stored is not None,
            }
            start = time.perf_counter()
            pair.grid.fit(pair.points_ref)  # the keyframe's voxelisation, counted in every D2D row's time
            fit_ms = 1e3 * (time.perf_counter() - start)
            frame_rows = [_init_row(pair)] if table.floor else []
            frame_rows += _d2d_rows(pair, table.filters, fit_ms, table.seed, table.solver_options)
            frame_rows += _peer_rows(pair, table.pair_peers, table.settings)
            rows += [{**info, **r} for r in frame_rows]
            if table.odometry_peers:
                done.append(
                    {
                        "sequence": pair.sequence,
                        "keyframe_scan": pair.keyframe_scan,
                        "info": info,
                        "T_key_new": pair.T_key_new,
                        "T_perturbation": pair.T_perturbation,
                    }
                )
                if scans is not None:  # keep the scans for the odometry (with their times when KISS-ICP deskews)
                    raw = recipe.scene.compensation == "none"
                    for k, points, scan in (
                        (pair.keyframe_scan, pair.points_ref, pair.key_scan),
                        (pair.keyframe_scan + recipe.scene.frame_stride, pair.points_new, pair.new_scan),
                    ):
                        scans[(pair.sequence, k)] = (points, scan.time_s if raw else None, scan.pose)
            del pair
    return rows, done


def _odometry_call(table: _Table, peer: PeerRow, done: list[dict], scans: dict | None = None) -> tuple[list, list]:
    """The odometry rows of ``peer`` over one sequence's pairs ``done`` and its trajectory errors
    (:func:`_odometry_rows`; the scans not in ``scans`` regenerated)."""
    with one_thread():
        return _odometry_rows(
            _recipe_of(table), table.split, peer, done, {} if scans is None else scans, table.settings
        )


def _pipeline_call(table: _Table) -> list[dict]:
    """KISS-ICP's own pipeline rows of the table (:func:`scene_kiss_pipeline_rows`)."""
    with one_thread():
        df = scene_kiss_pipeline_rows(
            _recipe_of(table),
            table.split,
            max_frames=table.pipeline_frames,
            dataset=table.dataset,
            settings=table.settings,
        )
    return df.to_dict("records")


@dataclass
class _Plan:
    """One table's work: its calls, and what comes back, in the order the rows go."""

    table: _Table
    sequences: dict  # sequence -> its frames (ascending), in sequence order
    missing: dict
    pair_rows: dict = field(default_factory=dict)  # first frame of a call -> rows
    done: dict = field(default_factory=dict)  # sequence -> [(first frame, pair infos)]
    odometry: dict = field(default_factory=dict)  # (sequence, method) -> rows
    trajectories: dict = field(default_factory=dict)  # (sequence, method) -> odometry_errors records
    pipeline_rows: list = field(default_factory=list)

    def frame(self) -> pd.DataFrame:
        rows = []
        for sequence in self.sequences:
            for first in sorted(f for f in self.pair_rows if f in self.sequences[sequence]):
                rows += self.pair_rows[first]
            for peer in self.table.odometry_peers:
                rows += self.odometry.get((sequence, peer.name), [])
        rows += self.pipeline_rows
        df = pd.DataFrame(rows).reindex(columns=list(COLUMNS))
        df.attrs["missing_peers"] = self.missing
        df.attrs["trajectories"] = [t for key in sorted(self.trajectories) for t in self.trajectories[key]]
        return df


def _plan_table(
    recipe,
    split: str,
    *,
    filters,
    peers,
    frames,
    max_frames,
    dataset,
    check_regeneration: bool,
    settings,
    seed: int,
    solver_options,
    kiss_pipeline: bool,
    floor: bool = False,
) -> _Plan:
    """Check a table's arguments (before any work) and cut it into calls."""
    recipe = _resolve_recipe(recipe)
    if recipe.dataset.family != "scene":
        raise ValueError(
            f"{recipe.path}: run_scan_table needs a scene-family recipe, got family {recipe.dataset.family!r}"
        )
    peers = tuple(peer_row(p) for p in peers)
    names = [p.name for p in peers]
    if len(set(names)) < len(names):
        raise ValueError(f"run_scan_table: two peer rows share a name: {names}")
    missing = {p.name: peer_methods.missing_message(ODOMETRY_METHODS.get(p.method, p.method)) for p in peers}
    if kiss_pipeline:
        missing[peer_methods.KISS_PIPELINE_ROW] = peer_methods.missing_message("kiss-icp")
    missing = {m: msg for m, msg in missing.items() if msg is not None}
    n_split = getattr(recipe.splits, split, None) if split in ("train", "val", "test") else None
    if n_split is None:
        raise ValueError(f"{recipe.path}: unknown split {split!r}; expected train, val or test")
    chosen = list(range(n_split)) if frames is None else sorted({int(f) for f in frames})
    if max_frames is not None:
        if max_frames < 1:
            raise ValueError(f"run_scan_table: max_frames must be >= 1, got {max_frames}")
        chosen = chosen[:max_frames]
    if check_regeneration:
        if dataset is None:
            from voxbench.generate import default_output

            dataset = default_output(recipe)
            if not Path(dataset).exists():
                raise FileNotFoundError(
                    f"{dataset}: no dataset of {recipe.path} to check the regenerated pairs against; "
                    f"voxbench generate {recipe.path} (or check_regeneration=False)"
                )
        from voxbench.data import open_dataset

        with open_dataset(dataset) as ds:  # the file and split named now, not in a worker
            dataset = str(ds.path)
            if split not in ds.splits:
                raise ValueError(
                    f"{ds.metadata.get('dataset_id', '?')} ({ds.path}): no split {split!r}; splits: {ds.splits}"
                )
    sequences: dict = {}
    for f in chosen:
        sequences.setdefault(f // recipe.scene.frames_per_sequence, []).append(f)
    table = _Table(
        recipe.text,
        str(recipe.path),
        split,
        dict(filters),
        tuple(p for p in peers if p.name not in missing and p.method not in ODOMETRY_METHODS),
        tuple(p for p in peers if p.name not in missing and p.method in ODOMETRY_METHODS),
        settings,
        seed,
        dict(solver_options or {}),
        dataset if check_regeneration else None,
        max_frames,
        kiss_pipeline and peer_methods.KISS_PIPELINE_ROW not in missing,
        bool(floor),
    )
    return _Plan(table, sequences, missing)


def _execute(plans: list[_Plan], workers: int, progress: bool) -> None:
    """Run every plan's calls over ``workers`` processes (one: here, in order), filling in what comes back."""
    from voxbench.estimators.loading import plugin_folders

    serial = workers <= 1
    scans: dict = {}  # run here: the pairs' scans, kept for the sequence's odometry
    left = {}  # (plan, sequence) -> pair calls still out
    calls = []
    for i, plan in enumerate(plans):
        if plan.table.pipeline:  # the longest call of a table: first
            calls.append(((i, "pipeline", None), _pipeline_call, (plan.table,)))
    for i, plan in enumerate(plans):
        for sequence, frames in plan.sequences.items():
            chunks = [frames[j : j + FRAMES_PER_CALL] for j in range(0, len(frames), FRAMES_PER_CALL)]
            left[(i, sequence)] = len(chunks)
            for chunk in chunks:
                args = (plan.table, chunk, scans) if serial else (plan.table, chunk)
                calls.append(((i, "pairs", (sequence, chunk[0])), _pairs_call, args))
    if not serial:
        for plan in plans:  # refused here, naming the row, rather than as a worker's pickling error
            for name, spec in plan.table.filters.items():
                try:
                    pickle.dumps(spec)
                except Exception as err:
                    raise ValueError(
                        f"run_scan_table: the filter {name!r} cannot be sent to a worker process ({err}); "
                        "give picklable factories (module-level functions or classes) or workers=1"
                    ) from None

    def on_result(key, result):
        i, kind, sequence = key
        plan = plans[i]
        if kind == "pipeline":
            plan.pipeline_rows = result
            return None
        if kind == "odometry":
            plan.odometry[sequence], plan.trajectories[sequence] = result
            if serial and all((sequence[0], p.name) in plan.odometry for p in plan.table.odometry_peers):
                for k in [k for k in scans if k[0] == sequence[0]]:  # the sequence is done: its scans go
                    del scans[k]
            return None
        rows, done = result
        sequence, first = sequence
        plan.pair_rows[first] = rows
        plan.done.setdefault(sequence, []).extend(done)
        if progress:
            _print_frames(plan.table, rows)
        left[(i, sequence)] -= 1
        if left[(i, sequence)] or not plan.table.odometry_peers:
            return None
        done = sorted(plan.done.pop(sequence), key=lambda d: d["keyframe_scan"])
        return [
            (
                (i, "odometry", (sequence, p.name)),
                _odometry_call,
                (plan.table, p, done, scans) if serial else (plan.table, p, done),
            )
            for p in plan.table.odometry_peers
        ]

    pool.run_calls(calls, workers, on_result, folders=[] if serial else plugin_folders())


def _print_frames(table: _Table, rows: list[dict]) -> None:
    by_frame: dict = {}
    for r in rows:
        by_frame.setdefault(r["frame"], []).append(r)
    for frame, frame_rows in by_frame.items():
        print(
            f"{frame_rows[0]['dataset']} {table.split} frame {frame}: forward error (cm) "
            + ", ".join(f"{r['method']} {100 * r['forward_m']:+.2f}" for r in frame_rows),
            flush=True,
        )


def run_scan_table(
    recipe,
    split: str = "test",
    *,
    filters: Mapping[str, FilterFactory | None],
    peers: Iterable[str] = PEERS,
    frames: Iterable[int] | None = None,
    progress: bool = True,
    max_frames: int | None = None,
    dataset=None,
    check_regeneration: bool = True,
    settings=None,
    seed: int = BOOTSTRAP_SEED,
    solver_options: Mapping | None = None,
    kiss_pipeline: bool = False,
    floor: bool = False,
    workers: int = 1,
) -> pd.DataFrame:
    """Table II on the scan pairs of one scene recipe's split: one row per (frame, method).

    recipe: a :class:`~voxbench.recipes.Recipe` or the path of one (scene family).
    filters: ``{name: factory(pair) -> voxel filter, or None}``, one D2D row per entry, the filter
    run at ICET's iteration 7 (:func:`standard_filters` gives no rejection, 2-sigma, 2-sigma + DNN,
    oracle). peers: methods of :data:`PEERS` (``small_gicp-gicp``, ``small_gicp-vgicp``, ``kiss-icp``
    on the pair, ``kiss-icp-odometry`` over the sequence); one whose package is not installed is left
    out and its :func:`voxbench.peers.missing_message` is kept in ``df.attrs["missing_peers"]``
    (:func:`summarize` reports it), not raised. kiss_pipeline: also KISS-ICP's own pipeline on the
    pairs exported in the KITTI layout (:func:`scene_kiss_pipeline_rows`, the last rows). floor: also the
    :data:`INIT_ROW` row of every pair (``T_init`` itself, kind ``floor``: what a method must beat). frames: the
    frame indices to run (default all of the split), in ascending order; max_frames: at most that
    many of them (the first ones).
    dataset: the stored dataset the pairs are checked against (a path or id; default the recipe's
    default output, ``$VOXBENCH_DATA_DIR/<id>.h5``): each regenerated pair must equal its frame
    (:func:`check_pair`, else :class:`RegenerationError` naming the dataset and frame);
    ``check_regeneration=False`` skips it (then no dataset is needed, and the rows say so).
    settings: the peers' settings (default ``voxbench/peers.toml``); seed: the filter batches'
    sampling (per frame, :func:`_frame_rng`); solver_options: extra arguments of
    :func:`~voxbench.registration.solve_scan_points` (e.g. ``remove_moving=True``).
    workers: processes the pairs are spread over, :data:`FRAMES_PER_CALL` at a time (a sequence's
    odometry once its pairs are done); the rows are those of ``workers=1`` in the same order, but
    for the times; the filters must then pickle (:func:`standard_filters`' do).

    Everything starts from the pair's ``T_init`` and each method runs on one thread
    (:func:`one_thread`; with workers, one per process). Returns a DataFrame with the columns of
    :data:`COLUMNS` (m, rad, ms).
    """
    return run_scan_tables(
        [
            dict(
                recipe=recipe,
                split=split,
                filters=filters,
                peers=peers,
                frames=frames,
                max_frames=max_frames,
                dataset=dataset,
                check_regeneration=check_regeneration,
                settings=settings,
                seed=seed,
                solver_options=solver_options,
                kiss_pipeline=kiss_pipeline,
                floor=floor,
            )
        ],
        workers=workers,
        progress=progress,
    )[0]


def run_scan_tables(tables: Iterable[Mapping], *, workers: int = 1, progress: bool = True) -> list[pd.DataFrame]:
    """:func:`run_scan_table` of each of ``tables`` (mappings of its keyword arguments, ``recipe`` included, but
    ``workers`` and ``progress``), their calls spread together over ``workers`` processes: one table's rows each.
    Every table's arguments are checked before any work."""
    defaults = dict(
        split="test",
        peers=PEERS,
        frames=None,
        max_frames=None,
        dataset=None,
        check_regeneration=True,
        settings=None,
        seed=BOOTSTRAP_SEED,
        solver_options=None,
        kiss_pipeline=False,
        floor=False,
    )
    plans = []
    for t in tables:
        args = {**defaults, **t}
        recipe, split = args.pop("recipe"), args.pop("split")
        plans.append(_plan_table(recipe, split, **args))
    _execute(plans, workers, progress)
    return [plan.frame() for plan in plans]


def scene_kiss_pipeline_rows(
    recipe,
    split: str = "test",
    *,
    max_frames: int | None = None,
    dataset=None,
    settings=None,
    dataloader: str = "generic",
) -> pd.DataFrame:
    """The :data:`voxbench.peers.KISS_PIPELINE_ROW` rows of a scene recipe's split: its first ``max_frames`` pairs
    exported in the KITTI layout (:func:`voxbench.kitti.export_kitti`, into a temporary folder; from ``dataset``,
    a path or id, when given, so its scans are checked against it) and KISS-ICP's own pipeline run on each
    sequence (:func:`voxbench.peers.kiss_pipeline_rows`). ``frame`` is the pair's unit index, as in
    :func:`run_scan_table`'s rows, which these can be concatenated with. Raises
    :class:`voxbench.peers.PeerNotInstalled` without kiss-icp.
    """
    import tempfile

    from voxbench.kitti import export_kitti

    recipe = _resolve_recipe(recipe)
    peer_methods._import("kiss-icp")
    rows = []
    with tempfile.TemporaryDirectory(prefix="voxbench-kitti-") as tmp:
        summary = export_kitti(
            dataset if dataset is not None else recipe, Path(tmp) / "export", split=split, max_frames=max_frames
        )
        for seq, info in summary.sequences.items():
            for r in peer_methods.kiss_pipeline_rows(
                summary.path, seq, settings, stride=recipe.scene.frame_stride, dataloader=dataloader
            ):
                rows.append(
                    {**r, "dataset": recipe.dataset.name, "sequence": info["voxbench_sequence"], "speed_mps": np.nan}
                )
    return pd.DataFrame(rows).reindex(columns=list(COLUMNS))


def run_kitti_scan_table(
    recipe,
    split: str = "test",
    *,
    filters: Mapping[str, FilterFactory | None],
    peers: Iterable[str] = peer_methods.METHODS,
    kiss_pipeline: bool = True,
    max_frames: int | None = None,
    progress: bool = True,
    settings=None,
    seed: int = BOOTSTRAP_SEED,
    dataloader: str = "generic",
) -> pd.DataFrame:
    """Table II on the scan pairs of a ``kitti``-family recipe's split (real scans, or an export): one row per (frame, method).

    The pairs are :func:`voxbench.tasks.kitti_pair` (the folder's scans and ground-truth poses, the
    same placements as the scene family's): the D2D rows of ``filters`` and the pair peers of
    ``peers`` (:data:`voxbench.peers.METHODS`) from each pair's ``T_init``, as :func:`run_scan_table`;
    and, with ``kiss_pipeline``, KISS-ICP's own pipeline over each sequence's scans
    (:func:`voxbench.peers.kiss_pipeline_rows`, row :data:`voxbench.peers.KISS_PIPELINE_ROW`; its
    ``dataloader``), scored on the same pairs. There is nothing to regenerate: the rows say
    ``regeneration_checked`` False. frames: the first ``max_frames`` of the split (default all).
    A peer not installed is left out and named in ``df.attrs["missing_peers"]``.
    Returns a DataFrame with the columns of :data:`COLUMNS`.
    """
    from voxbench.tasks import kitti_pair, kitti_root, kitti_sequences

    recipe = _resolve_recipe(recipe)
    if recipe.dataset.family != "kitti":
        raise ValueError(
            f"{recipe.path}: run_kitti_scan_table needs a kitti-family recipe, got {recipe.dataset.family!r}"
        )
    wanted = {m: peer_methods.missing_message(m) for m in (*peers, *(["kiss-icp"] if kiss_pipeline else []))}
    missing = {
        (peer_methods.KISS_PIPELINE_ROW if m == "kiss-icp" and m not in peers else m): msg
        for m, msg in wanted.items()
        if msg is not None
    }
    pair_peers = [m for m in peers if m not in missing]
    chosen = list(range(getattr(recipe.splits, split)))[:max_frames]
    src, rows = recipe.source, []
    with one_thread():
        for frame in chosen:
            pair = kitti_pair(recipe, split, frame)
            info = {
                "dataset": recipe.dataset.name,
                "compensation": "as recorded",
                "split": split,
                "frame": frame,
                "sequence": pair.sequence,
                "speed_mps": pair.speed_mps,
                "regeneration_checked": False,
            }
            start = time.perf_counter()
            pair.grid.fit(pair.points_ref)  # the keyframe's voxelisation, counted in every D2D row's time
            fit_ms = 1e3 * (time.perf_counter() - start)
            frame_rows = _d2d_rows(pair, filters, fit_ms, seed, {}) + _peer_rows(pair, pair_peers, settings)
            rows += [{**info, **r} for r in frame_rows]
            if progress:
                print(
                    f"{recipe.dataset.name} {split} frame {frame}: forward error (cm) "
                    + ", ".join(f"{r['method']} {100 * r['forward_m']:+.2f}" for r in frame_rows),
                    flush=True,
                )
        if kiss_pipeline and peer_methods.KISS_PIPELINE_ROW not in missing:
            sequences = kitti_sequences(recipe, split)
            for which in sorted({f // src.frames_per_sequence for f in chosen}):
                mine = [f for f in chosen if f // src.frames_per_sequence == which]
                last = mine[-1] % src.frames_per_sequence + src.frame_stride
                odo = peer_methods.kiss_pipeline_rows(
                    kitti_root(recipe),
                    sequences[which],
                    settings,
                    stride=src.frame_stride,
                    dataloader=dataloader,
                    n_scans=last + 1,
                )
                for f in mine:
                    r = odo[f % src.frames_per_sequence]
                    rows.append(
                        {
                            **r,
                            "dataset": recipe.dataset.name,
                            "compensation": "as recorded",
                            "split": split,
                            "frame": f,
                            "regeneration_checked": False,
                        }
                    )
    df = pd.DataFrame(rows).reindex(columns=list(COLUMNS))
    df.attrs["missing_peers"] = missing
    return df


# --------------------------------------------------------------------------------------
# the summary
# --------------------------------------------------------------------------------------

#: The summary's statistics: (name, statistic of :func:`voxbench.evaluation.bootstrap_frames`, columns).
SUMMARY_STATISTICS = (
    ("rms_forward_m", "rms", ["forward_m"]),
    ("rms_translation_m", "rms", ["forward_m", "lateral_m", "vertical_m"]),
    ("rms_rotation_rad", "rms", ["rotation_rad"]),
    ("median_ms", "median", ["ms"]),
    ("mean_nees_icet", "mean", ["nees_icet"]),
    ("mean_nees_sandwich", "mean", ["nees_sandwich"]),
)


def odometry_summary(trajectories: list[dict]) -> pd.DataFrame:
    """Per (dataset, method) of a table's odometry runs (``df.attrs["trajectories"]``, one
    :func:`voxbench.evaluation.odometry_errors` record per sequence): ``sequences``, ``scans``, ``path_m``, and the
    errors pooled over the sequences as their definitions pool them: ``ape_rms_m`` and ``rpe_rms_m`` (RMS over all
    scans / steps), ``rte_percent`` (the mean over all KITTI segments; NaN when no sequence is 100 m long),
    ``rte_segments``."""
    columns = [
        "dataset",
        "method",
        "sequences",
        "scans",
        "path_m",
        "ape_rms_m",
        "rpe_rms_m",
        "rte_percent",
        "rte_segments",
    ]
    if not trajectories:
        return pd.DataFrame(columns=columns)
    t = pd.DataFrame(trajectories)
    out = []
    for (dataset, method), g in t.groupby(["dataset", "method"], sort=False):
        steps = (g["scans"] - 1).clip(lower=0)
        segments = int(g["rte_segments"].sum())
        out.append(
            {
                "dataset": dataset,
                "method": method,
                "sequences": len(g),
                "scans": int(g["scans"].sum()),
                "path_m": float(g["path_m"].sum()),
                "ape_rms_m": float(np.sqrt((g["ape_rms_m"] ** 2 * g["scans"]).sum() / g["scans"].sum())),
                "rpe_rms_m": float(np.sqrt((g["rpe_rms_m"].fillna(0) ** 2 * steps).sum() / max(steps.sum(), 1))),
                "rte_percent": float(100 * g["rte_error_sum"].sum() / segments) if segments else np.nan,
                "rte_segments": segments,
            }
        )
    return pd.DataFrame(out).reindex(columns=columns)


def missing_peers(df: pd.DataFrame) -> dict[str, str]:
    """The peers :func:`run_scan_table` left out (not installed): {method: install message}."""
    return dict(df.attrs.get("missing_peers", {}))


def summarize(
    df: pd.DataFrame,
    *,
    seed: int = BOOTSTRAP_SEED,
    n_resamples: int = ev.DEFAULT_BOOTSTRAP_RESAMPLES,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """Per (dataset, method) of a :func:`run_scan_table` frame: the Table II figures with bootstrap intervals.

    Columns: ``dataset``, ``compensation``, ``method``, ``kind``, ``frames``, ``failures``;
    for each of :data:`SUMMARY_STATISTICS` the value and its ``_low`` / ``_high`` interval
    (:func:`voxbench.evaluation.bootstrap_frames` over the frames, ``n_resamples`` resamples,
    ``confidence``): ``rms_forward_m``, ``rms_translation_m`` (of the 3-d error's norm),
    ``rms_rotation_rad``, ``median_ms``, ``mean_nees_icet``, ``mean_nees_sandwich`` (over the frames
    with a finite NEES: not the failures, NaN for the peers), ``nees_frames`` (how many), ``mean_dof``
    (the covariances' mean rank, the NEES an honest covariance gives on average), ``mean_voxels``
    and ``mean_rejected``; ``note`` (a peer not installed: its install message, the figures NaN).
    Every statistic's resamples come from a generator seeded with ``seed``, so methods with the
    same frames are resampled on the same frames (paired).
    """
    out = []
    keys = list(dict.fromkeys(zip(df["dataset"], df["method"]))) if len(df) else []
    for dataset, method in keys:
        g = df[(df["dataset"] == dataset) & (df["method"] == method)]
        row = {
            "dataset": dataset,
            "compensation": g["compensation"].iloc[0],
            "method": method,
            "kind": g["kind"].iloc[0],
            "frames": len(g),
            "failures": int(g["failure"].astype(bool).sum()),
        }
        for name, statistic, cols in SUMMARY_STATISTICS:
            v = g[cols].to_numpy(dtype=np.float64)
            v = v[np.isfinite(v).all(axis=1)]
            if len(v) == 0:
                row.update({name: np.nan, f"{name}_low": np.nan, f"{name}_high": np.nan})
                continue
            b = ev.bootstrap_frames(
                v if len(cols) > 1 else v[:, 0],
                statistic,
                np.random.default_rng(seed),
                n_resamples=n_resamples,
                confidence=confidence,
            )
            row.update({name: b["value"], f"{name}_low": b["low"], f"{name}_high": b["high"]})
        nees = g["nees_sandwich"].to_numpy(dtype=np.float64)
        row["nees_frames"] = int(np.isfinite(nees).sum())
        row["mean_dof"] = float(g["dof_sandwich"].mean()) if g["dof_sandwich"].notna().any() else np.nan
        row["mean_voxels"] = float(g["n_voxels"].mean()) if g["n_voxels"].notna().any() else np.nan
        row["mean_rejected"] = float(g["n_rejected"].mean()) if g["n_rejected"].notna().any() else np.nan
        row["note"] = ""
        out.append(row)
    datasets = list(dict.fromkeys(df["dataset"])) if len(df) else [""]
    for method, message in missing_peers(df).items():
        for dataset in datasets:
            out.append(
                {
                    "dataset": dataset,
                    "method": method,
                    # a row's name starts with its method's ("kiss-icp-odometry (defaults)")
                    "kind": "odometry" if method.split(" ")[0] in ODOMETRY_METHODS else "peer",
                    "frames": 0,
                    "note": message,
                }
            )
    columns = ["dataset", "compensation", "method", "kind", "frames", "failures"]
    columns += [f"{n}{s}" for n, _, _ in SUMMARY_STATISTICS for s in ("", "_low", "_high")]
    columns += ["nees_frames", "mean_dof", "mean_voxels", "mean_rejected", "note"]
    return pd.DataFrame(out).reindex(columns=columns)
