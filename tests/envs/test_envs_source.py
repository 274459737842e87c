"""Tests of voxbench/envs/_source.py: geometric bounds of voxels and the dataset-backed task source."""

import pickle

import numpy as np
import pytest

from voxbench.envs._source import DatasetTasks, round_up, voxel_extent_m, voxel_far_range_m


def test_box_extent_is_the_largest_edge():
    lo = np.array([[0.0, 0.0, 0.0], [-1.0, 2.0, 3.0]])
    hi = np.array([[2.0, 1.0, 0.5], [1.0, 2.5, 6.0]])
    np.testing.assert_allclose(voxel_extent_m(lo, hi, "cartesian"), [2.0, 3.0])
    np.testing.assert_allclose(voxel_extent_m(lo, hi, "object-box"), [2.0, 3.0])


def test_spherical_extent_is_radial_span_plus_outer_arcs():
    # range 10..12 m, azimuth span 0.1 rad, elevation span 0.05 rad: 2 + 12 * 0.15 = 3.8 m
    lo, hi = np.array([[10.0, 0.3, -0.1]]), np.array([[12.0, 0.4, -0.05]])
    np.testing.assert_allclose(voxel_extent_m(lo, hi, "spherical"), [3.8])
    np.testing.assert_allclose(voxel_far_range_m(lo, hi, "spherical"), [12.0])


def test_spherical_extent_bounds_every_pair_of_points():
    rng = np.random.default_rng(0)
    lo, hi = np.array([[5.0, -0.2, -0.3]]), np.array([[9.0, 0.3, 0.1]])
    s = lo + (hi - lo) * rng.random((2000, 3))
    xyz = np.stack(
        [
            s[:, 0] * np.cos(s[:, 2]) * np.cos(s[:, 1]),
            s[:, 0] * np.cos(s[:, 2]) * np.sin(s[:, 1]),
            s[:, 0] * np.sin(s[:, 2]),
        ],
        axis=1,
    )
    worst = np.max(np.abs(xyz[:1000] - xyz[1000:]))
    assert worst <= voxel_extent_m(lo, hi, "spherical")[0]
    assert np.max(np.linalg.norm(xyz, axis=1)) <= voxel_far_range_m(lo, hi, "spherical")[0] + 1e-12


def test_box_far_range_is_the_far_corner():
    lo, hi = np.array([[-4.0, 1.0, 0.0]]), np.array([[-2.0, 3.0, 0.0]])
    np.testing.assert_allclose(voxel_far_range_m(lo, hi, "cartesian"), [5.0])


def test_round_up_to_tenth_with_margin():
    assert round_up(1.0) == pytest.approx(1.1)  # 1.01 -> 1.1
    assert round_up(0.95) == pytest.approx(1.0)  # 0.9595 -> 1.0
    assert round_up(0.0) == pytest.approx(0.1)


def test_dataset_tasks_read_in_any_order_and_pickle(scene_dataset):
    src = DatasetTasks(scene_dataset, "test")
    every = src.column(["voxel", "d2d_full"])
    rows = src.read([3, 0, 3], ["voxel", "d2d_full"])
    np.testing.assert_array_equal(rows["d2d_full"], every["d2d_full"][[3, 0, 3]])
    clone = pickle.loads(pickle.dumps(src))
    np.testing.assert_array_equal(clone.read([1], ["d2d_full"])["d2d_full"], every["d2d_full"][[1]])
    src.close()
    src.close()


def test_dataset_tasks_name_the_missing_split(scene_dataset):
    with pytest.raises(ValueError, match="no split 'train'"):
        DatasetTasks(scene_dataset, "train")


def test_geometry_bounds_cover_points_and_centres(scene_dataset):
    src = DatasetTasks(scene_dataset, "test")
    geo = src.geometry_bounds()
    cols = src.column(["points_ref", "points_new", "d2d_full", "mean_ref"])
    assert np.max(np.abs(cols["points_ref"])) <= geo["extent_m"]
    assert np.max(np.abs(cols["points_new"])) <= geo["extent_m"]
    assert np.max(np.abs(cols["d2d_full"])) <= geo["extent_m"]
    assert np.max(np.linalg.norm(cols["mean_ref"], axis=1)) <= geo["range_m"]
