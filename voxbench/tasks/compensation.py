"""Motion compensation of a scene scan (``scene.compensation``), and the sweep smear it leaves (a cause).

Reference times of the scene family. Every scan is expressed in the sensor frame at the
start of its sweep, ``Scan.t0`` (= ``scene.start_s + k / scene.scan_rate_hz`` for scan k),
and every pose of the frames table (``T_world_keyframe``, ``T_world_new``, hence
``T_keyframe_new`` and the truth) is the sensor pose at that time, whatever the mode:

- ``none``: the raw sweep (``Scan.points``). Each return is range x beam direction in the
  sensor frame *at its own firing time*, collected into the t0 frame uncorrected; only the
  returns fired at t0 are where the frame says. Static geometry is smeared by the sensor's
  motion since t0 (about ``speed * (time_s - t0)`` along the travel, up to one sweep).
- ``ego``: each return moved by the sensor's true motion from its firing time to t0
  (``Scan.points_deskewed``): static geometry is exact (up to range noise), moving actors
  stay smeared by their own motion during the sweep. KITTI odometry's processing.
- ``constant-velocity``: the sensor's motion over the sweep modelled as the constant twist
  ``log(T(t0 - dt)^-1 T(t0)) / dt`` (true poses of the previous scan and this one, ``dt`` one
  scan interval), a return fired at ``t0 + s`` moved by ``exp(s * twist)``: exact at t0 and
  for a constant twist; otherwise it carries the error of the change in speed or yaw rate
  since the last interval, growing over the sweep. KISS-ICP deskews with the same model (from
  its last two estimated poses) to the middle of the sweep instead; the two clouds differ by
  one rigid transform (the model's motion over half a sweep), so they have the same shape, and
  anchoring at t0 keeps the frames table's poses the truth of every mode.
"""

from __future__ import annotations

import numpy as np

from voxbench import exact
from voxbench.pose import se3_exp, se3_log


def constant_velocity_twist(trajectory, t0: float, interval_s: float) -> np.ndarray:
    """KISS-ICP's constant-velocity model of the motion over the sweep starting at ``t0`` -> (6,) per second.

    The relative pose between the true sensor poses at ``t0 - interval_s`` (the previous scan)
    and ``t0``, as a twist ``(v (3,) m/s, omega (3,) rad/s)`` in the sensor frame at ``t0``:
    ``log(T(t0 - interval)^-1 T(t0)) / interval``. The sensor at ``t0 + s`` is modelled at
    ``T(t0) exp(s * twist)``.
    """
    T_prev, T_now = trajectory.pose_at(np.array([t0 - interval_s, t0]))
    return se3_log(exact.matmul(exact.rigid_inverse(T_prev), T_now)) / interval_s


def compensation_poses(scan, trajectory, mode: str, interval_s: float) -> np.ndarray:
    """Pose of the sensor at each column's firing time in the frame at ``scan.t0``, as ``mode`` models it.

    Returns (C, 4, 4) float64 ``T_t0_column``: identity for ``"none"`` (no compensation), the true
    relative pose for ``"ego"``, ``exp((time - t0) * twist)`` for ``"constant-velocity"``
    (:func:`constant_velocity_twist`; ``interval_s``: the scan interval, s). A return of column c
    reported at ``p`` (sensor frame at its firing time) is compensated to ``T_t0_column[c] p``.
    """
    from voxbench.sim.lidar import column_poses

    times = scan.sensor.column_times_s(scan.t0)
    if mode == "none":
        return np.tile(np.eye(4), (len(times), 1, 1))
    if mode == "ego":
        return exact.matmul(exact.rigid_inverse(scan.pose), column_poses(trajectory, times))
    if mode == "constant-velocity":
        twist = constant_velocity_twist(trajectory, scan.t0, interval_s)
        return se3_exp((times - scan.t0)[:, None] * twist[None, :])
    raise ValueError(f"scene.compensation must be one of none, ego, constant-velocity, got {mode!r}")


def compensated_points(scan, trajectory, mode: str, interval_s: float) -> np.ndarray:
    """A scan's returns motion compensated by ``mode`` -> (P, 3) float64, sensor frame at ``scan.t0``, m.

    ``"none"``: ``scan.points`` (the raw sweep); ``"ego"``: ``scan.points_deskewed`` (the true
    motion; the simulator computes it with each column's pose); ``"constant-velocity"``: the raw
    returns moved by :func:`compensation_poses` (KISS-ICP's model). See the module docstring for
    what each mode's reference time means. trajectory: the sensor's ``T_world_sensor`` over time.
    """
    if mode == "none":
        return scan.points.astype(np.float64)
    if mode == "ego":
        return scan.points_deskewed.astype(np.float64)
    T = compensation_poses(scan, trajectory, mode, interval_s)[scan.column]  # (P, 4, 4)
    return np.einsum("pij,pj->pi", T[:, :3, :3], scan.points.astype(np.float64)) + T[:, :3, 3]


def compensation_velocity(scan, trajectory, mode: str, interval_s: float) -> np.ndarray:
    """World-frame velocity (C, 3), m/s, that ``mode``'s compensation credits the sensor with at each column.

    0 for ``"none"``, the sensor's true velocity for ``"ego"``, the modelled one for
    ``"constant-velocity"`` (``R_world_model(t) v``, the twist's linear part carried by the
    modelled rotation). What a return hits appears to move, in the compensated frame, at
    ``v_hit - v_sensor + v_compensation`` (:func:`scan_smear`).
    """
    times = scan.sensor.column_times_s(scan.t0)
    if mode == "none":
        return np.zeros((len(times), 3))
    if mode == "ego":
        return trajectory.velocity_at(times)
    if mode != "constant-velocity":
        raise ValueError(f"scene.compensation must be one of none, ego, constant-velocity, got {mode!r}")
    twist = constant_velocity_twist(trajectory, scan.t0, interval_s)
    R = exact.matmul(scan.pose[:3, :3], compensation_poses(scan, trajectory, mode, interval_s)[:, :3, :3])
    return exact.matmul(R, twist[:3])


def scan_smear(
    scan, scene, trajectory, voxel_of: np.ndarray, n_voxels: int, v_compensation: np.ndarray | None = None
) -> np.ndarray:
    """Sweep smear of each voxel in one scan -> (V,) float64, m.

    The firing window of the voxel's returns (last minus first ``time_s``) times the largest
    speed, in the frame the points are reported in, of what they hit: ``|v_hit - v_sensor +
    v_compensation|`` with ``v_hit`` 0 on static geometry and the actor's velocity on moving
    actors. v_compensation: (C, 3) world velocity per column from :func:`compensation_velocity`
    (None: 0, the raw sweep, where static geometry moves at the sensor's speed; with ``ego``
    static geometry does not move and actors move at their own speed). Rotation of the sensor
    during the window is not counted. 0 where the voxel has no return in this scan.
    voxel_of: (P,) int, voxel of each return (-1: none).
    """
    col_times = scan.sensor.column_times_s(scan.t0)
    v_sensor = trajectory.velocity_at(col_times)  # (C, 3)
    v_frame = v_sensor if v_compensation is None else v_sensor - v_compensation  # how the report frame's view moves
    speed = np.linalg.norm(v_frame, axis=1)[scan.column]
    for a in np.unique(scan.actor[scan.actor >= 0]):
        on = scan.actor == a
        v_actor = scene.actors[int(a)].trajectory.velocity_at(col_times)
        speed[on] = np.linalg.norm((v_actor - v_frame)[scan.column[on]], axis=1)
    ok = voxel_of >= 0
    first = np.full(n_voxels, np.inf)
    last = np.full(n_voxels, -np.inf)
    fastest = np.zeros(n_voxels)
    np.minimum.at(first, voxel_of[ok], scan.time_s[ok])
    np.maximum.at(last, voxel_of[ok], scan.time_s[ok])
    np.maximum.at(fastest, voxel_of[ok], speed[ok])
    return np.where(last >= first, (last - first) * fastest, 0.0)
