"""Vehicle and sensor trajectories along a road centre line, and the scan start times along them.

:func:`drive_along` turns a polyline (a scene's ``path``) and a speed profile into a densely
sampled :class:`~voxbench.scenes.base.Trajectory` of ``T_world_sensor``: x forward along the
smoothed road tangent, y left, z up, the sensor ``mount_height_m`` above the ground. The path is
smoothed (Gaussian over arc length, then a cubic spline) so that the yaw is smooth, and the pose is
sampled at ``rate_hz`` (100 Hz by default) so that the per-column interpolation of a sweep is smooth.

The paper's sequences drive at 3-7 m/s (city), 11-22 m/s (forest highway) and 8 m/s (residential):
see :data:`PAPER_SPEEDS_MPS`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import geometry as g
from .base import Scene, Trajectory

from voxbench import exact

__all__ = ["drive_along", "drive_scene", "scan_times", "speed_profile", "path_height_fn", "PAPER_SPEEDS_MPS"]

# Speeds of the paper's three KITTI sequences (city, forest highway, residential), m/s.
PAPER_SPEEDS_MPS: dict[str, float | tuple[float, float]] = {
    "city": (3.0, 7.0),
    "forest": (11.0, 22.0),
    "residential": 8.0,
}

SpeedProfile = float | tuple[float, float] | Callable[[np.ndarray], np.ndarray]


def speed_profile(
    spec: SpeedProfile, times_s: np.ndarray, rng: np.random.Generator | None = None, *, period_s=(8.0, 30.0)
) -> np.ndarray:
    """Speeds (K,) m/s at ``times_s (K,)`` seconds from a profile spec.

    spec: a number (constant speed); a ``(min, max)`` pair (a smooth random profile that stays in
    [min, max]: a normalised sum of four sinusoids with periods in ``period_s``, drawn from ``rng``);
    or a callable ``f(times_s) -> speeds``. Speeds must be finite and >= 0.
    """
    t = np.asarray(times_s, dtype=np.float64)
    if callable(spec):
        v = np.broadcast_to(np.asarray(spec(t), dtype=np.float64), t.shape).copy()
    elif np.ndim(spec) == 0:
        v = np.full(t.shape, float(spec))
    else:
        pair = np.asarray(spec, dtype=np.float64).reshape(-1)
        if pair.shape != (2,):
            raise ValueError(f"speed_profile_mps must be a number, a (min, max) pair or a callable, got {spec!r}")
        lo, hi = float(pair[0]), float(pair[1])
        if not 0 <= lo <= hi:
            raise ValueError(f"speed_profile_mps (min, max) must satisfy 0 <= min <= max, got ({lo}, {hi})")
        if rng is None:
            raise ValueError("speed_profile_mps as a (min, max) pair needs an rng for its random profile")
        k = 4
        w = 2 * np.pi / rng.uniform(period_s[0], period_s[1], k)
        phase = rng.uniform(0, 2 * np.pi, k)
        amp = rng.uniform(0.5, 1.0, k)
        wave = exact.matmul(exact.sin(np.outer(t, w) + phase), amp) / amp.sum()  # in [-1, 1]
        v = lo + (hi - lo) * 0.5 * (1.0 + wave)
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"speed profile must give finite speeds >= 0 m/s, got min {np.nanmin(v)}")
    return v


class _SmoothPath:
    """A 2-D polyline smoothed over arc length and parameterised by a cubic spline of arc length."""

    def __init__(self, path: np.ndarray, smoothing_m: float, step_m: float = 0.5):
        path = np.asarray(path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
            raise ValueError(f"path must be (P, 2) world xy with P >= 2, got shape {path.shape}")
        if not np.all(np.isfinite(path)):
            raise ValueError("path has non-finite coordinates")
        keep = np.r_[True, np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-9]
        path = path[keep]
        if len(path) < 2:
            raise ValueError("path has zero length")
        pts = g.resample_polyline(path, step_m)
        if smoothing_m > 0:
            # extend both ends straight so the Gaussian does not pull the ends in, smooth, cut back
            pad = int(np.ceil(4 * smoothing_m / step_m))
            d0 = pts[0] - pts[1]
            d1 = pts[-1] - pts[-2]
            head = pts[0] + np.arange(pad, 0, -1)[:, None] * d0
            tail = pts[-1] + np.arange(1, pad + 1)[:, None] * d1
            ext = np.r_[head, pts, tail]
            ext = exact.gaussian_filter1d(ext, smoothing_m / step_m, axis=0, mode="nearest")
            pts = ext[pad:-pad]
        s = g.polyline_arclength(pts)
        self.length_m = float(s[-1])
        self.spline = exact.natural_cubic_spline(s, pts)
        self.tangent_spline = self.spline.derivative()

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (M, 2) and unit tangents (M, 2) at arc lengths ``s (M,)`` metres."""
        p = self.spline(s)
        t = self.tangent_spline(s)
        return p, t / np.linalg.norm(t, axis=1, keepdims=True)


def drive_along(
    path: np.ndarray,
    speed_profile_mps: SpeedProfile,
    duration_s: float,
    *,
    mount_height_m: float = 1.73,
    ground_height_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    rng: np.random.Generator | None = None,
    start_s: float = 0.0,
    lateral_offset_m: float = 0.0,
    rate_hz: float = 100.0,
    smoothing_m: float = 5.0,
    follow_slope: bool = True,
) -> Trajectory:
    """The trajectory of a sensor on a vehicle driving along ``path``.

    path: (P, 2) float world xy polyline (a road centre line); speed_profile_mps: see :func:`speed_profile`;
    duration_s: seconds to drive (times run 0 .. duration_s); mount_height_m: sensor height above the ground;
    ground_height_fn: ``f(xy (M, 2)) -> z (M,)`` ground height, metres (None: flat ground at z = 0);
    rng: for a random speed profile; start_s: arc length along the (smoothed) path where the drive starts;
    lateral_offset_m: drive this far left (+) or right (-) of the centre line (a lane);
    rate_hz: pose samples per second; smoothing_m: Gaussian sigma (arc length) applied to the path;
    follow_slope: pitch the sensor with the road gradient (needs ground_height_fn; roll stays 0).
    Returns a Trajectory with times (K,) = 0, 1/rate_hz, ... and poses (K, 4, 4) ``T_world_sensor``
    (x forward along the tangent, z up). Raises ``ValueError`` if the path is too short.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    sp = _SmoothPath(path, smoothing_m)
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    t = np.arange(n) / rate_hz
    if t[-1] < duration_s - 1e-12:
        t = np.r_[t, duration_s]
    v = speed_profile(speed_profile_mps, t, rng)
    s = start_s + np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))]
    if start_s < 0 or s[-1] > sp.length_m + 1e-6:
        raise ValueError(
            f"path is {sp.length_m:.1f} m long (after smoothing) but the drive spans {start_s:.1f} m to {s[-1]:.1f} m "
            f"({duration_s} s at the requested speed); shorten duration_s or start_s"
        )
    s = np.clip(s, 0.0, sp.length_m)
    xy, tangent = sp.at(s)
    left = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    xy = xy + lateral_offset_m * left
    yaw = np.unwrap(exact.arctan2(tangent[:, 1], tangent[:, 0]))
    ground = (
        np.zeros(len(t)) if ground_height_fn is None else np.asarray(ground_height_fn(xy), dtype=np.float64).reshape(-1)
    )
    pitch = np.zeros(len(t))
    if ground_height_fn is not None and follow_slope:
        h = 0.5
        ahead = np.asarray(ground_height_fn(xy + h * tangent), dtype=np.float64).reshape(-1)
        behind = np.asarray(ground_height_fn(xy - h * tangent), dtype=np.float64).reshape(-1)
        pitch = -exact.arctan((ahead - behind) / (2 * h))  # nose up on an uphill (rotation about y)
    cy, sy, cp, spt = exact.cos(yaw), exact.sin(yaw), exact.cos(pitch), exact.sin(pitch)
    poses = np.tile(np.eye(4), (len(t), 1, 1))
    # R = Rz(yaw) @ Ry(pitch)
    poses[:, 0, 0], poses[:, 0, 1], poses[:, 0, 2] = cy * cp, -sy, cy * spt
    poses[:, 1, 0], poses[:, 1, 1], poses[:, 1, 2] = sy * cp, cy, sy * spt
    poses[:, 2, 0], poses[:, 2, 1], poses[:, 2, 2] = -spt, 0.0, cp
    poses[:, 0, 3], poses[:, 1, 3] = xy[:, 0], xy[:, 1]
    poses[:, 2, 3] = ground + mount_height_m
    return Trajectory(t, poses)


def path_height_fn(path: np.ndarray, heights_m: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Ground height along a road: ``f(xy (M, 2)) -> (M,)`` = ``heights_m`` interpolated at each point's projection on ``path (P, 2)``.

    The road's cross-section is taken as flat, so a point beside the centre line gets the height
    of the centre line there (right for the lanes of the scenes' roads).
    """
    path = np.asarray(path, dtype=np.float64)
    heights = np.asarray(heights_m, dtype=np.float64).reshape(-1)
    if heights.shape != (len(path),):
        raise ValueError(
            f"path_height_fn: heights_m must have one value per path vertex ({len(path)}), got {heights.shape}"
        )
    a, b = path[:-1], path[1:]
    ab = b - a
    ab2 = np.maximum((ab**2).sum(axis=1), 1e-18)

    def height(xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.empty(len(xy))
        for lo in range(0, len(xy), 4096):  # chunks bound the (M, P) distance matrix
            q = xy[lo : lo + 4096]
            u = np.clip(((q[:, None, :] - a[None]) * ab[None]).sum(-1) / ab2, 0.0, 1.0)  # (m, P-1)
            d2 = (((a[None] + u[..., None] * ab[None]) - q[:, None, :]) ** 2).sum(-1)
            k = np.argmin(d2, axis=1)
            uk = u[np.arange(len(q)), k]
            out[lo : lo + 4096] = heights[k] + uk * (heights[k + 1] - heights[k])
        return out

    return height


def drive_scene(
    scene: Scene,
    duration_s: float,
    *,
    speed_profile_mps: SpeedProfile | None = None,
    rng: np.random.Generator | None = None,
    start_s: float | None = None,
    mount_height_m: float = 1.73,
    lateral_offset_m: float | None = None,
    rate_hz: float = 100.0,
) -> Trajectory:
    """Drive the ego vehicle through a generated scene along its road.

    Defaults come from ``scene.info``: ``speed_mps`` (the paper's speed for that kind of scene),
    ``ego_lateral_offset_m`` (the ego lane), ``path_z`` (road heights along ``scene.path``) and
    ``start_s`` (a start far enough from the scene's edge that the sensor sees a full surround).
    """
    if scene.path is None:
        raise ValueError(f"scene {scene.name!r} has no path to drive along")
    info = scene.info
    speed = info.get("speed_mps", 5.0) if speed_profile_mps is None else speed_profile_mps
    if isinstance(speed, list):
        speed = tuple(speed)
    ground = path_height_fn(scene.path, np.asarray(info["path_z"])) if "path_z" in info else None
    return drive_along(
        scene.path,
        speed,
        duration_s,
        mount_height_m=mount_height_m,
        ground_height_fn=ground,
        rng=rng,
        start_s=float(info.get("start_s", 0.0)) if start_s is None else start_s,
        lateral_offset_m=float(info.get("ego_lateral_offset_m", 0.0)) if lateral_offset_m is None else lateral_offset_m,
        rate_hz=rate_hz,
    )


def scan_times(
    trajectory: Trajectory, rate_hz: float = 10.0, n: int | None = None, *, sweep_s: float | None = None
) -> np.ndarray:
    """Start times (S,) seconds of the sweeps along a trajectory: ``t0 + k / rate_hz`` for every sweep that fits.

    A sweep starting at t lasts ``sweep_s`` (default ``1 / rate_hz``) and must end within the
    trajectory. n: return exactly the first n (``ValueError`` if fewer fit).
    """
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    sweep = 1.0 / rate_hz if sweep_s is None else float(sweep_s)
    t0, t1 = float(trajectory.times[0]), float(trajectory.times[-1])
    count = int(np.floor((t1 - t0 - sweep) * rate_hz + 1e-9)) + 1 if t1 - t0 >= sweep - 1e-12 else 0
    if n is not None:
        if n > count:
            raise ValueError(
                f"trajectory of {t1 - t0:.2f} s holds {count} sweeps of {sweep:.3f} s at {rate_hz} Hz, not {n}"
            )
        count = n
    return t0 + np.arange(count) / rate_hz
