"""Compiled per-return work of a LIDAR sweep (numba): the returns' selection and their fields.

:func:`voxbench.sim.lidar.simulate_scan` casts a sweep's rays with Embree, then keeps the beams that
return and computes every field of each return. For single-ray beams these two kernels do it in two
passes over a block of beams instead of some seventy numpy passes:

- :func:`select_chunk`: validity (a hit at ``min_range_m`` or more), the incidence's cosine, dropout,
  the ``no_return`` image and the compaction of the returns kept;
- :func:`fill_block`: ring, column, azimuth and time lookups, the incidence, the range noise and bias,
  both point sets and the labels, written into the scan's arrays at the block's offset.

The results are bit-identical to the numpy code of ``sweep.py`` (tests/sim/test_returns.py compares
them field by field): the same float32 operations in the same order; the elementary functions are
the C library's float64 ones rounded once to float32, as in :mod:`voxbench.exact`; no ``fastmath``
(no reassociation, no FMA contraction). Every float32 constant comes in as a float32 (a Python
float would promote the arithmetic to float64). The per-beam draws are those of ``draws._beam_uniforms``
and ``draws._beam_normal``; per-return draws come in as the block generator's uniforms, drawn by the
caller in the numpy code's order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from voxbench.kernels.keyed import _WEYL, _splitmix
from voxbench.kernels.libm32 import acos_f32, log_f32, tan_f32, trig_f32

__all__ = ["select_chunk", "fill_block"]

_DRAW_STREAMS = np.uint64(4)  # counters per beam: 0 dropout, 1 and 2 the noise's Box-Muller pair (lidar uses it too)
_U24 = np.float32(2.0**-24)
_ONE = np.float32(1.0)
_ZERO = np.float32(0.0)
_MINUS_TWO = np.float32(-2.0)
_TWO_PI = np.float32(2.0 * math.pi)


@njit(cache=True, nogil=True, inline="always")
def _beam_uniform(key, beam, stream):
    """draws._beam_uniforms for one beam: SplitMix64 of the counter ``beam * 4 + stream``, 24 bits."""
    x = np.uint64(beam) * _DRAW_STREAMS + np.uint64(stream + 1)
    x = _splitmix(x * _WEYL + key) >> np.uint64(40)
    return np.float32(x) * _U24


@njit(cache=True, nogil=True)
def _standard_normals(beam, noise_at, per_beam, key, u_noise):
    """Each return's standard normal by Box-Muller (``draws._box_muller_polar``, then ``cos(angle) * radius``) on
    its beam's streams 1 and 2 (per_beam), or draw ``noise_at`` of ``draws._standard_normal`` on the block
    generator's uniforms ``u_noise`` (radii from the first half, angles from the second; sin above half)."""
    m = beam.shape[0]
    half = u_noise.shape[0] // 2
    u_radius = np.empty(m, np.float32)
    theta = np.empty(m, np.float32)
    use_sin = np.zeros(0 if per_beam else m, np.bool_)
    for n in range(m):
        if per_beam:
            u_radius[n] = _beam_uniform(key, beam[n], 1)
            theta[n] = _beam_uniform(key, beam[n], 2)
        else:
            k = noise_at[n]
            first = k < half
            u_radius[n] = u_noise[k] if first else u_noise[k - half]
            theta[n] = u_noise[k + half] if first else u_noise[k]
            use_sin[n] = not first
        u_radius[n] = _ONE - u_radius[n]
        theta[n] *= _TWO_PI
    log_radius, z = np.empty(m, np.float32), np.empty(m, np.float32)
    log_f32(u_radius, log_radius)
    trig_f32(theta, use_sin, z)
    for n in range(m):
        rad = log_radius[n] * _MINUS_TWO
        z[n] *= np.float32(math.sqrt(np.float64(rad)))
    return z


@njit(cache=True, nogil=True, inline="always")
def _static_cos(face_normals, f, directions, i):
    """RayCaster.cos_incidence of ray i on static triangle f: |n . d| capped at 1 (NaN kept)."""
    c = face_normals[f, 0] * directions[i, 0]
    c += face_normals[f, 1] * directions[i, 1]
    c += face_normals[f, 2] * directions[i, 2]
    c = abs(c)
    if c > _ONE:
        c = _ONE
    return c


@njit(cache=True, nogil=True)
def select_chunk(trace, face_normals, beams, rule, draws, no_return, only_actors, out, m, n_valid):
    """Keep the returns of one cast chunk of a block: validity, dropout, ``no_return``, compaction.

    trace: (distance (n,) float32, triangle (n,) int32, actor (n,) int32 or empty when no ray hit an
        actor, actor_cos (n,) float32 (the actors' ``cos_incidence`` where ``actor >= 0``), directions
        (n, 3) float32), the chunk's rays, column-major ``n_cols x n_fired``.
    face_normals: (F, 3) float32 of the static mesh.
    beams: (first column, n_fired, n_lasers, laser_idx (n_fired,) int64 of the lasers fired).
    rule: (check_min_range, min_range float32, dropout, drop_r, drop_c, drop_inc float32): a beam is
        valid when it hit, at ``min_range`` or more when checked, and survives dropout: uniform
        ``>= r * drop_r + drop_c - drop_inc * cos`` (``drop_c = drop0 + drop_inc`` rounded once).
    draws: (per_beam, key uint64, u_drop): the dropout uniform is beam ``c * n_lasers + l``'s stream 0
        (per_beam), else ``u_drop[i]`` (float32, the chunk's share of the block generator's draws).
    no_return: (C * L,) bool, set to ``not valid`` for each beam of the chunk.
    only_actors: keep only the valid returns on actors.
    out: (beam int64, r_true float32, cos float32, tri int32, actor int32, dirs (., 3) float32,
        noise_at int64) with room for the kept returns from index ``m``; noise_at is a return's index
        among the block's valid returns (its per-return noise draw).
    Returns ``(m, n_valid)`` after this chunk: returns kept and valid so far in the block.
    """
    distance, triangle, actor, actor_cos, directions = trace
    col0, n_fired, n_lasers, laser_idx = beams
    check_min_range, min_range, dropout, drop_r, drop_c, drop_inc = rule
    per_beam, key, u_drop = draws
    beam_o, r_o, cos_o, tri_o, actor_o, dirs_o, noise_o = out
    has_actor = actor.shape[0] > 0
    n_cols = distance.shape[0] // n_fired
    for c in range(n_cols):
        for j in range(n_fired):
            i = c * n_fired + j
            g = (col0 + c) * n_lasers + laser_idx[j]
            f = triangle[i]
            r = distance[i]
            valid = f >= 0
            if valid and check_min_range:
                valid = r >= min_range
            a = actor[i] if has_actor else -1
            keep = valid and (a >= 0 or not only_actors)
            cos = _ZERO
            if valid and (dropout or keep):
                cos = actor_cos[i] if a >= 0 else _static_cos(face_normals, f, directions, i)
            if valid and dropout:
                p = r * drop_r
                p += drop_c
                p -= drop_inc * cos
                u = _beam_uniform(key, g, 0) if per_beam else u_drop[i]
                valid = u >= p
                keep = keep and valid
            no_return[g] = not valid
            if keep:
                beam_o[m] = g
                r_o[m] = r
                cos_o[m] = cos
                tri_o[m] = f
                actor_o[m] = a
                dirs_o[m, 0] = directions[i, 0]
                dirs_o[m, 1] = directions[i, 1]
                dirs_o[m, 2] = directions[i, 2]
                noise_o[m] = n_valid
                m += 1
            if valid:
                n_valid += 1
    return m, n_valid


@njit(cache=True, nogil=True)
def fill_block(returns, tables, frame, labels, noise, bias, out):
    """Write a block's returns (from :func:`select_chunk`) into the scan's arrays.

    returns: (beam, r_true, cos, tri, actor, dirs, noise_at) of the block, as ``select_chunk`` wrote them.
    tables: (ring int16, column int32, azimuth float32) per beam (C * L,), times (C,) float64 of the
        columns, axis (3, C * L) float32 beam directions (sensor frame).
    frame: (rot0 (3, 3) float32, offset0 (C, 3) float32): deskewed ``(dir @ rot0) * range + offset0[col]``
        for the world direction ``dir`` of the ray.
    labels: (triangle_instance int32, triangle_semantic int16) of the static mesh, (instance int32,
        semantic int16) of each actor.
    noise: (noisy, sig_r, sig0, sig_inc float32, incidence_term, max_incidence float32, per_beam, key
        uint64, u_noise float32): sigma ``r * sig_r + sig0 (+ sig_inc * tan(min(incidence, max)))``;
        the standard normal is the beam's Box-Muller pair (per_beam) or draw ``noise_at`` of
        ``draws._standard_normal`` on the block generator's uniforms ``u_noise``.
    bias: (has_bias, range_bias float32 (L,)); the range is clamped at 0 when noisy or biased.
    out: the scan's 13 arrays sliced to the block, in ``lidar._FIELDS`` order.
    """
    beam, r_true, cos, tri, actor, dirs, noise_at = returns
    ring_tab, col_tab, az_tab, times, axis = tables
    rot0, offset0 = frame
    tri_inst, tri_sem, actor_inst, actor_sem = labels
    noisy, sig_r, sig0, sig_inc, incidence_term, max_incidence, per_beam, key, u_noise = noise
    has_bias, range_bias = bias
    (
        points,
        deskewed,
        range_m,
        range_true,
        ring_o,
        column_o,
        azimuth_o,
        time_o,
        triangle_o,
        instance_o,
        semantic_o,
        actor_o,
        incidence_o,
    ) = out
    m = beam.shape[0]
    # the elementary functions first, each in one vectorised pass (voxbench.kernels.libm32: the C library's bits)
    acos_f32(cos[:m], incidence_o)
    n_tan = m if noisy and incidence_term else 0
    capped, tan_term = np.empty(n_tan, np.float32), np.empty(n_tan, np.float32)
    for n in range(n_tan):
        capped[n] = max_incidence if incidence_o[n] > max_incidence else incidence_o[n]  # np.minimum: NaN kept
    tan_f32(capped, tan_term)
    z_noise = _standard_normals(beam, noise_at, per_beam, key, u_noise) if noisy else np.empty(0, np.float32)
    for n in range(m):
        g = beam[n]
        ring = ring_tab[g]
        col = col_tab[g]
        ring_o[n] = ring
        column_o[n] = col
        azimuth_o[n] = az_tab[g]
        time_o[n] = times[col]
        r = r_true[n]
        range_true[n] = r
        rm = r
        if noisy:
            sigma = r * sig_r
            sigma += sig0
            if incidence_term:
                t = tan_term[n]
                t *= sig_inc
                sigma += t
            rm = sigma * z_noise[n]
            rm += r
        if has_bias:
            rm += range_bias[ring]
        if (noisy or has_bias) and not (rm > _ZERO) and not np.isnan(rm):
            rm = _ZERO  # np.maximum(rm, 0): -0.0 becomes +0.0, NaN stays
        range_m[n] = rm
        for d in range(3):
            points[n, d] = axis[d, g] * rm
        for d in range(3):
            q = dirs[n, 0] * rot0[0, d]
            q = q + dirs[n, 1] * rot0[1, d]
            q = q + dirs[n, 2] * rot0[2, d]
            q *= rm
            deskewed[n, d] = q + offset0[col, d]
        f = tri[n]
        a = actor[n]
        triangle_o[n] = f
        actor_o[n] = a
        if a >= 0:
            instance_o[n] = actor_inst[a]
            semantic_o[n] = actor_sem[a]
        else:
            instance_o[n] = tri_inst[f]
            semantic_o[n] = tri_sem[f]
