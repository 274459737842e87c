"""The rows of one scan pair of Table II: its floor, the D2D rows solved together, the peers on the pair and
KISS-ICP as an odometry, with their error and NEES fields."""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np

from voxbench import evaluation as ev
from voxbench.scan import peers as peer_methods
from voxbench.scan.moving import ConsensusFilter
from voxbench.scan.voxels import ScanSolution
from voxbench.scan.covariance import pair_errors, solution_nees
from voxbench.scan.icet import solve_scan_variants
from voxbench.scan.names import CONSENSUS_OPTION, INIT_ROW, ODOMETRY_METHODS, PEERS, POSE_KEY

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
    solved together (:func:`~voxbench.scan.icet.solve_scan_variants`: the steps they share taken once, each row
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
                POSE_KEY: np.asarray(sol.T, dtype=np.float64),
            }
        )
    return rows


@dataclass(frozen=True)
class PeerRow:
    """A peer row of Table II under a name of its own: ``method`` (one of :data:`PEERS`) run with ``settings`` (a
    mapping of ``voxbench/scan/peers.toml``'s fields, or None: the table's ``settings``). A plain method name in a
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
    small_gicp's preprocessing (:func:`voxbench.scan.peers.register_pairs`), a row with settings of its own runs alone."""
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
