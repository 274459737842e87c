"""Motion compensation of scene scans (voxbench.tasks): none, ego and constant-velocity, against drives
whose answer is known by hand (a straight constant-speed drive, a constant turn, a constant acceleration)."""

import numpy as np
import pytest
import trimesh

from voxbench.scenes.base import SceneBuilder, Trajectory
from voxbench.pose import make_pose
from voxbench.pose import se3_exp, se3_log
from voxbench.sim.lidar import simulate_scan
from voxbench.sim.sensors import LidarModel
from voxbench.tasks import (
    compensated_points,
    compensation_poses,
    compensation_velocity,
    constant_velocity_twist,
    scan_smear,
)

INTERVAL = 0.1  # scan interval, s (10 Hz, one sweep)
T0 = 1.0  # sweep start, s
QUIET = dict(range_noise_m=0.0, range_noise_per_m=0.0, range_noise_incidence_m=0.0, min_range_m=0.1, max_range_m=100.0)


def room():
    """A closed 60 x 60 x 20 m box around the sensor's path: every beam returns."""
    b = SceneBuilder("room")
    m = trimesh.creation.box((60.0, 60.0, 20.0))
    m.apply_translation((10.0, 0.0, 5.0))
    b.add(m, "building")
    return b.build()


def sensor():
    return LidarModel(elevations_rad=np.deg2rad([10.0, 0.0, -10.0]), columns_per_turn=360, **QUIET)


def drive(position_fn, yaw_fn=lambda t: 0.0 * t, step_s=1e-3, until_s=3.0):
    """A sensor trajectory sampled every ``step_s``: position (3,) and yaw (rad) as functions of time."""
    times = np.arange(0.0, until_s, step_s)
    poses = [
        make_pose(trimesh.transformations.rotation_matrix(yaw_fn(t), [0, 0, 1])[:3, :3], position_fn(t)) for t in times
    ]
    return Trajectory(times, np.array(poses))


def scan_of(trajectory):
    return simulate_scan(room(), sensor(), trajectory, T0, np.random.default_rng(0), threads=1)


SPEED = 20.0  # m/s
STRAIGHT = drive(lambda t: np.array([SPEED * t, 0.0, 1.7]), step_s=0.5)


def test_straight_constant_speed_drive_ego_and_constant_velocity_agree_and_none_is_smeared_by_speed_times_delay():
    scan = scan_of(STRAIGHT)
    none = compensated_points(scan, STRAIGHT, "none", INTERVAL)
    ego = compensated_points(scan, STRAIGHT, "ego", INTERVAL)
    cv = compensated_points(scan, STRAIGHT, "constant-velocity", INTERVAL)
    assert none.dtype == ego.dtype == cv.dtype == np.float64 and none.shape == (len(scan), 3)
    np.testing.assert_allclose(cv, ego, atol=1e-4)  # constant velocity is exact here
    # the raw return fired at t0 + s sits where the sensor was then: behind by speed * s along x
    delay = scan.time_s - T0
    assert delay.min() == 0.0 and delay.max() == pytest.approx(0.1 * 359 / 360)
    np.testing.assert_allclose(ego - none, np.stack([SPEED * delay, 0 * delay, 0 * delay], axis=1), atol=1e-4)
    assert np.abs(ego - none).max() == pytest.approx(SPEED * 0.1 * 359 / 360, abs=1e-3)  # ~2 m at the seam


def test_ego_compensation_is_the_simulators_deskewed_points_and_the_true_column_poses():
    turn = drive(
        lambda t: np.array([15.0 * np.sin(0.8 * t) / 0.8, 15.0 * (1 - np.cos(0.8 * t)) / 0.8, 1.7]),
        yaw_fn=lambda t: 0.8 * t,
    )
    scan = scan_of(turn)
    T = compensation_poses(scan, turn, "ego", INTERVAL)[scan.column]
    by_pose = np.einsum("pij,pj->pi", T[:, :3, :3], scan.points.astype(np.float64)) + T[:, :3, 3]
    np.testing.assert_allclose(by_pose, compensated_points(scan, turn, "ego", INTERVAL), atol=1e-4)
    np.testing.assert_array_equal(compensation_poses(scan, turn, "none", INTERVAL), np.tile(np.eye(4), (360, 1, 1)))


def test_a_constant_turn_is_a_constant_twist_so_constant_velocity_is_exact():
    v, w = 15.0, 0.8  # m/s, rad/s: a circle of radius 18.75 m
    turn = drive(lambda t: np.array([v * np.sin(w * t) / w, v * (1 - np.cos(w * t)) / w, 1.7]), yaw_fn=lambda t: w * t)
    twist = constant_velocity_twist(turn, T0, INTERVAL)
    np.testing.assert_allclose(twist, [v, 0, 0, 0, 0, w], atol=1e-3)
    scan = scan_of(turn)
    np.testing.assert_allclose(
        compensated_points(scan, turn, "constant-velocity", INTERVAL),
        compensated_points(scan, turn, "ego", INTERVAL),
        atol=2e-4,
    )


def test_constant_velocity_lags_an_acceleration_by_the_known_amount():
    v0, a = 10.0, 5.0  # speed at t0 and acceleration along x
    accel = drive(lambda t: np.array([v0 * (t - T0) + 0.5 * a * (t - T0) ** 2, 0.0, 1.7]))
    # the model's speed is the mean over the previous interval: v0 - a * dt / 2
    np.testing.assert_allclose(
        constant_velocity_twist(accel, T0, INTERVAL), [v0 - a * INTERVAL / 2, 0, 0, 0, 0, 0], atol=1e-4
    )
    scan = scan_of(accel)
    s = scan.time_s - T0
    err = compensated_points(scan, accel, "ego", INTERVAL) - compensated_points(
        scan, accel, "constant-velocity", INTERVAL
    )
    # truth moved v0 s + a s^2 / 2, the model (v0 - a dt / 2) s: the model is short by a (dt s + s^2) / 2
    np.testing.assert_allclose(err[:, 0], a * (INTERVAL * s + s**2) / 2, atol=1e-4)
    np.testing.assert_allclose(err[:, 1:], 0.0, atol=1e-4)
    assert err[:, 0].max() == pytest.approx(a * (INTERVAL * 0.0997 + 0.0997**2) / 2, abs=1e-3)  # ~5 cm at the seam


def test_se3_exp_of_a_turning_twist_follows_the_circle_and_log_inverts_it():
    v, w, s = 12.0, 0.5, np.array([0.0, 0.05, 0.1, 1.0])
    T = se3_exp(s[:, None] * np.array([v, 0, 0, 0, 0, w]))
    np.testing.assert_allclose(T[:, 0, 3], v / w * np.sin(w * s), atol=1e-12)
    np.testing.assert_allclose(T[:, 1, 3], v / w * (1 - np.cos(w * s)), atol=1e-12)
    np.testing.assert_allclose(np.arctan2(T[:, 1, 0], T[:, 0, 0]), w * s, atol=1e-12)
    rng = np.random.default_rng(0)
    for xi in [rng.normal(size=6), 1e-7 * rng.normal(size=6), np.array([1.0, 2.0, 3.0, 0, 0, 0])]:
        np.testing.assert_allclose(se3_log(se3_exp(xi)[0]), xi, atol=1e-10)


def test_sweep_smear_of_static_geometry_is_speed_times_window_raw_and_zero_compensated():
    scan = scan_of(STRAIGHT)
    one_voxel = np.zeros(len(scan), dtype=np.int64)
    window = scan.time_s.max() - scan.time_s.min()
    smear = {
        mode: scan_smear(scan, room(), STRAIGHT, one_voxel, 1, compensation_velocity(scan, STRAIGHT, mode, INTERVAL))[0]
        for mode in ("none", "ego", "constant-velocity")
    }
    assert smear["none"] == pytest.approx(SPEED * window, rel=1e-6)
    assert smear["none"] == pytest.approx(scan_smear(scan, room(), STRAIGHT, one_voxel, 1)[0])  # None: the raw sweep
    assert smear["ego"] == pytest.approx(0.0, abs=1e-6) and smear["constant-velocity"] == pytest.approx(0.0, abs=1e-6)


def test_unknown_compensation_mode_is_named():
    scan = scan_of(STRAIGHT)
    with pytest.raises(ValueError, match="scene.compensation.*'deskew'"):
        compensated_points(scan, STRAIGHT, "deskew", INTERVAL)
