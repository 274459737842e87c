"""Simulation of one spinning-LIDAR sweep through a scene, with motion distortion, noise and dropout.

:func:`simulate_scan` fires every column of a :class:`~voxbench.sim.sensors.LidarModel` at
its own time along a trajectory, with moving actors where they are at that time, and
returns a :class:`Scan`: the points as the sensor reports them (sweep-distorted) and the
same returns deskewed into the sensor frame at the sweep's start.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from scipy.spatial.transform import Rotation

from voxbench import exact
from voxbench.scenes.base import Scene, Trajectory
from voxbench.pose import matmul_small, skew
from voxbench.sim.raycast import SceneRaycaster, parallel_map, resolve_threads
from voxbench.sim.sensors import LidarModel
from voxbench.sim.sweep import _MAX_NOISE_INCIDENCE, SweepPlan, cast_chunk, fill_block, select_block


@dataclass
class Scan:
    """One LIDAR sweep: P returns out of the sensor's L x C beams.

    points: (P, 3) float32, metres, each return as the sensor reports it: range times the
        beam direction in the sensor frame at that return's firing time, collected with no
        motion compensation into the scan frame (nominally the sensor frame at ``t0``), so
        the sweep is distorted by the sensor's motion.
    points_deskewed: (P, 3) float32, metres, the same measurements with perfect motion
        compensation: the returns' true geometry expressed in the sensor frame at ``t0``
        (range noise and bias are kept; ``range_true_m`` gives the noise-free range).
    range_m: (P,) float32, reported range, metres (true range + laser bias + noise).
    range_true_m: (P,) float32, distance to the surface along the beam, metres.
    ring: (P,) int16, laser index (row of the range image, index into ``sensor.elevations_rad``).
    column: (P,) int32, firing column (column of the range image).
    azimuth_rad: (P,) float32, beam azimuth in the sensor frame, radians in (-pi, pi].
    time_s: (P,) float64, firing time, seconds.
    triangle: (P,) int32, hit triangle: in ``scene.mesh``, or in the actor's mesh where ``actor >= 0``.
    instance: (P,) int32, instance id of what was hit.
    semantic: (P,) int16, semantic class id (index into ``SEMANTIC_CLASSES``).
    actor: (P,) int32, index into ``scene.actors``; -1 for static geometry.
    incidence_rad: (P,) float32, angle between the beam and the surface normal, radians in [0, pi/2].
    no_return: (L, C) bool, True where a beam gave no return (miss, out of range, dropout).
    pose: (4, 4) float64, ``T_world_sensor`` at ``t0``.
    t0: start of the sweep, seconds; it lasts ``sensor.sweep_time_s``.
    sensor: the LidarModel that made the scan.
    """

    points: np.ndarray
    points_deskewed: np.ndarray
    range_m: np.ndarray
    range_true_m: np.ndarray
    ring: np.ndarray
    column: np.ndarray
    azimuth_rad: np.ndarray
    time_s: np.ndarray
    triangle: np.ndarray
    instance: np.ndarray
    semantic: np.ndarray
    actor: np.ndarray
    incidence_rad: np.ndarray
    no_return: np.ndarray
    pose: np.ndarray
    t0: float
    sensor: LidarModel

    def __len__(self) -> int:
        return len(self.range_m)


_FIELDS = (
    "points",
    "points_deskewed",
    "range_m",
    "range_true_m",
    "ring",
    "column",
    "azimuth_rad",
    "time_s",
    "triangle",
    "instance",
    "semantic",
    "actor",
    "incidence_rad",
)
_DTYPES = {
    "points": np.float32,
    "points_deskewed": np.float32,
    "range_m": np.float32,
    "range_true_m": np.float32,
    "ring": np.int16,
    "column": np.int32,
    "azimuth_rad": np.float32,
    "time_s": np.float64,
    "triangle": np.int32,
    "instance": np.int32,
    "semantic": np.int16,
    "actor": np.int32,
    "incidence_rad": np.float32,
}
# Beams per block of columns: a block is the unit of post-processing work of a thread and of
# random draws (each block has its own generator), so a scan does not depend on the number of
# threads. Large blocks keep numpy's calls long, so that threads do not queue on the GIL.
BLOCK_BEAMS = 65536
# With several threads each block is cast in this many chunks, to balance the Embree work.
CAST_SPLIT = 4
# Single-ray beams are selected and filled by the compiled kernels of voxbench.sim.returns (the same
# bits as the numpy code kept here for sub-rays; tests switch this off to compare the two).
COMPILED_RETURNS = True


def simulate_scan(
    scene: Scene,
    sensor: LidarModel,
    trajectory: Trajectory,
    t0: float,
    rng: np.random.Generator,
    *,
    threads: int | None = None,
    columns: tuple[int, int] | None = None,
    lasers=None,
    only_actors: bool = False,
) -> Scan:
    """Simulate one sweep of ``sensor`` moving along ``trajectory`` through ``scene``, starting at ``t0``.

    scene: static mesh and actors (its ray caster is built once and cached on it).
    sensor: the LIDAR model (beam table, timing, noise, bias, dropout, sub-rays).
    trajectory: ``T_world_sensor`` over time; column c fires at
        ``t0 + c / (columns_per_turn * rotation_hz)`` from the pose there (at ``t0`` for a
        ``global_shutter`` sensor).
    t0: sweep start time, seconds (finite: NaN or inf raise ``ValueError``). rng: the only source of
        randomness (noise, dropout).
    threads: worker threads (None = os.cpu_count()); the result does not depend on it.
    columns: ``(start, stop)``, fire only columns ``start <= c < stop`` (the others give no
        return); for a scan of an isolated object, only the columns that can see it
        (:func:`columns_facing`). Default: the whole sweep.
    lasers: the lasers to fire, indices into ``sensor.elevations_rad`` (e.g. :func:`lasers_facing`);
        the others give no return. Needs ``sensor.noise_draws == "per-beam"``, under which a scan
        of a window of columns and lasers returns exactly the full scan's returns there.
        Default: every laser.
    only_actors: keep only the returns on moving actors (the Scan's P returns are those;
        ``no_return`` still covers every beam). Each kept return is bit for bit the same return
        of the full scan (the random draws are those of every beam), at a fraction of the work
        when the static scene takes most returns (an object on the ground).
    Returns a :class:`Scan`.
    """
    _check_arguments(sensor, rng, t0)
    n_threads = resolve_threads(threads)
    plan = _plan_sweep(scene, sensor, trajectory, t0, rng, n_threads, columns, lasers, only_actors)
    traces = parallel_map(functools.partial(cast_chunk, plan), plan.chunks, n_threads)
    blocks = parallel_map(functools.partial(select_block, plan, traces=traces), range(len(plan.bounds)), n_threads)
    del traces
    counts = [len(blk["beam"]) for blk in blocks]
    ends = np.cumsum(counts)
    total = int(ends[-1]) if len(ends) else 0
    out = {f: np.empty((total, 3) if f.startswith("points") else total, dtype=_DTYPES[f]) for f in _FIELDS}

    def fill(b: int) -> None:
        """Write block b's returns into its rows of the scan arrays."""
        s = slice(int(ends[b]) - counts[b], int(ends[b]))
        fill_block(plan, blocks[b], {f: a[s] for f, a in out.items()})

    parallel_map(fill, range(len(blocks)), n_threads)
    # (L, C) as a view of the (C, L) image the beams were written in (a copy costs more than a small scan)
    return Scan(**out, no_return=plan.no_return.T, pose=plan.pose0, t0=float(t0), sensor=sensor)


def _check_arguments(sensor, rng, t0) -> None:
    """TypeError or ValueError naming the argument unless the sensor, the generator and ``t0`` are usable."""
    if not isinstance(sensor, LidarModel):
        raise TypeError(f"simulate_scan: sensor must be a LidarModel, got {type(sensor).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"simulate_scan: rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if (
        isinstance(t0, (bool, np.bool_))
        or not isinstance(t0, (int, float, np.integer, np.floating))
        or not np.isfinite(t0)
    ):
        raise ValueError(f"simulate_scan: t0 must be a finite sweep start time in seconds, got {t0!r}")


def _sweep_poses(trajectory: Trajectory, times: np.ndarray, columns, ranges: list) -> tuple:
    """The fired columns' poses (C, 4, 4) T_world_sensor (zero for the others), the pose at t0 (the scan's frame),
    R0 in float32 and each column's offset b_c (C, 3) float32 (``p_t0 = R0^T R_c p + b_c``)."""
    n_cols = len(times)
    if columns is None:
        poses = column_poses(trajectory, times)  # (C, 4, 4) T_world_sensor of each column
        pose0 = poses[0].copy()
    else:  # only the fired columns' poses, and the pose at t0 (the scan's frame)
        poses = np.zeros((n_cols, 4, 4))
        for lo, hi in ranges:
            poses[lo:hi] = column_poses(trajectory, times[lo:hi])
        pose0 = column_poses(trajectory, times[:1])[0]
    # column frame -> t0 frame: p_t0 = R0^T R_c p + b_c (row vectors: v_w @ R0 for world directions)
    rot0_32 = pose0[:3, :3].astype(np.float32)
    offset0 = np.zeros((n_cols, 3), np.float32)  # (C, 3) b_c (zero for columns not fired)
    for lo, hi in ranges:
        offset0[lo:hi] = matmul_small(poses[lo:hi, :3, 3] - pose0[:3, 3], pose0[:3, :3])
    return poses, pose0, rot0_32, offset0


def _blocks(ranges: list, n_fired: int, k: int, n_threads: int) -> tuple[list, list]:
    """Blocks of columns: the unit of post-processing and, with per-return draws, of random draws
    (fixed, so that a scan does not depend on the threads); each is cast in `split` chunks so
    threads share Embree evenly. Returns the blocks' and the chunks' (start, stop) columns."""
    block_cols = max(1, BLOCK_BEAMS // (n_fired * k))
    bounds = [(c0, min(c0 + block_cols, hi)) for lo, hi in ranges for c0 in range(lo, hi, block_cols)]
    split = 1 if n_threads == 1 else CAST_SPLIT
    chunks = [
        (c0 + i * block_cols // split, min(c0 + (i + 1) * block_cols // split, c1))
        for c0, c1 in bounds
        for i in range(split)
    ]
    chunks = [(a, b) for a, b in chunks if a < b]
    return bounds, chunks


def _plan_sweep(scene, sensor, trajectory, t0, rng, n_threads, columns, lasers, only_actors) -> SweepPlan:
    """Everything fixed before the first ray: the tables, the fired columns and lasers, their times and poses,
    the noise, bias and dropout model, the blocks, the draws' key (per-beam) or the blocks' seeds (per-return)."""
    caster = SceneRaycaster.for_scene(scene)
    n_lasers, n_cols, k = sensor.n_lasers, sensor.columns_per_turn, sensor.subrays
    per_beam = sensor.noise_draws == "per-beam"
    tables = _beam_tables(sensor)
    ranges = _column_ranges(columns, n_cols)  # the fired columns: ascending (start, stop) ranges
    laser_idx, laser_rays = _laser_window(sensor, lasers)
    n_fired = len(laser_idx)  # lasers fired per column
    times = sensor.column_times_s(float(t0))
    poses, pose0, rot0_32, offset0 = _sweep_poses(trajectory, times, columns, ranges)
    bias = sensor.range_bias_m.astype(np.float32)
    noisy = sensor.range_noise_m > 0 or sensor.range_noise_per_m > 0 or sensor.range_noise_incidence_m > 0
    sig0, sig_r, sig_inc = sensor.range_noise_m, sensor.range_noise_per_m, sensor.range_noise_incidence_m
    drop0, drop_r, drop_inc = (
        sensor.dropout_prob,
        sensor.dropout_range_coef / sensor.max_range_m,
        sensor.dropout_incidence_coef,
    )
    bounds, chunks = _blocks(ranges, n_fired, k, n_threads)
    if per_beam:  # one key for the sweep; every draw is a function of (key, beam, stream)
        beam_key, seeds = int(rng.integers(0, np.iinfo(np.int64).max)), None
    else:
        beam_key, seeds = None, rng.integers(0, np.iinfo(np.int64).max, size=len(bounds))
    dropout = drop0 > 0 or drop_r > 0 or drop_inc > 0
    compiled = COMPILED_RETURNS and k == 1
    plan = SweepPlan(
        sensor=sensor,
        caster=caster,
        tables=tables,
        times=times,
        poses=poses,
        rot0_32=rot0_32,
        offset0=offset0,
        n_lasers=n_lasers,
        n_fired=n_fired,
        k=k,
        laser_idx=laser_idx,
        laser_rays=laser_rays,
        per_beam=per_beam,
        beam_key=beam_key,
        seeds=seeds,
        bias=bias,
        has_bias=bool(np.any(bias != 0)),
        noisy=noisy,
        sig0=sig0,
        sig_r=sig_r,
        sig_inc=sig_inc,
        drop0=drop0,
        drop_r=drop_r,
        drop_inc=drop_inc,
        dropout=dropout,
        bounds=bounds,
        chunks=chunks,
        no_return=np.ones((n_cols, n_lasers), dtype=bool),
        only_actors=only_actors,
        compiled=compiled,
        pose0=pose0,
    )
    if compiled:
        plan = dataclasses.replace(plan, kernel_args=_kernel_arguments(plan))
    return plan


def _kernel_arguments(p: SweepPlan) -> tuple:
    """The compiled kernels' arguments that are the same for every block: (key, rule, beam tables, labels, noise)."""
    sensor, caster = p.sensor, p.caster
    key = np.uint64(p.beam_key if p.per_beam else 0)
    rule = (
        sensor.min_range_m > 0,
        np.float32(sensor.min_range_m),
        p.dropout,
        np.float32(p.drop_r),
        np.float32(p.drop0 + p.drop_inc),
        np.float32(p.drop_inc),
    )
    beam_tables = (p.tables["ring"], p.tables["column"], p.tables["azimuth"], p.times, p.tables["axis_soa"])
    labels = (
        caster.triangle_instance,
        caster.triangle_semantic,
        np.array([a.instance_id for a in caster.actors], np.int32),
        np.array([a.semantic_id for a in caster.actors], np.int16),
    )
    noise = (
        p.noisy,
        np.float32(p.sig_r),
        np.float32(p.sig0),
        np.float32(p.sig_inc),
        p.sig_inc > 0,
        np.float32(_MAX_NOISE_INCIDENCE),
        p.per_beam,
        key,
    )
    return key, rule, beam_tables, labels, noise


def columns_facing(sensor: LidarModel, azimuth_rad: float, half_width_rad: float) -> tuple[int, int] | None:
    """The firing columns whose beams pass within ``half_width_rad`` of ``azimuth_rad`` (sensor
    frame), for :func:`simulate_scan`'s ``columns``: ``(start, stop)``, with ``stop < start`` when
    the window crosses the sweep's seam (columns ``start..C-1`` and ``0..stop-1``); None when it
    covers every column."""
    tables = _beam_tables(sensor)
    col_az = tables["col_az"]
    n = len(col_az)
    margin = half_width_rad + tables["max_offset"] + 2 * np.pi / sensor.columns_per_turn
    near = np.abs(np.mod(col_az - (azimuth_rad - np.pi), 2 * np.pi) - np.pi) <= margin  # wrapped difference
    if near.all():
        return None
    # one circular run of columns (the margin holds at least one): from the near column after a far
    # one to the far column after a near one (column 0 follows column n - 1)
    start = 0 if near[0] and not near[-1] else int(np.flatnonzero(near[1:] & ~near[:-1])[0]) + 1
    stop = 0 if near[-1] and not near[0] else int(np.flatnonzero(near[:-1] & ~near[1:])[0]) + 1
    return start, stop if stop != 0 else n


def lasers_facing(sensor: LidarModel, elevation_lo_rad: float, elevation_hi_rad: float) -> np.ndarray:
    """The lasers whose beams can pass between two elevations (sensor frame), for
    :func:`simulate_scan`'s ``lasers``: (n,) int64 indices into ``sensor.elevations_rad``.

    A margin of half the beam divergence is added (sub-rays spread that far off the axis).
    """
    margin = 0.5 * sensor.beam_divergence_rad + 1e-9
    elev = sensor.elevations_rad
    return np.flatnonzero((elev >= elevation_lo_rad - margin) & (elev <= elevation_hi_rad + margin))


def beams_facing_box(sensor: LidarModel, lo, hi) -> tuple[tuple[int, int] | None, np.ndarray | None]:
    """The window of beams that can pass through an axis-aligned box of the sensor frame:
    ``(columns, lasers)`` for :func:`simulate_scan` (``columns`` None: every column; ``lasers``
    None: every laser, when the box holds the sensor's vertical axis).

    lo, hi: (3,) the box's corners, sensor frame, m (for a body that moves during the sweep, a
    box enclosing it over the sweep). A ray through the box passes through its footprint (the
    azimuths of the footprint's corners bound the columns) and its elevation lies between the
    box's lowest and highest elevation from the sensor.
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if lo[0] <= 0 <= hi[0] and lo[1] <= 0 <= hi[1]:  # the footprint holds the sensor: any azimuth, elevation
        return None, None
    # horizontal distances of the footprint from the sensor: nearest and farthest points
    near = math.hypot(max(lo[0], 0.0, -hi[0]), max(lo[1], 0.0, -hi[1]))
    far = math.hypot(max(abs(lo[0]), abs(hi[0])), max(abs(lo[1]), abs(hi[1])))
    top = math.atan2(hi[2], near if hi[2] > 0 else far)
    bottom = math.atan2(lo[2], near if lo[2] < 0 else far)
    lasers = lasers_facing(sensor, bottom, top)
    corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
    centre = math.atan2((lo[1] + hi[1]) / 2, (lo[0] + hi[0]) / 2)
    turn = exact.arctan2(corners[:, 1], corners[:, 0]) - centre
    offsets = exact.arctan2(exact.sin(turn), exact.cos(turn))  # wrapped to [-pi, pi]
    # the footprint does not hold the sensor, so its corners span less than pi about the centre's azimuth
    mid = centre + (offsets.max() + offsets.min()) / 2
    columns = columns_facing(sensor, mid, (offsets.max() - offsets.min()) / 2)
    return columns, lasers


def _column_ranges(columns, n_cols: int) -> list[tuple[int, int]]:
    """``columns`` of :func:`simulate_scan` checked -> the fired columns as ascending (start, stop) ranges."""
    if columns is None:
        return [(0, n_cols)]
    start, stop = (int(c) for c in columns)
    if not (0 <= start < n_cols and 0 <= stop <= n_cols and start != stop):
        raise ValueError(
            f"simulate_scan: columns must be (start, stop) with 0 <= start < {n_cols}, 0 <= stop <= {n_cols} and "
            f"start != stop (stop < start: across the seam), got {columns}"
        )
    if start < stop:
        return [(start, stop)]
    return [r for r in ((0, stop), (start, n_cols)) if r[0] < r[1]]


def _laser_window(sensor: LidarModel, lasers) -> tuple[np.ndarray, np.ndarray | None]:
    """``lasers`` of :func:`simulate_scan` checked -> (sorted laser indices, the (n * k,) sub-ray
    indices of a column to fire, or None when every laser fires)."""
    n_lasers, k = sensor.n_lasers, sensor.subrays
    if lasers is None:
        return np.arange(n_lasers), None
    idx = np.asarray(lasers)
    if idx.ndim != 1 or not (np.issubdtype(idx.dtype, np.integer) or idx.size == 0):
        raise ValueError(f"simulate_scan: lasers must be a 1-d array of laser indices, got {lasers!r}")
    idx = idx.astype(np.int64)
    if np.any(idx[1:] <= idx[:-1]):  # lasers_facing's are sorted and distinct already
        idx = np.unique(idx)
    if len(idx) == 0 or idx[0] < 0 or idx[-1] >= n_lasers:
        raise ValueError(f"simulate_scan: lasers must be a non-empty set of indices in [0, {n_lasers}), got {lasers!r}")
    if sensor.noise_draws != "per-beam":
        raise ValueError(
            "simulate_scan: lasers= needs sensor.noise_draws == 'per-beam' (with per-return draws a beam's noise "
            f"depends on every beam before it), sensor {sensor.name!r} has {sensor.noise_draws!r}"
        )
    if len(idx) == n_lasers:
        return idx, None
    return idx, (idx[:, None] * k + np.arange(k)).reshape(-1)


def column_poses(trajectory: Trajectory, times: np.ndarray) -> np.ndarray:
    """``trajectory.pose_at(times)`` for the many closely spaced firing times of a sweep, faster.

    times: (M,) float64 seconds -> (M, 4, 4) float64 ``T_world_sensor``. For a plain
    :class:`Trajectory` this evaluates the same interpolation as ``pose_at`` (positions by
    ``np.interp``, orientations by slerp ``R_i exp(alpha log(R_i^T R_i+1))`` between the
    samples, the ends held) without scipy's per-call overhead on thousands of rotations;
    it agrees with ``pose_at`` to rounding (tests pin this). Any other trajectory type is
    asked through its own ``pose_at``.
    """
    t = np.atleast_1d(np.asarray(times, dtype=np.float64))
    if type(trajectory) is not Trajectory or len(trajectory.times) < 2 or len(t) == 0:
        return trajectory.pose_at(t)
    tt, samples = trajectory.times, trajectory.poses
    tc = np.clip(t, tt[0], tt[-1])
    ind = np.searchsorted(tt, tc) - 1  # the interval [tt[i], tt[i+1]] holding each time
    ind[tc == tt[0]] = 0
    lo, hi = int(ind.min()), int(ind.max())
    rots = Rotation.from_matrix(samples[lo : hi + 2, :3, :3])  # only the intervals the sweep spans
    start = rots[:-1]
    rotvec = (start.inv() * rots[1:]).as_rotvec()  # (I, 3) rotation over each interval
    # exp(alpha w) = I + sin(alpha theta) K + (1 - cos(alpha theta)) K^2, K the skew matrix of the
    # unit axis w / theta: R = B + sin(.) B K + (1 - cos(.)) B K^2 with B, B K, B K^2 per interval
    theta = np.linalg.norm(rotvec, axis=1)
    axis = rotvec / np.where(theta > 0, theta, 1.0)[:, None]
    k = skew(axis)
    base = start.as_matrix()
    base_k = matmul_small(base, k)
    base_kk = matmul_small(base_k, k)
    j = ind - lo
    angle = theta[j] * (tc - tt[ind]) / (tt[ind + 1] - tt[ind])
    out = np.zeros((len(t), 4, 4))
    out[:, 3, 3] = 1.0
    rot = base_k[j] * exact.sin(angle)[:, None, None]
    rot += base_kk[j] * (1.0 - exact.cos(angle))[:, None, None]
    rot += base[j]
    out[:, :3, :3] = rot
    for k in range(3):
        out[:, k, 3] = np.interp(tc, tt, samples[:, k, 3])
    return out


def _beam_tables(sensor: LidarModel) -> dict:
    """Per-beam lookup tables of a sensor (cached on it), beams column-major (index c * L + l)."""
    cache = sensor._cache
    if "sim_tables" not in cache:
        n_lasers, n_cols = sensor.n_lasers, sensor.columns_per_turn
        halfwidth = (
            float(np.abs(sensor.azimuth_offsets_rad).max())
            + 1e-6
            + 0.5 * sensor.beam_divergence_rad / math.cos(float(np.abs(sensor.elevations_rad).max()))
        )
        cache["sim_tables"] = {
            "rays": sensor.subray_directions(),  # (C, L*k, 3) float32
            "axis_soa": np.ascontiguousarray(sensor.beam_directions().reshape(-1, 3).T),  # (3, C*L) float32
            "azimuth": sensor.beam_azimuths_rad().reshape(-1),  # (C*L,) float32
            "ring": np.tile(np.arange(n_lasers, dtype=np.int16), n_cols),
            "column": np.repeat(np.arange(n_cols, dtype=np.int32), n_lasers),
            "col_az": sensor.column_azimuths_rad(),
            "max_offset": float(np.abs(sensor.azimuth_offsets_rad).max()),
            "halfwidth": halfwidth,
        }
    return cache["sim_tables"]
