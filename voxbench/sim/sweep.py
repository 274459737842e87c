"""The stages of one simulated sweep, in the order :func:`voxbench.sim.lidar.simulate_scan` runs them on its
:class:`SweepPlan` (everything fixed before the first ray): cast a chunk of columns through Embree, select a
block's beams that return (single rays by the compiled kernels of :mod:`voxbench.sim.returns`, sub-rays merged
into echoes by the numpy code), and fill the block's rows of the scan: measured range, points (distorted and
deskewed) and labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from voxbench import exact
from voxbench.pose import matmul_small
from voxbench.sim import returns
from voxbench.sim.draws import _beam_normal, _beam_uniforms, _standard_normal
from voxbench.sim.raycast import ColumnTrace, SceneRaycaster
from voxbench.sim.sensors import LidarModel

_MAX_NOISE_INCIDENCE = math.radians(85.0)  # tan(incidence) in the noise model is capped here
_EMPTY_I32 = np.zeros(0, np.int32)  # the kernels' "none": no actor hit, no draws
_EMPTY_F32 = np.zeros(0, np.float32)


@dataclass(frozen=True)
class SweepPlan:
    """What every stage of one sweep reads: the sensor's tables, the columns' times and poses, the fired
    lasers, the noise, bias and dropout model, the blocks and chunks of columns, the draws' key or seeds,
    the ``no_return`` image the selection writes, and (``compiled``) the kernels' fixed arguments."""

    sensor: LidarModel
    caster: SceneRaycaster
    tables: dict
    times: np.ndarray  # (C,) firing time of each column, s
    poses: np.ndarray  # (C, 4, 4) T_world_sensor of each column (zero for columns not fired)
    rot0_32: np.ndarray  # (3, 3) float32 R0 of the pose at t0
    offset0: np.ndarray  # (C, 3) float32 b_c: p_t0 = R0^T R_c p + b_c
    n_lasers: int
    n_fired: int  # lasers fired per column
    k: int  # sub-rays per beam
    laser_idx: np.ndarray
    laser_rays: np.ndarray | None
    per_beam: bool
    beam_key: int | None  # per-beam draws: the sweep's key
    seeds: np.ndarray | None  # per-return draws: each block's seed
    bias: np.ndarray
    has_bias: bool
    noisy: bool
    sig0: float
    sig_r: float
    sig_inc: float
    drop0: float
    drop_r: float
    drop_inc: float
    dropout: bool
    bounds: list  # [(c0, c1)] the blocks of columns
    chunks: list  # [(a, b)] the chunks each block is cast in
    no_return: np.ndarray  # (C, L) bool, written by the selection
    only_actors: bool
    compiled: bool
    pose0: np.ndarray  # (4, 4) T_world_sensor at t0: the scan's frame
    kernel_args: tuple | None = None  # compiled: (key, rule, beam_tables, labels, noise)


def cast_chunk(p: SweepPlan, chunk: tuple[int, int]):
    """Cast the rays of columns c0..c1 (the Embree work, kept apart so that the BVH stays in cache)."""
    c0, c1 = chunk
    return p.caster.trace_columns(
        p.tables["rays"][c0:c1] if p.laser_rays is None else p.tables["rays"][c0:c1, p.laser_rays],
        p.poses[c0:c1],
        p.times[c0:c1],
        p.tables["col_az"][c0:c1],
        p.tables["halfwidth"],
        p.sensor.max_range_m,
    )


def _dropout_keep(p: SweepPlan, brng, c0, local, r_true, cos):
    """(n,) bool: the beams that survive dropout (probability grows with range and incidence).
    Their uniforms: the block generator's next n (per-return draws) or each beam's own (per-beam:
    ``local``, the block's beams from column c0; None for every beam of the block)."""
    q = r_true * np.float32(p.drop_r)
    q += np.float32(p.drop0 + p.drop_inc)
    q -= np.float32(p.drop_inc) * cos
    if not p.per_beam:
        return brng.random(len(q), dtype=np.float32) >= q
    local = np.arange(len(q)) if local is None else local
    return _beam_uniforms(p.beam_key, _global_beam(p, local, c0), 0) >= q


def _global_beam(p: SweepPlan, local: np.ndarray, c0: int) -> np.ndarray:
    """Global beam indices (column-major, c * L + l) of a block's beams numbered from column c0."""
    if p.laser_rays is None:
        return local + c0 * p.n_lasers
    return (local // p.n_fired + c0) * p.n_lasers + p.laser_idx.take(local % p.n_fired)


def _select_compiled(p: SweepPlan, b: int, traces: list) -> dict:
    """:func:`select_block` by the kernel ``returns.select_chunk``, chunk by chunk, for single-ray beams."""
    key, rule = p.kernel_args[0], p.kernel_args[1]
    c0, c1 = p.bounds[b]
    parts = [(a, t) for (a, _), t in zip(p.chunks, traces) if c0 <= a < c1]
    n = (c1 - c0) * p.n_fired
    brng = None if p.per_beam else np.random.Generator(np.random.PCG64(int(p.seeds[b])))
    u_drop = brng.random(n, dtype=np.float32) if p.dropout and not p.per_beam else _EMPTY_F32
    kept = (
        np.empty(n, np.int64),
        np.empty(n, np.float32),
        np.empty(n, np.float32),
        np.empty(n, np.int32),
        np.empty(n, np.int32),
        np.empty((n, 3), np.float32),
        np.empty(n, np.int64),
    )
    m = n_valid = ray0 = 0
    for a, tr in parts:
        n_tr = len(tr.distance)
        trace = (
            tr.distance,
            tr.triangle,
            _EMPTY_I32 if tr.actor is None else tr.actor,
            _EMPTY_F32 if tr.actor is None else tr.actor_cos_incidence(),
            tr.directions,
        )
        m, n_valid = returns.select_chunk(
            trace,
            p.caster.static.face_normals,
            (a, p.n_fired, p.n_lasers, p.laser_idx),
            rule,
            (p.per_beam, key, u_drop[ray0 : ray0 + n_tr]),
            p.no_return.reshape(-1),
            p.only_actors,
            kept,
            m,
            n_valid,
        )
        ray0 += n_tr
    # per-return noise: the block generator's next draws, as _standard_normal(brng, n_valid) takes them
    u_noise = brng.random(2 * ((n_valid + 1) // 2), dtype=np.float32) if p.noisy and not p.per_beam else _EMPTY_F32
    kept = tuple(x[:m] for x in kept)
    return {"beam": kept[0], "returns": kept, "u_noise": u_noise}


def select_block(p: SweepPlan, b: int, traces: list) -> dict:
    """Keep block b's beams that return (``traces``: the chunks' ColumnTraces): true range, incidence, triangle, actor."""
    if p.compiled:
        return _select_compiled(p, b, traces)
    k, sensor, n_fired = p.k, p.sensor, p.n_fired
    c0, c1 = p.bounds[b]
    tr = ColumnTrace.concatenate([t for (a, _), t in zip(p.chunks, traces) if c0 <= a < c1])
    brng = None if p.per_beam else np.random.Generator(np.random.PCG64(int(p.seeds[b])))
    # only_actors without dropout: the static surfaces' incidence is never used
    cos_ray = tr.actor_cos_incidence() if p.only_actors and not p.dropout else tr.cos_incidence()
    if k == 1:
        valid = tr.triangle >= 0
        if sensor.min_range_m > 0:
            valid &= tr.distance >= np.float32(sensor.min_range_m)
        if p.dropout:
            valid &= _dropout_keep(p, brng, c0, None, tr.distance, cos_ray)
        if p.laser_rays is None:
            np.logical_not(valid, out=p.no_return[c0:c1].reshape(-1))
        else:
            p.no_return[c0:c1, p.laser_idx] = ~valid.reshape(c1 - c0, n_fired)
        beam = ray = np.flatnonzero(valid)
        r_true = tr.distance.take(beam, mode="clip")
    else:
        beam, ray, r_true = _combine_subrays(tr, (c1 - c0) * n_fired, k, sensor)
        if p.dropout:
            keep = np.flatnonzero(_dropout_keep(p, brng, c0, beam, r_true, cos_ray.take(ray, mode="clip")))
            beam, ray, r_true = beam.take(keep), ray.take(keep), r_true.take(keep)
        p.no_return.reshape(-1)[_global_beam(p, beam, c0)] = False
    n_valid, noise_at = len(beam), None
    if p.only_actors:  # the returns on actors, and where each one's noise is among the block's draws
        noise_at = np.zeros(0, np.int64) if tr.actor is None else np.flatnonzero(tr.actor.take(ray, mode="clip") >= 0)
        beam, ray, r_true = beam.take(noise_at), ray.take(noise_at), r_true.take(noise_at)
    beam = _global_beam(p, beam, c0)  # column-major c * L + l (a new array: `ray` still indexes the block)
    return {
        "beam": beam,
        "r_true": r_true,
        "tri": tr.triangle.take(ray, mode="clip"),
        "cos": cos_ray.take(ray, mode="clip"),
        "actor": None if tr.actor is None else tr.actor.take(ray, mode="clip"),
        "dirs": tr.directions.take(ray, axis=0, mode="clip") if k == 1 else None,
        "rng": brng,
        "n_valid": n_valid,
        "noise_at": noise_at,
    }


def fill_block(p: SweepPlan, blk: dict, o: dict) -> None:
    """Write a block's returns ``blk`` into its rows ``o`` of the scan arrays (in the Scan's field order):
    measured range, points, labels."""
    if p.compiled:
        _key, _rule, beam_tables, labels, noise = p.kernel_args
        returns.fill_block(
            blk["returns"],
            beam_tables,
            (p.rot0_32, p.offset0),
            labels,
            noise + (blk["u_noise"],),
            (p.has_bias, p.bias),
            tuple(o.values()),
        )
        return
    beam, r_true = blk["beam"], blk["r_true"]
    # takes use mode="clip": in the default mode numpy buffers take(out=...); every index
    # here is in range by construction (tests cut scans in many blocks to pin that)
    ring = p.tables["ring"].take(beam, out=o["ring"], mode="clip")
    col = p.tables["column"].take(beam, out=o["column"], mode="clip")
    p.tables["azimuth"].take(beam, out=o["azimuth_rad"], mode="clip")
    p.times.take(col, out=o["time_s"], mode="clip")
    np.copyto(o["range_true_m"], r_true)
    incidence = exact.arccos(blk["cos"], out=o["incidence_rad"])
    _measured_range(p, blk, o["range_m"], incidence, ring)
    _points(p, blk, o, col)
    _labels_into(p, blk, o)


def _measured_range(p: SweepPlan, blk: dict, r_meas: np.ndarray, incidence: np.ndarray, ring: np.ndarray) -> None:
    """The reported range into ``r_meas``: true range + noise growing with range and incidence + laser bias."""
    beam, r_true = blk["beam"], blk["r_true"]
    if p.noisy:
        sigma = r_true * np.float32(p.sig_r)
        sigma += np.float32(p.sig0)
        if p.sig_inc > 0:
            tan = np.minimum(incidence, np.float32(_MAX_NOISE_INCIDENCE))
            exact.tan(tan, out=tan)
            tan *= np.float32(p.sig_inc)
            sigma += tan
        z = (
            _beam_normal(p.beam_key, beam)
            if p.per_beam
            else _standard_normal(blk["rng"], blk["n_valid"], blk["noise_at"])
        )
        np.multiply(sigma, z, out=r_meas)
        r_meas += r_true
    else:
        np.copyto(r_meas, r_true)
    if p.has_bias:
        r_meas += p.bias.take(ring, mode="clip")
    if p.noisy or p.has_bias:
        np.maximum(r_meas, np.float32(0.0), out=r_meas)


def _points(p: SweepPlan, blk: dict, o: dict, col: np.ndarray) -> None:
    """Points along the beam axis: sensor frame at firing time (distorted) and at t0 (deskewed)."""
    beam, r_meas = blk["beam"], o["range_m"]
    pts, des = o["points"], o["points_deskewed"]
    for i in range(3):
        np.multiply(p.tables["axis_soa"][i].take(beam, mode="clip"), r_meas, out=pts[:, i])
    if p.k == 1:
        matmul_small(blk["dirs"], p.rot0_32, out=des)
        des *= r_meas[:, None]
    else:
        np.copyto(des, matmul_small(pts[:, None, :], _rotations_to_t0(p.poses, p.rot0_32, col)).reshape(-1, 3))
    des += p.offset0.take(col, axis=0, mode="clip")


def _labels_into(p: SweepPlan, blk: dict, o: dict) -> None:
    """The hit triangle, instance, semantic class and actor of each return."""
    tri, actor = blk["tri"], blk["actor"]
    tri_inst, tri_sem = p.caster.triangle_instance, p.caster.triangle_semantic
    np.copyto(o["triangle"], tri)
    if actor is None:
        tri_inst.take(tri, out=o["instance"], mode="clip")
        tri_sem.take(tri, out=o["semantic"], mode="clip")
        o["actor"].fill(-1)
    else:
        instance, semantic = _labels(tri, actor, tri_inst, tri_sem, p.caster.actors)
        o["instance"][:], o["semantic"][:], o["actor"][:] = instance, semantic, actor


def _combine_subrays(tr, n_beams: int, k: int, sensor: LidarModel):
    """Merge each beam's k sub-ray hits into one echo (see sensors.py for the rule).

    Returns beam (B,) int64 beams with a return, ray (B,) int64 the representative sub-ray
    (first of the echo's sub-rays, the axis when it is among them), r_true (B,) float32 the
    echo's range (mean of its sub-ray ranges: a mixed point when they hit different surfaces).
    """
    ok = (tr.triangle >= 0) & (tr.distance >= sensor.min_range_m)
    d = np.where(ok, tr.distance, np.float32(np.inf)).reshape(n_beams, k)
    w = np.float32(sensor.mixed_return_window_m)
    finite = np.isfinite(d)
    if sensor.return_mode == "first":
        ref = d.min(axis=1)
    elif sensor.return_mode == "last":
        ref = np.where(finite, d, -np.inf).max(axis=1)
    else:  # strongest: the echo with most sub-rays, the nearer one on a tie
        with np.errstate(invalid="ignore"):
            support = (np.abs(d[:, :, None] - d[:, None, :]) <= w).sum(axis=2)
        score = np.where(finite, support - d / (2.0 * sensor.max_range_m + 1.0), -np.inf)
        ref = np.take_along_axis(d, score.argmax(axis=1)[:, None], axis=1)[:, 0]
    with np.errstate(invalid="ignore"):
        group = np.abs(d - ref[:, None]) <= w
    count = group.sum(axis=1)
    beam = np.flatnonzero(count > 0)
    total = np.where(group, d, 0.0).sum(axis=1, dtype=np.float64)
    r_true = (total[beam] / count[beam]).astype(np.float32)
    ray = beam * k + group[beam].argmax(axis=1)
    return beam, ray, r_true


def _rotations_to_t0(poses: np.ndarray, rot0_32: np.ndarray, col: np.ndarray) -> np.ndarray:
    """(P, 3, 3) float32 M with ``v_t0 = v_c @ M`` for row vectors in column ``col``'s frame: ``R_c^T R0``."""
    rot = matmul_small(np.transpose(poses[:, :3, :3], (0, 2, 1)).astype(np.float32), rot0_32)
    return rot.take(col, axis=0)


def _labels(tri, actor, tri_inst, tri_sem, actors):
    """Instance (int32) and semantic (int16) labels of returns from the static mesh or actors."""
    instance = tri_inst.take(tri, mode="clip")
    semantic = tri_sem.take(tri, mode="clip")
    for ai, a in enumerate(actors):
        on = actor == ai
        instance[on] = a.instance_id
        semantic[on] = a.semantic_id
    return instance, semantic
