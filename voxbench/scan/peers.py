"""Peer registration methods beside the D2D rows of Table II: small_gicp GICP and VGICP, and KISS-ICP.

Three methods behind one interface, on the same scan pairs and from the same initial
estimate as voxbench's solver:

    result = register_pair("small_gicp-vgicp", points_ref, points_new, T_init)   # PeerResult
    poses = odometry("kiss-icp", scans)                                         # [(4, 4), ...]

``T`` has the meaning of :class:`voxbench.scan.voxels.ScanSolution`'s: the pose of the new
sensor in the keyframe frame, so ``points_new @ T[:3, :3].T + T[:3, 3]`` lands on
``points_ref`` (compare it with the pair's ``T_key_new``).

- ``small_gicp-gicp`` / ``small_gicp-vgicp``: ``small_gicp.preprocess_points`` on both scans
  (voxel-grid downsampling, kd-tree, per-point covariances), then ``small_gicp.align``
  from ``T_init``: GICP against the keyframe's points and kd-tree, VGICP against a
  ``small_gicp.GaussianVoxelMap`` of the keyframe. Scan-to-scan, one thread.
- ``kiss-icp``: a fresh ``kiss_icp.kiss_icp.KissICP`` pipeline is fed the keyframe (which
  becomes its local map, at the identity) and then the new scan. KISS-ICP has no
  initial-estimate argument: it predicts each frame's pose by constant velocity,
  ``last_pose @ last_delta``, and after one frame ``last_pose`` is the identity. So the
  pair's ``T_init`` is put in as ``last_delta`` before the new scan: KISS-ICP then starts
  from exactly ``T_init``, like the other rows (from the identity instead, which is what a
  fresh pipeline would do, it would start 1-2 m off at highway speed and the row would
  measure the prediction, not the registration). The pair's scans are already motion
  compensated by the recipe, so no per-return times are passed and KISS-ICP does not
  deskew them. As an :func:`odometry` it runs as its authors run it, with its own
  prediction, adaptive threshold, local map and (given per-return times) deskewing.

Every setting (voxel sizes, correspondence distances, iterations, threads, the KISS-ICP
config) is in ``voxbench/scan/peers.toml`` (:data:`SETTINGS_PATH`), read by
:func:`load_settings`. The packages are an optional extra (``pip install -e ".[peers]"``):
:func:`available` says whether a method can run, and calling a method whose package is
missing raises :class:`PeerNotInstalled` with that install line.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from voxbench.data.files import read_toml

SETTINGS_PATH = Path(__file__).with_name("peers.toml")
METHODS = ("small_gicp-gicp", "small_gicp-vgicp", "kiss-icp")
INSTALL_HINT = 'pip install -e ".[peers]"'
_MODULE = {"small_gicp-gicp": "small_gicp", "small_gicp-vgicp": "small_gicp", "kiss-icp": "kiss_icp.kiss_icp"}
_DISTRIBUTION = {"small_gicp-gicp": "small-gicp", "small_gicp-vgicp": "small-gicp", "kiss-icp": "kiss-icp"}

# the settings file's fields: a type, or a nested table; "?" marks an optional field
_SCHEMA = {
    "threads": int,
    "small_gicp": {
        "downsampling_resolution_m": float,
        "num_neighbors": int,
        "max_correspondence_distance_m": float,
        "max_iterations": int,
        "rotation_epsilon_rad": float,
        "translation_epsilon_m": float,
        "vgicp": {"voxel_resolution_m": float},
    },
    "kiss_icp": {
        "data": {"max_range": float, "min_range": float, "deskew": bool},
        "mapping": {"voxel_size": float, "max_points_per_voxel": int},
        "registration": {"max_num_iterations": int, "convergence_criterion": float},
        "adaptive_threshold": {"initial_threshold": float, "min_motion_th": float, "fixed_threshold?": float},
    },
}
_NONNEGATIVE = {"kiss_icp.data.min_range", "kiss_icp.adaptive_threshold.min_motion_th"}


class PeerNotInstalled(ImportError):
    """The package a peer method needs is not installed; the message says how to install it."""


@dataclass
class PeerResult:
    """One pair registered by a peer method.

    T: (4, 4) float64, pose of the new sensor in the keyframe frame (maps new-scan points
    onto the keyframe). ms: wall time of the whole pair on the settings' threads, both
    scans' preprocessing included, milliseconds. converged, iterations: as the method
    reports them; ``None`` where it does not (KISS-ICP reports neither).
    """

    T: np.ndarray
    ms: float
    converged: bool | None
    iterations: int | None


# --------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------


def load_settings(path: str | Path | None = None) -> dict:
    """The peers' settings from a TOML file (default :data:`SETTINGS_PATH`), validated.

    Returns the nested dict of the file (see ``voxbench/scan/peers.toml`` for the fields and
    units). Raises ``ValueError`` naming the file and the field that is missing, unknown,
    of the wrong type or out of range, and ``FileNotFoundError`` naming a missing file.
    """
    path = Path(SETTINGS_PATH if path is None else path)
    return validate_settings(read_toml(path, "peer settings file"), source=str(path))


def validate_settings(settings: Mapping, source: str = "<settings>") -> dict:
    """Check a settings mapping against the fields of ``peers.toml``; returns it as a plain dict.

    source: where the mapping came from, for the error messages.
    """
    _check_table(settings, _SCHEMA, source, "")
    return _plain(settings)


def _check_table(table, schema: dict, source: str, prefix: str) -> None:
    if not isinstance(table, Mapping):
        raise ValueError(f"{source}: [{prefix.rstrip('.')}] must be a table, got {type(table).__name__}")
    known = {key.rstrip("?") for key in schema}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ValueError(
            f"{source}: unknown field {prefix}{unknown[0]}; known in this table: {', '.join(sorted(known))}"
        )
    for key, kind in schema.items():
        name, optional = key.rstrip("?"), key.endswith("?")
        field = prefix + name
        if name not in table:
            if optional:
                continue
            raise ValueError(f"{source}: missing field {field}")
        value = table[name]
        if isinstance(kind, dict):
            _check_table(value, kind, source, field + ".")
            continue
        ok = (
            isinstance(value, bool)
            if kind is bool
            else (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and (kind is float or isinstance(value, int))
            )
        )
        if not ok:
            raise ValueError(f"{source}: {field} must be {kind.__name__}, got {value!r}")
        if kind is not bool and (value < 0 if field in _NONNEGATIVE else value <= 0):
            bound = ">= 0" if field in _NONNEGATIVE else "> 0"
            raise ValueError(f"{source}: {field} must be {bound}, got {value!r}")


def _plain(table):
    return {k: _plain(v) for k, v in table.items()} if isinstance(table, Mapping) else table


def resolve_settings(settings) -> dict:
    """The peers' settings from ``settings``: None (``voxbench/scan/peers.toml``), a path to a settings TOML, or a mapping
    of its fields; validated (:func:`load_settings`, :func:`validate_settings`)."""
    if settings is None or isinstance(settings, (str, Path)):
        return load_settings(settings)
    return validate_settings(settings)


# --------------------------------------------------------------------------------------
# availability
# --------------------------------------------------------------------------------------


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"unknown peer method {method!r}; known: {', '.join(METHODS)}")


def _import(method: str):
    """The method's module, or :class:`PeerNotInstalled` saying how to install it."""
    _check_method(method)
    try:
        return importlib.import_module(_MODULE[method])
    except ImportError as err:
        raise PeerNotInstalled(
            f"peer method {method!r} needs the Python package {_DISTRIBUTION[method]!r}, which is not installed "
            f"({err}); install the peers with {INSTALL_HINT} in the voxbench folder"
        ) from None


def available(method: str) -> bool:
    """Whether ``method`` (one of :data:`METHODS`) can run: its package imports."""
    try:
        _import(method)
    except PeerNotInstalled:
        return False
    return True


def missing_message(method: str) -> str | None:
    """Why ``method`` cannot run (the install line), or ``None`` when it can."""
    try:
        _import(method)
    except PeerNotInstalled as err:
        return str(err)
    return None


# --------------------------------------------------------------------------------------
# one pair
# --------------------------------------------------------------------------------------


def register_pair(method: str, points_ref, points_new, T_init, settings=None) -> PeerResult:
    """Register one scan pair with a peer method, starting from ``T_init``.

    method: one of :data:`METHODS`.
    points_ref: (P, 3) float, keyframe returns in the keyframe sensor frame, m.
    points_new: (Q, 3) float, new-scan returns in the new sensor frame, m.
    T_init: (4, 4) float, initial estimate of the new sensor's pose in the keyframe frame.
    settings: a path to a settings TOML, a mapping of its fields, or ``None`` for
    ``voxbench/scan/peers.toml``.
    Returns a :class:`PeerResult` whose ``T`` maps new-scan points onto the keyframe.
    Raises :class:`PeerNotInstalled` when the method's package is missing.
    """
    return register_pairs([method], points_ref, points_new, T_init, settings)[method]


def register_pairs(methods: Sequence[str], points_ref, points_new, T_init, settings=None) -> dict[str, PeerResult]:
    """:func:`register_pair` for several methods on one pair: ``{method: PeerResult}``, in the order of ``methods``.

    small_gicp's GICP and VGICP preprocess both scans the same way (the ``[small_gicp]`` settings), so the two
    share one :func:`small_gicp.preprocess_points` of each scan: the results are those of separate calls, and
    each method's ``ms`` is the time it would take alone (the shared preprocessing counted in both).
    """
    for method in methods:
        _check_method(method)
    cfg = resolve_settings(settings)
    points_ref = _points(points_ref, "points_ref")
    points_new = _points(points_new, "points_new")
    T_init = _pose(T_init, "T_init")
    shared = None  # ((ref cloud, tree), new cloud, ms) of the small_gicp preprocessing
    out = {}
    for method in methods:
        module = _import(method)
        if method == "kiss-icp":
            out[method] = _kiss_pair(module, points_ref, points_new, T_init, cfg)
            continue
        if shared is None:
            start = time.perf_counter()
            ref, (new, _) = (
                _small_gicp_preprocess(module, points_ref, cfg),
                _small_gicp_preprocess(module, points_new, cfg),
            )
            shared = ref, new, 1e3 * (time.perf_counter() - start)
        out[method] = _small_gicp_aligned(module, *shared, T_init, cfg, vgicp=method == "small_gicp-vgicp")
    return out


def _small_gicp_aligned(sg, ref, source, preprocess_ms: float, T_init, cfg, vgicp: bool) -> PeerResult:
    """GICP (or VGICP) of the preprocessed ``source`` onto ``ref`` = (cloud, kd-tree), timed from the preprocessing."""
    start = time.perf_counter()
    target = _small_gicp_target(sg, ref, cfg, vgicp)
    result = _small_gicp_align(sg, target, source, T_init, cfg, vgicp)
    ms = preprocess_ms + 1e3 * (time.perf_counter() - start)
    return PeerResult(
        np.array(result.T_target_source, dtype=np.float64), ms, bool(result.converged), int(result.iterations)
    )


def _small_gicp_preprocess(sg, points: np.ndarray, cfg: dict):
    s = cfg["small_gicp"]
    return sg.preprocess_points(
        points,
        downsampling_resolution=s["downsampling_resolution_m"],
        num_neighbors=s["num_neighbors"],
        num_threads=cfg["threads"],
    )


def _small_gicp_target(sg, ref, cfg: dict, vgicp: bool):
    """What a scan is registered against, from its preprocessed (cloud, kd-tree): those for GICP, a Gaussian voxel
    map of the cloud for VGICP."""
    cloud, tree = ref
    if not vgicp:
        return cloud, tree
    voxelmap = sg.GaussianVoxelMap(cfg["small_gicp"]["vgicp"]["voxel_resolution_m"])
    voxelmap.insert(cloud)
    return voxelmap


def _small_gicp_align(sg, target, source, T_guess: np.ndarray, cfg: dict, vgicp: bool):
    s = cfg["small_gicp"]
    common = dict(
        max_correspondence_distance=s["max_correspondence_distance_m"],
        num_threads=cfg["threads"],
        max_iterations=s["max_iterations"],
        rotation_epsilon=s["rotation_epsilon_rad"],
        translation_epsilon=s["translation_epsilon_m"],
    )
    if vgicp:
        return sg.align(target, source, init_T_target_source=T_guess, **common)
    cloud, tree = target
    return sg.align(cloud, source, tree, init_T_target_source=T_guess, registration_type="GICP", **common)


def _kiss_pipeline(kiss_module, cfg: dict):
    """A fresh KISS-ICP pipeline from the settings' ``kiss_icp`` tables.

    KISS-ICP fixes its TBB thread count when the first pipeline of a process is built.
    """
    from kiss_icp.config import KISSConfig

    k = cfg["kiss_icp"]
    config = KISSConfig(
        data=k["data"],
        mapping=k["mapping"],
        adaptive_threshold=k["adaptive_threshold"],
        registration={**k["registration"], "max_num_threads": cfg["threads"]},
    )
    return kiss_module.KissICP(config)


_NO_TIMES = np.empty(0)


def _kiss_pair(kiss_module, points_ref, points_new, T_init, cfg) -> PeerResult:
    start = time.perf_counter()
    pipeline = _kiss_pipeline(kiss_module, cfg)
    pipeline.register_frame(points_ref, _NO_TIMES)  # the keyframe: the local map, at the identity
    pipeline.last_delta = T_init.copy()  # the constant-velocity prediction for the new scan is T_init
    pipeline.register_frame(points_new, _NO_TIMES)
    ms = 1e3 * (time.perf_counter() - start)
    return PeerResult(np.array(pipeline.last_pose, dtype=np.float64), ms, None, None)


# --------------------------------------------------------------------------------------
# odometry over a sequence
# --------------------------------------------------------------------------------------


def odometry(
    method: str, scans: Sequence, settings=None, times: Sequence | None = None, *, initial_motion=None
) -> list[np.ndarray]:
    """Run a peer method as an odometry over consecutive scans.

    scans: K arrays (P_k, 3) float, each scan's returns in its own sensor frame, m.
    settings: as for :func:`register_pair`.
    times: ``None``, or K arrays (P_k,) float, each return's firing time, s (kiss-icp only):
    KISS-ICP then deskews each scan with its constant-velocity motion (when
    ``kiss_icp.data.deskew`` is true) to the scan's last firing time, and the returned pose
    is moved back, by the same motion model, to the scan's first firing time (voxbench's
    ``Scan.points`` are in the sensor frame at the sweep start ``t0``).
    initial_motion: (4, 4) float, the sensor's motion over one scan interval before the
    first scan, the guess of scan 1's pose in scan 0's frame (default the identity); later
    scans are predicted by constant velocity, by both methods. KISS-ICP also deskews scan 0
    with it: left at the identity, scan 0 enters the local map undeskewed (KISS-ICP's own
    start) and, with ``times``, the later deskewed scans are registered to a smeared map.
    Returns K poses (4, 4) float64: each scan's sensor pose in scan 0's frame (the first is
    the identity). kiss-icp runs its own pipeline (prediction, adaptive threshold, local
    map); small_gicp chains frame-to-frame registrations, each started from the previous
    relative motion, as small_gicp's scan-to-scan odometry example does.
    """
    module = _import(method)
    cfg = resolve_settings(settings)
    if len(scans) == 0:
        raise ValueError("odometry needs at least one scan; got none")
    scans = [_points(p, f"scans[{k}]") for k, p in enumerate(scans)]
    motion = np.eye(4) if initial_motion is None else _pose(initial_motion, "initial_motion")
    if times is not None:
        if method != "kiss-icp":
            raise ValueError(
                f"times are for kiss-icp's deskewing; {method} does not deskew: pass motion-compensated "
                "scans and times=None"
            )
        if len(times) != len(scans):
            raise ValueError(f"times has {len(times)} arrays for {len(scans)} scans")
        times = [_times(t, len(p), f"times[{k}]") for k, (t, p) in enumerate(zip(times, scans))]
    if method == "kiss-icp":
        return _kiss_odometry(module, scans, times, motion, cfg)
    return _small_gicp_odometry(module, scans, motion, cfg, vgicp=method == "small_gicp-vgicp")


def _kiss_odometry(kiss_module, scans, times, motion, cfg) -> list[np.ndarray]:
    pipeline = _kiss_pipeline(kiss_module, cfg)
    deskew = times is not None and cfg["kiss_icp"]["data"]["deskew"]
    # the constant-velocity motion before scan 0: it deskews scan 0 and predicts scan 1
    pipeline.last_delta = motion.copy()
    poses = []
    for k, points in enumerate(scans):
        delta = np.array(pipeline.last_delta, dtype=np.float64)  # the motion this scan is deskewed with
        pipeline.register_frame(points, _NO_TIMES if times is None else times[k])
        pose_end = np.array(pipeline.last_pose, dtype=np.float64)
        # deskewed to the last firing time: the first one is one motion earlier, T_end @ delta^-1
        poses.append(pose_end @ np.linalg.inv(delta) if deskew else pose_end)
    first = np.linalg.inv(poses[0])  # scan 0 enters the empty map at the prediction, `motion`
    return [first @ T for T in poses]


def _small_gicp_odometry(sg, scans, motion, cfg, vgicp: bool) -> list[np.ndarray]:
    poses = [np.eye(4)]
    target = _small_gicp_target(sg, _small_gicp_preprocess(sg, scans[0], cfg), cfg, vgicp)
    for points in scans[1:]:
        scan = _small_gicp_preprocess(sg, points, cfg)  # the source now, the target of the next scan
        motion = np.array(_small_gicp_align(sg, target, scan[0], motion, cfg, vgicp).T_target_source, dtype=np.float64)
        poses.append(poses[-1] @ motion)
        target = _small_gicp_target(sg, scan, cfg, vgicp)
    return poses


# --------------------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------------------


def _points(points, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if len(arr) == 0:
        raise ValueError(f"{name} has no points")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} has non-finite coordinates")
    return arr


def _pose(T, name: str) -> np.ndarray:
    arr = np.array(T, dtype=np.float64)
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {arr.shape}")
    R = arr[:3, :3]
    if not (
        np.isfinite(arr).all()
        and np.allclose(arr[3], [0, 0, 0, 1])
        and np.allclose(R @ R.T, np.eye(3), atol=1e-6)
        and np.linalg.det(R) > 0
    ):
        raise ValueError(f"{name} must be a rigid transform (rotation block orthonormal, last row 0 0 0 1)")
    return arr


def _times(t, n: int, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(t, dtype=np.float64).ravel()
    if len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} times for {n} points")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} has non-finite times")
    if n > 1 and np.ptp(arr) <= 0:
        raise ValueError(f"{name}: every return has the same time; KISS-ICP deskews over the spread of the times")
    return arr


# --------------------------------------------------------------------------------------
# KISS-ICP's own pipeline on a sequence in the KITTI odometry layout
# --------------------------------------------------------------------------------------

#: The Table II row of KISS-ICP's own pipeline run on a KITTI-layout sequence (:func:`kiss_pipeline_rows`).
KISS_PIPELINE_ROW = "KISS-ICP pipeline (exported sequence)"
KISS_DATALOADERS = ("generic", "kitti")


def kiss_pipeline_config(cfg: dict, out_dir) -> dict:
    """The KISS-ICP YAML config (a dict) of the settings' ``kiss_icp`` tables, results written under ``out_dir``."""
    k = cfg["kiss_icp"]
    return {
        "out_dir": str(out_dir),
        "data": dict(k["data"]),
        "mapping": dict(k["mapping"]),
        "adaptive_threshold": dict(k["adaptive_threshold"]),
        "registration": {**k["registration"], "max_num_threads": cfg["threads"]},
    }


def kiss_pipeline(
    folder, sequence="00", settings=None, *, dataloader: str = "generic", out_dir=None, n_scans: int = -1
) -> np.ndarray:
    """Run KISS-ICP's own ``OdometryPipeline`` on sequence ``sequence`` of a KITTI-layout ``folder``.

    This is KISS-ICP as its command line runs it (``kiss_icp_pipeline --dataloader generic
    <folder>/sequences/NN/velodyne``, or ``--dataloader kitti <folder> --sequence NN``): its dataloader
    reads the ``.bin`` files, its pipeline predicts each pose by constant velocity from the identity,
    keeps its own local map and adaptive threshold, and writes its results (``<out_dir>/latest/``).
    ``generic`` reads the scans as they are (no per-point times: no deskewing; an ego-compensated
    export needs none); ``kitti`` also applies KITTI's vertical-angle scan correction
    (``_correct_kitti_scan``, for KITTI's HDL-64E calibration), which a simulated sensor does not need.
    settings: the ``kiss_icp`` tables of ``voxbench/scan/peers.toml`` (as :func:`register_pair`); out_dir:
    where KISS-ICP writes its results (default: a temporary folder, removed); n_scans: run on the first
    ``n_scans`` scans only (KISS-ICP's ``--n-scans``; -1: all).
    Returns (K, 4, 4) float64: each scan's velodyne pose in the first scan's frame, as KISS-ICP estimates it.
    Raises :class:`PeerNotInstalled` without kiss-icp, ValueError for an unknown dataloader.
    """
    import tempfile

    _import("kiss-icp")
    if dataloader not in KISS_DATALOADERS:
        raise ValueError(f"kiss_pipeline: dataloader must be one of {', '.join(KISS_DATALOADERS)}, got {dataloader!r}")
    import yaml
    from kiss_icp.datasets import dataset_factory
    from kiss_icp.pipeline import OdometryPipeline

    from voxbench.data.kitti import open_sequence, sequence_id

    cfg = resolve_settings(settings)
    seq = open_sequence(folder, sequence)  # the layout checked first, with voxbench's messages
    with tempfile.TemporaryDirectory(prefix="voxbench-kiss-") as tmp:
        config = Path(tmp) / "kiss_icp.yaml"
        config.write_text(yaml.safe_dump(kiss_pipeline_config(cfg, out_dir or Path(tmp) / "results")))
        if dataloader == "generic":
            dataset = dataset_factory("generic", seq.root / "sequences" / seq.sequence / "velodyne")
        else:
            dataset = dataset_factory("kitti", Path(folder), sequence=int(sequence_id(sequence)))
            # KISS-ICP 1.3's KITTI loader gives its times as (K, 1), which its own TUM writer cannot format
            stamps = dataset.get_frames_timestamps
            dataset.get_frames_timestamps = lambda: np.ravel(stamps())
        pipeline = OdometryPipeline(dataset, config=config, n_scans=n_scans)
        pipeline.run()
        return np.array(pipeline.poses, dtype=np.float64)


def kiss_pipeline_rows(
    folder, sequence="00", settings=None, *, stride: int = 1, dataloader: str = "generic", n_scans: int = -1
) -> list[dict]:
    """Table II rows of KISS-ICP's own pipeline (:func:`kiss_pipeline`) on a KITTI-layout sequence with poses.

    One row per pair (scan ``k``, scan ``k + stride``): the error of KISS-ICP's relative pose
    ``T_k^-1 T_{k+stride}`` against the ground truth of ``poses/NN.txt`` (velodyne poses,
    :func:`voxbench.kitti.open_sequence`), :func:`voxbench.scan.covariance.pair_errors` in the keyframe's
    axes, with the columns of :data:`voxbench.scan.names.COLUMNS` that apply: ``method`` is
    :data:`KISS_PIPELINE_ROW`, ``kind`` ``odometry``, ``frame`` the pair's keyframe scan plus the
    export's first unit (``voxbench.json``; 0 for another folder), ``ms`` the pipeline's wall time per scan;
    n_scans: the first scans only (:func:`kiss_pipeline`).
    A different number from a single-pair registration: KISS-ICP starts from its own constant-velocity
    prediction (the identity for the first scan pair), not from the pair's ``T_init``.
    """
    import json

    from voxbench.data.kitti import VOXBENCH_JSON, open_sequence
    from voxbench.scan.covariance import pair_errors

    seq = open_sequence(folder, sequence)
    truth = seq.need_poses()
    start = time.perf_counter()
    est = kiss_pipeline(folder, sequence, settings, dataloader=dataloader, n_scans=n_scans)
    ms = 1e3 * (time.perf_counter() - start) / len(est)
    meta_path = Path(folder) / VOXBENCH_JSON
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    first = meta.get("sequences", {}).get(seq.sequence, {}).get("first_unit", 0)
    rows = []
    for k in range(len(est) - stride):
        e = pair_errors(np.linalg.inv(est[k]) @ est[k + stride], np.linalg.inv(truth[k]) @ truth[k + stride])
        rows.append(
            {
                "dataset": meta.get("dataset_id", str(folder)).split("/")[-1],
                "compensation": meta.get("compensation", ""),
                "split": meta.get("split", ""),
                "frame": first + k,
                "sequence": int(seq.sequence),
                "method": KISS_PIPELINE_ROW,
                "kind": "odometry",
                "forward_m": e.forward_m,
                "lateral_m": e.lateral_m,
                "vertical_m": e.vertical_m,
                "translation_m": e.translation_m,
                "rotation_rad": e.rotation_rad,
                "ms": ms,
                "iterations": np.nan,
                "converged": np.nan,
                "failure": False,
                "failure_reason": "",
                "regeneration_checked": bool(meta.get("regeneration_checked", False)),
            }
        )
    return rows
