"""noise_draws="per-beam": each beam's draws are its own, so a scan fired over a window of columns and
lasers is the full scan there, bit for bit, whatever the threads, the sub-rays or what other beams hit."""

import numpy as np
import pytest
import trimesh

from voxbench.scenes.base import SceneBuilder, Trajectory
from voxbench.pose import make_pose
from voxbench.sim.draws import _beam_normal, _beam_uniforms
from voxbench.sim.lidar import _FIELDS, lasers_facing, simulate_scan
from voxbench.sim.sensors import LidarModel
from voxbench.tasks import ground_quad
from tests.sim.test_lidar_only_actors import box_scene, sensor

PATH = Trajectory(np.array([0.0, 1.0]), [make_pose(), make_pose(translation=(5.0, 0.0, 0.0))])


def window(scan, cols, lasers):
    """The returns of a scan in a window of columns and lasers (a boolean over its returns)."""
    return (scan.column >= cols[0]) & (scan.column < cols[1]) & np.isin(scan.ring, lasers)


@pytest.mark.parametrize(
    "changes, threads",
    [
        ({}, 1),
        ({}, 2),
        ({"subrays": 3, "beam_divergence_rad": 0.003}, 1),
        ({"global_shutter": True, "dropout_prob": 0.0, "dropout_range_coef": 0.0, "dropout_incidence_coef": 0.0}, 1),
    ],
)
def test_a_window_of_beams_returns_the_full_scans_returns_there_bit_for_bit(changes, threads):
    scene, lidar = box_scene(), sensor(noise_draws="per-beam", **changes)
    cols, lasers = (200, 355), np.array([2, 3, 4, 9, 10, 17])  # the car: columns 343-364
    full = simulate_scan(scene, lidar, PATH, 0.1, np.random.default_rng(5), threads=threads)
    part = simulate_scan(
        scene, lidar, PATH, 0.1, np.random.default_rng(5), threads=threads, columns=cols, lasers=lasers
    )
    inside = window(full, cols, lasers)
    assert 300 < inside.sum() < len(full) / 4
    assert len(part) == inside.sum()
    for name in _FIELDS:
        np.testing.assert_array_equal(getattr(part, name), getattr(full, name)[inside], err_msg=name)
    fired = np.zeros_like(full.no_return)
    fired[lasers, cols[0] : cols[1]] = True
    np.testing.assert_array_equal(part.no_return[fired], full.no_return[fired])
    assert part.no_return[~fired].all()  # beams not fired give no return
    np.testing.assert_array_equal(part.pose, full.pose)
    # and the window with only the actor's returns
    actors = simulate_scan(
        scene, lidar, PATH, 0.1, np.random.default_rng(5), columns=cols, lasers=lasers, only_actors=True
    )
    on = inside & (full.actor >= 0)
    assert on.sum() > 20
    for name in _FIELDS:
        np.testing.assert_array_equal(getattr(actors, name), getattr(full, name)[on], err_msg=name)


def test_a_beams_noise_does_not_depend_on_what_other_beams_hit():
    """Common random numbers: a building added far from a beam leaves that beam's range unchanged."""
    lidar = sensor(noise_draws="per-beam", dropout_prob=0.0, dropout_range_coef=0.0, dropout_incidence_coef=0.0)
    scenes = []
    for extra in (False, True):
        builder = SceneBuilder("crn")
        builder.add(ground_quad(-1.7, 30.0), "ground", instance=0)
        if extra:
            builder.add(
                trimesh.creation.box((2.0, 2.0, 3.0), transform=make_pose(translation=(-8.0, 3.0, -0.2))), "building"
            )
        scenes.append(builder.build())
    a, b = (simulate_scan(s, lidar, PATH, 0.0, np.random.default_rng(1)) for s in scenes)
    beam_a, beam_b = a.column * lidar.n_lasers + a.ring, b.column * lidar.n_lasers + b.ring
    both, ia, ib = np.intersect1d(beam_a, beam_b, return_indices=True)
    same_surface = a.triangle[ia] == b.triangle[ib]  # ground hit in both scenes
    assert same_surface.sum() > 1000 and len(a) != len(b)
    np.testing.assert_array_equal(a.range_m[ia][same_surface], b.range_m[ib][same_surface])
    # the per-return scheme does not have this property (the draws shift with the returns before)
    pr = sensor(dropout_prob=0.0, dropout_range_coef=0.0, dropout_incidence_coef=0.0)
    c, d = (simulate_scan(s, pr, PATH, 0.0, np.random.default_rng(1)) for s in scenes)
    _, ic, id_ = np.intersect1d(c.column * pr.n_lasers + c.ring, d.column * pr.n_lasers + d.ring, return_indices=True)
    assert (c.range_m[ic] != d.range_m[id_]).mean() > 0.5


def test_beam_draws_are_uniform_and_normal_by_hand_checks():
    beams = np.arange(200_000)
    u = _beam_uniforms(12345, beams, 0)
    assert u.dtype == np.float32 and u.min() >= 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.003 and abs(u.var() - 1 / 12) < 0.001
    assert abs(np.corrcoef(u, _beam_uniforms(12345, beams, 1))[0, 1]) < 0.01  # streams independent
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01  # neighbouring beams independent
    assert not np.array_equal(u, _beam_uniforms(12346, beams, 0))  # the key matters
    z = _beam_normal(7, beams)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs(np.mean(np.abs(z) > 1.96) - 0.05) < 0.003
    # a beam's draw is the same alone or among others
    np.testing.assert_array_equal(_beam_normal(7, beams[[5, 77, 199_999]]), z[[5, 77, 199_999]])


def test_lasers_window_needs_per_beam_draws_and_valid_indices():
    scene = box_scene()
    with pytest.raises(ValueError, match="per-beam"):
        simulate_scan(scene, sensor(), PATH, 0.0, np.random.default_rng(0), lasers=[1, 2])
    for bad in ([], [24], [-1], [[1, 2]], [1.5]):
        with pytest.raises(ValueError, match="lasers"):
            simulate_scan(scene, sensor(noise_draws="per-beam"), PATH, 0.0, np.random.default_rng(0), lasers=bad)
    with pytest.raises(ValueError, match="noise_draws"):
        sensor(noise_draws="per-ray")


def test_lasers_facing_selects_by_elevation_with_the_divergence_margin():
    lidar = LidarModel(elevations_rad=np.deg2rad([5.0, 0.0, -5.0, -10.0]), columns_per_turn=10)
    np.testing.assert_array_equal(lasers_facing(lidar, np.deg2rad(-6.0), np.deg2rad(1.0)), [1, 2])
    wide = lidar.replace(beam_divergence_rad=np.deg2rad(4.0))  # +-2 degrees
    np.testing.assert_array_equal(lasers_facing(wide, np.deg2rad(-6.0), np.deg2rad(3.5)), [0, 1, 2])
    assert len(lasers_facing(lidar, 0.5, 0.6)) == 0
