"""Tests of the drive trajectories: the speed, yaw, height and scan times are what was asked."""

import numpy as np
import pytest

from voxbench.scenes.trajectories import drive_along, path_height_fn, scan_times, speed_profile


def straight(angle, length=200.0, n=50):
    s = np.linspace(0, length, n)
    return np.c_[s * np.cos(angle), s * np.sin(angle)]


def interior(traj, margin=0.05):
    return np.linspace(traj.times[0] + margin, traj.times[-1] - margin, 200)


@pytest.mark.parametrize("angle", [0.0, 0.7, -2.5])
def test_constant_speed_on_a_straight_road_holds_speed_heading_and_mount_height(angle):
    traj = drive_along(straight(angle), 12.0, 5.0, mount_height_m=1.73)
    assert traj.times[0] == 0 and traj.times[-1] == pytest.approx(5.0) and np.allclose(np.diff(traj.times), 0.01)
    t = interior(traj)
    speed = np.linalg.norm(traj.velocity_at(t), axis=1)
    assert np.allclose(speed, 12.0, atol=1e-6)
    poses = traj.pose_at(t)
    yaw = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
    assert np.allclose(yaw, angle, atol=1e-9)
    assert np.allclose(poses[:, 2, 3], 1.73) and np.allclose(poses[:, :3, 2], [0, 0, 1])  # z up
    # 12 m/s for 5 s from the start: 60 m along the road
    assert np.linalg.norm(traj.poses[-1, :2, 3] - traj.poses[0, :2, 3]) == pytest.approx(60.0, abs=1e-6)


def test_circle_yaw_is_the_tangent_and_turns_at_v_over_r():
    r, v = 60.0, 8.0
    a = np.linspace(-np.pi / 2, np.pi, 400)
    path = np.c_[r * np.cos(a), r * np.sin(a)]  # counter-clockwise from (0, -r)
    traj = drive_along(path, v, 10.0, smoothing_m=2.0, start_s=15.0)  # past the smoothed end
    t = interior(traj, 0.5)
    poses = traj.pose_at(t)
    yaw = np.unwrap(np.arctan2(poses[:, 1, 0], poses[:, 0, 0]))
    pos = poses[:, :2, 3]
    tangent_heading = np.arctan2(pos[:, 1], pos[:, 0]) + np.pi / 2
    assert np.allclose(np.angle(np.exp(1j * (yaw - tangent_heading))), 0, atol=2e-3)
    yaw_rate = np.gradient(yaw, t)
    assert np.allclose(yaw_rate, v / r, rtol=0.01)
    assert np.allclose(np.linalg.norm(traj.velocity_at(t), axis=1), v, rtol=1e-3)


def test_random_profile_stays_in_range_and_varies_smoothly():
    rng = np.random.default_rng(3)
    traj = drive_along(straight(0.0, 1000.0), (11.0, 22.0), 30.0, rng=rng)
    t = interior(traj)
    speed = np.linalg.norm(traj.velocity_at(t), axis=1)
    assert speed.min() >= 11.0 - 1e-6 and speed.max() <= 22.0 + 1e-6
    assert np.ptp(speed) > 2.0  # it really varies
    accel = np.gradient(speed, t)
    assert np.abs(accel).max() < 5.0  # m/s^2: smooth, car-like
    again = drive_along(straight(0.0, 1000.0), (11.0, 22.0), 30.0, rng=np.random.default_rng(3))
    assert np.array_equal(again.poses, traj.poses)


def test_callable_speed_profile_and_lane_offset():
    traj = drive_along(straight(0.0), lambda t: 2.0 + t, 4.0, lateral_offset_m=-1.75)
    t = np.array([1.0, 2.0, 3.0])
    assert np.allclose(np.linalg.norm(traj.velocity_at(t), axis=1), 2.0 + t, atol=1e-3)
    assert np.allclose(traj.pose_at(t)[:, 1, 3], -1.75)  # right of the centre line
    # distance = 2 t + t^2 / 2 -> 16 m after 4 s
    assert traj.poses[-1, 0, 3] == pytest.approx(16.0, abs=1e-9)


def test_ground_height_and_slope_set_height_and_pitch():
    slope = 0.05
    traj = drive_along(straight(0.0), 10.0, 3.0, ground_height_fn=lambda xy: slope * xy[:, 0])
    p = traj.poses[150]
    assert p[2, 3] == pytest.approx(slope * p[0, 3] + 1.73)
    assert np.arctan2(p[2, 0], p[0, 0]) == pytest.approx(np.arctan(slope))  # nose up uphill
    h = path_height_fn(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), np.array([0.0, 1.0, 3.0]))
    assert np.allclose(h(np.array([[5.0, 2.0], [12.0, 5.0], [-3.0, 0.0]])), [0.5, 2.0, 0.0])


def test_too_short_path_and_bad_profiles_are_refused():
    with pytest.raises(ValueError, match="path is 50.0 m long"):
        drive_along(straight(0.0, 50.0), 20.0, 5.0)
    with pytest.raises(ValueError, match="needs an rng"):
        speed_profile((3.0, 7.0), np.arange(3.0))
    with pytest.raises(ValueError, match=">= 0"):
        speed_profile(-1.0, np.arange(3.0))


def test_scan_times_are_sweep_starts_that_fit():
    traj = drive_along(straight(0.0), 5.0, 1.0)
    t = scan_times(traj, 10.0)
    assert np.allclose(t, np.arange(10) / 10)  # the 10th sweep starts at 0.9 and ends at 1.0
    assert np.allclose(scan_times(traj, 10.0, n=3), [0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match="holds 10 sweeps"):
        scan_times(traj, 10.0, n=11)
