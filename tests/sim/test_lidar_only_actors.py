"""simulate_scan(only_actors=True): the returns on moving actors, bit for bit those of the full scan,
with the same random draws, for a rotating sensor with noise, bias, dropout and sub-rays."""

import numpy as np
import pytest
import trimesh

from voxbench.scenes.base import SceneBuilder, Trajectory
from voxbench.pose import make_pose
from voxbench.sim.draws import _standard_normal
from voxbench.sim.lidar import _FIELDS, simulate_scan
from voxbench.sim.sensors import LidarModel
from voxbench.tasks import ground_quad


def box_scene():
    builder = SceneBuilder("box")
    builder.add(ground_quad(-1.7, 30.0), "ground", instance=0)
    builder.add(trimesh.creation.box((2.0, 2.0, 3.0), transform=make_pose(translation=(-8.0, 3.0, -0.2))), "building")
    times = np.array([-1.0, 2.0])
    traj = Trajectory(times, [make_pose(translation=(6.0 + 4.0 * t, 2.0 * t, -0.7)) for t in times])
    builder.add_actor(trimesh.creation.box((1.5, 1.0, 2.0)), traj, "car", name="car")
    return builder.build()


def sensor(**changes):
    base = LidarModel(
        elevations_rad=np.deg2rad(np.linspace(-20, 5, 24)),
        columns_per_turn=720,
        rotation_hz=10.0,
        range_noise_m=0.02,
        range_noise_per_m=0.001,
        range_noise_incidence_m=0.01,
        range_bias_m=np.linspace(-0.01, 0.01, 24),
        dropout_prob=0.05,
        dropout_range_coef=0.1,
        dropout_incidence_coef=0.2,
    )
    return base.replace(**changes)


@pytest.mark.parametrize(
    "changes, threads",
    [
        ({}, 1),
        ({}, 2),
        ({"subrays": 3, "beam_divergence_rad": 0.003}, 1),
        ({"dropout_prob": 0.0, "dropout_range_coef": 0.0, "dropout_incidence_coef": 0.0, "global_shutter": True}, 1),
    ],
)
def test_only_actors_keeps_the_actor_returns_of_the_full_scan_bit_for_bit(changes, threads):
    scene, lidar = box_scene(), sensor(**changes)
    sensor_path = Trajectory(np.array([0.0, 1.0]), [make_pose(), make_pose(translation=(5.0, 0.0, 0.0))])
    rng_full, rng_part = np.random.default_rng(3), np.random.default_rng(3)
    full = simulate_scan(scene, lidar, sensor_path, 0.1, rng_full, threads=threads)
    part = simulate_scan(scene, lidar, sensor_path, 0.1, rng_part, threads=threads, only_actors=True)
    on = full.actor >= 0
    assert 50 < on.sum() < len(full) / 4  # the car is hit, and the static scene takes most returns
    assert len(part) == on.sum() and np.all(part.actor == 0)
    for name in _FIELDS:
        np.testing.assert_array_equal(getattr(part, name), getattr(full, name)[on], err_msg=name)
    np.testing.assert_array_equal(part.no_return, full.no_return)
    assert rng_full.bit_generator.state == rng_part.bit_generator.state


def test_standard_normal_at_some_indices_equals_the_full_draw_there():
    for n in (1, 2, 7, 1000):
        full = _standard_normal(np.random.default_rng(n), n)
        at = np.array(sorted({0, n - 1, n // 2, (n + 1) // 2 - 1}), dtype=np.int64)
        np.testing.assert_array_equal(_standard_normal(np.random.default_rng(n), n, at=at), full[at])
