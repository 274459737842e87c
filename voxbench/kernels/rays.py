"""The ray caster's set-up and checks: the rays of a column of beams, the columns'
bounds and means, face normals, the columns an actor can be seen in, a sensor's pose in a body's frame, and the
mean displacement of points between poses.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _edges(vertices, a, b, c):
    """The edges ``b - a`` and ``c - a`` of triangle (a, b, c) as six float64 components."""
    return (
        vertices[b, 0] - vertices[a, 0],
        vertices[b, 1] - vertices[a, 1],
        vertices[b, 2] - vertices[a, 2],
        vertices[c, 0] - vertices[a, 0],
        vertices[c, 1] - vertices[a, 1],
        vertices[c, 2] - vertices[a, 2],
    )


@njit(cache=True, nogil=True)
def column_rays(sensor_dirs, rot_t, positions, origins, directions):
    """World rays of n firing columns of R rays each, written into ``origins`` and ``directions`` (n * R, 3).

    sensor_dirs: (n, R, 3) float32 ray directions, sensor frame; rot_t: (n, 3, 3) float32 ``R_c^T`` of each
    column's pose; positions: (n, 3) float32 sensor origins. Ray ``c * R + r`` starts at ``positions[c]`` along
    ``sensor_dirs[c, r] @ rot_t[c]``, the three float32 products summed in index order (as ``exact.matmul``).
    """
    n, r = sensor_dirs.shape[0], sensor_dirs.shape[1]
    for c in range(n):
        for k in range(r):
            i = c * r + k
            d0, d1, d2 = sensor_dirs[c, k, 0], sensor_dirs[c, k, 1], sensor_dirs[c, k, 2]
            for j in range(3):
                v = d0 * rot_t[c, 0, j]
                v = v + d1 * rot_t[c, 1, j]
                v = v + d2 * rot_t[c, 2, j]
                directions[i, j] = v
                origins[i, j] = positions[c, j]


@njit(cache=True, nogil=True)
def column_bounds(points):
    """(lo (3,), hi (3,)) float64: the minimum and maximum of each column of (P, 3) float64 points, P >= 1.

    ``points.min(axis=0)`` and ``points.max(axis=0)`` (NaN where a column has one), which numpy computes
    one row at a time, 50 times slower for a few thousand rows; a zero's sign may differ from numpy's.
    """
    lo = points[0].copy()
    hi = points[0].copy()
    for i in range(1, points.shape[0]):
        for k in range(3):
            x = points[i, k]
            if x < lo[k] or x != x:
                lo[k] = x
            if x > hi[k] or x != x:
                hi[k] = x
    return lo, hi


@njit(cache=True, nogil=True)
def column_means(points):
    """(3,) float64 ``points.mean(axis=0)`` of (P, 3) float64 C-contiguous points, bit for bit: numpy adds
    the rows of a C-contiguous array one after the other (no pairwise summation along axis 0), then
    divides by P."""
    s = np.zeros(3)
    for i in range(points.shape[0]):
        for k in range(3):
            s[k] += points[i, k]
    return s / points.shape[0]


@njit(cache=True, nogil=True)
def face_normals(vertices, faces):
    """(F, 3) float32 unit normals of a mesh's triangles (0 for a degenerate one), as the numpy code they replaced:
    ``np.cross(b - a, c - a)`` in float64, divided by its ``np.linalg.norm`` (squares summed left to right, then
    sqrt) where that is > 0, rounded to float32. vertices: (V, 3) float64; faces: (F, 3) int64."""
    out = np.zeros((faces.shape[0], 3), np.float32)
    for f in range(faces.shape[0]):
        ux, uy, uz, vx, vy, vz = _edges(vertices, faces[f, 0], faces[f, 1], faces[f, 2])
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        if length > 0:
            out[f, 0] = np.float32(nx / length)
            out[f, 1] = np.float32(ny / length)
            out[f, 2] = np.float32(nz / length)
    return out


@njit(cache=True, nogil=True, inline="always")
def _interp(x, xp, fp, k):
    """``np.interp(x, xp, fp[:, k])`` for one x (xp increasing, at least 2 samples), as numpy computes it."""
    n = xp.shape[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0, k]
    if x >= xp[n - 1]:
        return fp[n - 1, k]
    j = np.searchsorted(xp, x, side="right") - 1  # xp[j] <= x < xp[j + 1]
    if xp[j] == x:
        return fp[j, k]
    slope = (fp[j + 1, k] - fp[j, k]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j, k]
    if r != r:  # numpy's retry from the other end
        r = slope * (x - xp[j + 1]) + fp[j + 1, k]
        if r != r and fp[j, k] == fp[j + 1, k]:
            r = fp[j, k]
    return r


@njit(cache=True, nogil=True, error_model="numpy")
def actor_columns(sample_times, sample_positions, times, poses, column_azimuths, radius, halfwidth, max_range):
    """(n,) bool: the firing columns whose rays can reach an actor's bounding sphere (``SceneRaycaster._actor_columns``).

    sample_times (S,), sample_positions (S, 3): the actor trajectory's samples (its body origin, world frame,
    interpolated as ``np.interp``); times (n,), poses (n, 4, 4): each column's firing time and ``T_world_sensor``;
    column_azimuths (n,) rad. The numpy code's operations in its order: the centre in the sensor frame as
    ``np.einsum`` sums it (from 0, index order), ``np.linalg.norm``'s squares left to right, libm's ``hypot``,
    ``asin`` and ``atan2`` (as :mod:`voxbench.exact`), numpy's float ``mod``.
    """
    n = times.shape[0]
    keep = np.zeros(n, np.bool_)
    c3 = np.empty(3)
    q = np.empty(3)
    two_pi = 2 * np.pi
    for c in range(n):
        for k in range(3):
            p = (
                sample_positions[0, k]
                if sample_times.shape[0] == 1
                else _interp(times[c], sample_times, sample_positions, k)
            )
            c3[k] = p - poses[c, k, 3]
        for i in range(3):
            acc = 0.0
            for j in range(3):
                acc = acc + poses[c, j, i] * c3[j]
            q[i] = acc
        horiz = math.hypot(q[0], q[1])
        reach = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) - radius <= max_range
        ratio = radius / horiz
        if ratio == ratio:  # np.clip keeps NaN
            ratio = min(max(ratio, 0.0), 1.0)
        half = math.asin(ratio) + halfwidth
        a = np.pi - (math.atan2(q[1], q[0]) - column_azimuths[c])
        m = np.fmod(a, two_pi)  # numpy's float mod: fmod (exact), moved into [0, 2 pi)
        if m != 0.0:
            if m < 0.0:
                m += two_pi
        else:
            m = 0.0
        keep[c] = reach and (horiz <= radius or abs(np.pi - m) <= half)
    return keep


@njit(cache=True, nogil=True)
def sensor_in_body(body, sensor):
    """(K, 4, 4) float64 ``T_body_sensor = exact.matmul(exact.rigid_inverse(body), sensor)`` of (K, 4, 4) poses,
    with those functions' products and sums in their order (``-(R^T t)`` summed left to right, then each entry
    of the product over the four terms left to right)."""
    out = np.empty(body.shape)
    inv = np.zeros((4, 4))
    inv[3, 3] = 1.0
    for k in range(body.shape[0]):
        for i in range(3):
            for j in range(3):
                inv[i, j] = body[k, j, i]
        for i in range(3):
            s = inv[i, 0] * body[k, 0, 3]
            s = s + inv[i, 1] * body[k, 1, 3]
            s = s + inv[i, 2] * body[k, 2, 3]
            inv[i, 3] = -s
        for i in range(4):
            for j in range(4):
                s = inv[i, 0] * sensor[k, 0, j]
                s = s + inv[i, 1] * sensor[k, 1, j]
                s = s + inv[i, 2] * sensor[k, 2, j]
                s = s + inv[i, 3] * sensor[k, 3, j]
                out[k, i, j] = s
    return out


@njit(cache=True, nogil=True)
def mean_displacement(points, poses, which, target):
    """(3,) float64 mean over p of ``target @ inv(poses[which[p]]) @ points[p] - points[p]`` for rigid poses.

    points: (P, 3) float64, P >= 1; poses: (U, 4, 4) float64; which: (P,) int64 into poses; target: (4, 4).
    As the numpy code of ``tasks.body_truth``: ``np.einsum("pji,pj->pi", R, p - t)`` (summed from 0 in index
    order), then :func:`voxbench.exact.transform` by ``target`` (left to right, translation last), the
    differences added row after row (``mean(axis=0)``) and divided by P.
    """
    s = np.zeros(3)
    d = np.empty(3)
    local = np.empty(3)
    for p in range(points.shape[0]):
        u = which[p]
        for j in range(3):
            d[j] = points[p, j] - poses[u, j, 3]
        for i in range(3):
            acc = 0.0
            for j in range(3):
                acc = acc + poses[u, j, i] * d[j]
            local[i] = acc
        for i in range(3):
            at = local[0] * target[i, 0] + local[1] * target[i, 1] + local[2] * target[i, 2]
            s[i] += (at + target[i, 3]) - points[p, i]
    return s / points.shape[0]
