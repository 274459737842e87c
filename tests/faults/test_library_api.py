"""The library's boundaries: NaN or infinite meshes, trajectories and times, and voxel statistics, named errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from voxbench.scenes.base import SceneBuilder, Trajectory
from voxbench.pose import make_pose
from voxbench.sim.lidar import simulate_scan
from voxbench.sim.sensors import LidarModel
from voxbench.voxels import CartesianGrid, SphericalGrid, voxel_statistics


def _quad(z=-1.7, half=20.0) -> trimesh.Trimesh:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return trimesh.Trimesh(v, np.array([[0, 1, 2], [0, 2, 3]]), process=False)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_mesh_with_a_non_finite_vertex_is_refused_naming_it(bad):
    mesh = _quad()
    mesh.vertices[2, 1] = bad
    builder = SceneBuilder("faulty")
    with pytest.raises(
        ValueError, match=r"SceneBuilder 'faulty': add\(semantic='ground'\): mesh vertex 2 is not finite"
    ):
        builder.add(mesh, "ground")
    with pytest.raises(ValueError, match=r"add_actor\(name='car'\): mesh vertex 2 is not finite \(.*1 of 4 vertices\)"):
        builder.add_actor(mesh, Trajectory.static(np.eye(4)), "ground", name="car")


def test_a_trajectory_with_a_nan_or_non_rigid_pose_or_time_is_refused_naming_it():
    good = [make_pose(translation=[0, 0, 0]), make_pose(translation=[1, 0, 0])]
    nan = [good[0], good[1].copy()]
    nan[1][0, 3] = np.nan
    with pytest.raises(ValueError, match=r"Trajectory poses\[1\] is not finite"):
        Trajectory([0.0, 1.0], nan)
    scaled = [good[0], good[1].copy()]
    scaled[1][:3, :3] *= 2.0
    with pytest.raises(ValueError, match=r"Trajectory poses\[1\] is not a rigid pose \(\|R\^T R - I\| = 3"):
        Trajectory([0.0, 1.0], scaled)
    mirrored = [np.diag([1.0, 1.0, -1.0, 1.0]), good[1]]
    with pytest.raises(ValueError, match=r"poses\[0\] is not a rigid pose .*det R = -1"):
        Trajectory([0.0, 1.0], mirrored)
    with pytest.raises(ValueError, match=r"Trajectory times must be finite seconds, got \[nan\]"):
        Trajectory([0.0, np.nan], good)
    assert Trajectory([0.0, 1.0], good).pose_at([0.5])[0][0, 3] == pytest.approx(0.5)


@pytest.mark.parametrize("t0", [np.nan, np.inf, "0.1", None])
def test_simulate_scan_refuses_a_non_finite_start_time(t0):
    builder = SceneBuilder("plane")
    builder.add(_quad(), "ground", instance=0)
    scene = builder.build()
    sensor = LidarModel.preset("vlp16")
    with pytest.raises(ValueError, match=r"simulate_scan: t0 must be a finite sweep start time in seconds, got"):
        simulate_scan(scene, sensor, Trajectory.static(np.eye(4)), t0, np.random.default_rng(0))
    scan = simulate_scan(scene, sensor, Trajectory.static(np.eye(4)), 0.0, np.random.default_rng(0))
    assert np.isfinite(scan.time_s).all() and len(scan.points) > 0


def test_a_one_point_voxel_has_a_nan_covariance_and_a_two_point_one_the_sample_covariance():
    points = np.array([[0.5, 0.5, 0.5], [1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    stats = voxel_statistics(points, np.array([0, 1, 1]), 3)
    assert stats.count.tolist() == [1, 2, 0]
    np.testing.assert_array_equal(stats.mean[0], points[0])
    assert np.isnan(stats.cov[0]).all() and np.isnan(stats.mean[2]).all()
    np.testing.assert_allclose(stats.cov[1], np.diag([2.0, 0.0, 0.0]))  # ((1-2)^2 + (3-2)^2) / (2 - 1)


@pytest.mark.parametrize(
    "grid",
    [CartesianGrid(edge_m=2.0, min_points=3), SphericalGrid(fid=12, elevation_span_rad=(-0.5, 0.5), min_points=3)],
    ids=["cartesian", "spherical"],
)
def test_both_grids_refuse_nan_keyframe_points_and_place_nan_new_points_in_no_voxel(grid):
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(5.0, 5.9, 40), rng.uniform(0.1, 0.9, 40), rng.uniform(0.1, 0.9, 40)]
    vox = grid.fit(points)
    assert vox.n_voxels >= 1
    bad = points.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"points: row 7 \(.*\) is not finite"):
        grid.fit(bad)
    assert vox.assign(bad)[7] == -1 and (vox.assign(bad)[:7] >= 0).all()
    with pytest.raises(ValueError, match=r"points: row 7 .* is not finite \(1 such rows\)"):
        voxel_statistics(bad, np.zeros(len(bad), np.int64), 1)
    assert np.isfinite(voxel_statistics(bad, vox.assign(bad), vox.n_voxels).mean).all()  # the -1 row is left out
