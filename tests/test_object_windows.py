"""The object families cast only the beams that can see the object: the window loses none of its returns.

Checked against the full sweep (every beam cast) for random procedural objects moving fast past a
rotating and a global-shutter sensor, and the window geometry checked by hand."""

import math

import numpy as np
import pytest

from voxbench.recipes import load_recipe
from voxbench.scenes.base import LinearMotion
from voxbench.sim.lidar import _FIELDS, beams_facing_box, simulate_scan
from voxbench.sim.sensors import LidarModel
from voxbench.tasks import draw_object, ground_quad, object_scene, unit_rng
from pathlib import Path

RECIPE = load_recipe(Path(__file__).resolve().parents[1] / "generators" / "modelnet40-lidar-mini.toml")


@pytest.mark.parametrize("shutter", [True, False])
def test_the_beam_window_of_a_moving_object_keeps_every_return_of_the_full_sweep(shutter):
    sensor = LidarModel.preset("paper-matlab", noise_draws="per-beam", global_shutter=shutter, columns_per_turn=900)
    seen = 0
    for index in range(12):
        rng = unit_rng(RECIPE, "train", index)
        mesh, _ = draw_object(RECIPE, "train", rng)
        v = np.asarray(mesh.vertices)
        azimuth = rng.uniform(-np.pi, np.pi) if index else np.pi  # task 0 straddles the sweep's seam
        base = np.array([6.0 * np.cos(azimuth), 6.0 * np.sin(azimuth), -sensor.mount_height_m - v[:, 2].min()])
        velocity = rng.standard_normal(3) * [12.0, 12.0, 0.3]
        obj = LinearMotion(base, velocity, -1.0, 2.0)
        still = LinearMotion(np.zeros(3), np.zeros(3), -1.0, 2.0)
        scene = object_scene(ground_quad(-sensor.mount_height_m, 30.0), mesh, obj)
        lo, hi = v.min(axis=0) + base, v.max(axis=0) + base
        ends = (velocity * 0.05, velocity * (0.05 + sensor.firing_window_s))
        columns, lasers = beams_facing_box(sensor, lo + np.minimum(*ends) - 1e-3, hi + np.maximum(*ends) + 1e-3)
        full = simulate_scan(scene, sensor, still, 0.05, np.random.default_rng(index), only_actors=True)
        part = simulate_scan(
            scene, sensor, still, 0.05, np.random.default_rng(index), columns=columns, lasers=lasers, only_actors=True
        )
        assert len(full) > 0
        for name in _FIELDS:
            np.testing.assert_array_equal(getattr(part, name), getattr(full, name), err_msg=f"task {index}: {name}")
        seen += len(full)
        if index == 0:
            assert columns[1] < columns[0]  # the window wraps around the seam
    assert seen > 2000


def test_beams_facing_box_by_hand():
    sensor = LidarModel(elevations_rad=np.deg2rad([20.0, 10.0, 0.0, -10.0, -20.0]), columns_per_turn=360)
    # a box 10 m ahead, 2 m wide, from 1 m below to 1 m above the sensor
    columns, lasers = beams_facing_box(sensor, (10.0, -1.0, -1.0), (12.0, 1.0, 1.0))
    np.testing.assert_array_equal(lasers, [2])  # elevations within +-atan(1 / 10) = +-5.7 degrees
    az = sensor.column_azimuths_rad()
    fired = np.zeros(360, bool)
    fired[columns[0] : columns[1]] = True
    # every column within atan(1 / 10) of straight ahead is fired, and none beyond that plus the margin
    inside = np.abs(np.angle(np.exp(1j * az))) <= math.atan(1 / 10)
    assert fired[inside].all()
    assert np.abs(np.angle(np.exp(1j * az[fired]))).max() <= math.atan(1 / 10) + 2 * math.pi / 360 + 1e-9
    # a box above: its lowest elevation is at its far corner
    _, lasers = beams_facing_box(sensor, (3.0, -1.0, 1.0), (4.0, 1.0, 2.0))
    low = math.degrees(math.atan2(1.0, math.hypot(4.0, 1.0)))
    high = math.degrees(math.atan2(2.0, 3.0))
    np.testing.assert_array_equal(lasers, [i for i, e in enumerate([20, 10, 0, -10, -20]) if low <= e <= high])
    # the sensor inside the footprint: everything
    assert beams_facing_box(sensor, (-1.0, -1.0, -3.0), (1.0, 1.0, 3.0)) == (None, None)


def test_linear_motion_is_exact_and_held_outside_its_span():
    traj = LinearMotion([1.0, 2.0, 3.0], [0.5, -1.0, 0.0], -1.0, 2.0)
    poses = traj.pose_at([-5.0, -1.0, 0.0, 1.5, 9.0])
    np.testing.assert_array_equal(
        poses[:, :3, 3], [[0.5, 3.0, 3.0], [0.5, 3.0, 3.0], [1, 2, 3], [1.75, 0.5, 3], [2, 0, 3]]
    )
    np.testing.assert_array_equal(poses[:, :3, :3], np.broadcast_to(np.eye(3), (5, 3, 3)))
    np.testing.assert_array_equal(traj.positions_at([1.5]), poses[3:4, :3, 3])
    np.testing.assert_allclose(traj.velocity_at([0.5]), [[0.5, -1.0, 0.0]], atol=1e-9)
    with pytest.raises(ValueError, match="LinearMotion"):
        LinearMotion([0, 0, np.nan], [0, 0, 0], 0.0, 1.0)
    with pytest.raises(ValueError, match="LinearMotion"):
        LinearMotion([0, 0, 0], [0, 0, 0], 1.0, 1.0)
