"""Tests of voxbench.sim.raycast: exact first hits, misses, threads, actors, caching."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from voxbench import exact
from voxbench.scenes.base import SEMANTIC_ID, SceneBuilder, Trajectory
from voxbench.pose import make_pose
from voxbench.sim.raycast import RayCaster, SceneRaycaster


def box_at(extents, centre):
    m = trimesh.creation.box(extents)
    m.apply_translation(centre)
    return m


def test_ray_at_a_plane_returns_the_exact_range_and_normal():
    plane = box_at((0.1, 100, 100), (10.05, 0, 0))  # its near face is the plane x = 10
    caster = RayCaster(plane)
    angles = np.deg2rad([0.0, 20.0, -35.0, 60.0])
    d = np.stack([np.cos(angles), np.sin(angles), np.zeros(4)], axis=1)
    hits = caster.cast(np.zeros((4, 3)), d)
    np.testing.assert_allclose(hits.distance, 10.0 / np.cos(angles), rtol=1e-6)
    np.testing.assert_allclose(hits.normal, [[-1, 0, 0]] * 4, atol=1e-6)
    assert hits.hit.all() and hits.distance.dtype == np.float64 and hits.triangle.dtype == np.int64
    assert hits.barycentric.shape == (4, 2)


def test_unnormalised_directions_give_metric_distances_and_max_distance_cuts():
    caster = RayCaster(box_at((2, 2, 2), (0, 0, 0)))
    hits = caster.cast([[-5.0, 0, 0], [0, 0, 9]], [[3.0, 0, 0], [0, 0, -0.5]])
    np.testing.assert_allclose(hits.distance, [4.0, 8.0], rtol=1e-6)
    np.testing.assert_allclose(hits.normal, [[-1, 0, 0], [0, 0, 1]], atol=1e-6)
    short = caster.cast([[-5.0, 0, 0]], [[1.0, 0, 0]], max_distance=3.5)
    assert np.isinf(short.distance[0]) and short.triangle[0] == -1


def test_misses_are_inf_with_triangle_minus_one():
    caster = RayCaster(box_at((1, 1, 1), (5, 0, 0)))
    hits = caster.cast([[0.0, 0, 0], [0, 0, 0]], [[-1.0, 0, 0], [1, 0, 0]])
    assert np.isinf(hits.distance[0]) and hits.triangle[0] == -1 and not hits.hit[0]
    np.testing.assert_array_equal(hits.normal[0], 0.0)
    assert hits.distance[1] == pytest.approx(4.5, rel=1e-6)


def test_threads_split_the_rays_without_changing_the_hits():
    rng = np.random.default_rng(0)
    caster = RayCaster(trimesh.creation.icosphere(subdivisions=3, radius=2.0))
    o = rng.uniform(-5, 5, (40000, 3))
    d = rng.normal(size=(40000, 3))
    one, two = caster.cast(o, d, threads=1), caster.cast(o, d, threads=2)
    np.testing.assert_array_equal(one.distance, two.distance)
    np.testing.assert_array_equal(one.triangle, two.triangle)
    assert 0 < one.hit.mean() < 1


def test_bad_rays_raise_clear_errors():
    caster = RayCaster(box_at((1, 1, 1), (0, 0, 0)))
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        caster.cast(np.zeros((3, 2)), np.ones((3, 2)))
    with pytest.raises(ValueError, match="non-zero"):
        caster.cast(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="threads"):
        caster.cast(np.zeros((1, 3)), np.ones((1, 3)), threads=0)


def test_cos_incidence_from_the_mesh_normals_matches_the_geometry():
    caster = RayCaster(box_at((0.1, 100, 100), (10.05, 0, 0)))
    ang = np.deg2rad([0.0, 30.0, 70.0])
    d = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=1).astype(np.float32)
    res = caster.run(np.zeros((3, 3), np.float32), d)
    np.testing.assert_allclose(caster.cos_incidence(d, res["primID"]), np.cos(ang), atol=1e-6)


def moving_box_scene():
    """A wall at x = 20 and a 2 m cube (car) crossing y = -5 .. 5 at x = 10 between t = 0 and 1 s."""
    b = SceneBuilder("crossing")
    b.add(box_at((1, 100, 100), (20.5, 0, 0)), "building")
    traj = Trajectory([0.0, 1.0], [make_pose(translation=(10, -5, 0)), make_pose(translation=(10, 5, 0))])
    b.add_actor(trimesh.creation.box((2, 2, 2)), traj, "car", name="car")
    return b.build()


def test_actors_are_hit_where_their_trajectory_puts_them_at_each_rays_time():
    scene = moving_box_scene()
    caster = SceneRaycaster(scene)
    o = np.zeros((3, 3))
    d = np.tile([1.0, 0.0, 0.0], (3, 1))
    hits = caster.cast(o, d, times=[0.0, 0.5, 1.0])  # the cube is in front of the sensor at 0.5 s only
    np.testing.assert_allclose(hits.distance, [20.0, 9.0, 20.0], rtol=1e-6)
    np.testing.assert_array_equal(hits.actor, [-1, 0, -1])
    assert hits.semantic[1] == SEMANTIC_ID["car"] and hits.instance[1] == scene.actors[0].instance_id
    assert hits.semantic[0] == SEMANTIC_ID["building"] and hits.instance[0] == scene.triangle_instance[0]
    np.testing.assert_allclose(hits.normal[1], [-1, 0, 0], atol=1e-6)
    # at 0.25 s the cube is centred at y = -2.5: a ray at it hits its face x = 9
    t = np.array([0.25])
    hit = caster.cast([[0.0, 0, 0]], [[9.0, -2.5, 0.0]], times=t)
    assert hit.actor[0] == 0 and hit.distance[0] == pytest.approx(np.hypot(9.0, 2.5), rel=1e-6)


def test_trace_columns_culls_actors_without_losing_hits():
    scene = moving_box_scene()
    caster = SceneRaycaster(scene)
    n, r = 360, 5
    az = -np.deg2rad(np.arange(n))  # clockwise
    el = np.deg2rad(np.linspace(4, -4, r))
    d = np.stack(
        [np.cos(el) * np.cos(az)[:, None], np.cos(el) * np.sin(az)[:, None], np.broadcast_to(np.sin(el), (n, r))],
        axis=-1,
    ).astype(np.float32)
    times = np.linspace(0.0, 1.0, n)
    poses = np.tile(make_pose(translation=(0, 0, 0.2)), (n, 1, 1))
    tr = caster.trace_columns(d, poses, times, az, 1e-6, 100.0)
    brute = caster.cast(
        np.repeat(poses[:, :3, 3], r, axis=0), d.reshape(-1, 3), np.repeat(times, r), max_distance=100.0
    )
    hit = brute.triangle >= 0
    np.testing.assert_array_equal(tr.triangle >= 0, hit)
    np.testing.assert_allclose(tr.distance[hit], brute.distance[hit], rtol=1e-5)
    np.testing.assert_array_equal(
        np.where(hit, tr.actor if tr.actor is not None else -1, -1), np.where(hit, brute.actor, -1)
    )
    assert (brute.actor == 0).sum() > 0


def test_column_rays_equal_the_numpy_products_bit_for_bit():
    rng = np.random.default_rng(4)
    n, r = 50, 7
    d = rng.normal(size=(n, r, 3)).astype(np.float32)
    poses = np.stack(
        [make_pose(Rotation.random(random_state=i).as_matrix(), rng.normal(size=3) * 50) for i in range(n)]
    )
    for sensor_dirs in (d, d[:, ::2]):  # and a strided window of the rays
        origins, dirs = SceneRaycaster.column_rays(sensor_dirs, poses)
        rot_t = np.transpose(poses[:, :3, :3], (0, 2, 1)).astype(np.float32)
        want = exact.matmul(sensor_dirs, rot_t).reshape(-1, 3)
        assert dirs.dtype == origins.dtype == np.float32 and dirs.flags.c_contiguous and origins.flags.c_contiguous
        np.testing.assert_array_equal(dirs, want)
        np.testing.assert_array_equal(
            origins, np.repeat(poses[:, :3, 3].astype(np.float32), sensor_dirs.shape[1], axis=0)
        )


def test_for_scene_builds_once_and_caches_on_the_scene():
    scene = moving_box_scene()
    a = SceneRaycaster.for_scene(scene)
    assert SceneRaycaster.for_scene(scene) is a
    assert len(a.actor_casters) == 1 and a.static.n_triangles == len(scene.mesh.faces)
    other = moving_box_scene()
    assert SceneRaycaster.for_scene(other) is not a


def test_scenes_with_a_cached_caster_still_pickle_and_rebuild_it():
    import pickle

    scene = moving_box_scene()
    a = SceneRaycaster.for_scene(scene)
    again = pickle.loads(pickle.dumps(scene))
    b = SceneRaycaster.for_scene(again)
    assert b is not a and SceneRaycaster.for_scene(again) is b
    hits = b.cast([[0.0, 0, 0]], [[1.0, 0, 0]], times=[0.5])
    assert hits.actor[0] == 0 and hits.distance[0] == pytest.approx(9.0, rel=1e-6)
    caster = pickle.loads(pickle.dumps(a.static))
    assert caster.cast([[0.0, 0, 0]], [[1.0, 0, 0]]).distance[0] == pytest.approx(20.0, rel=1e-6)


def test_thread_count_comes_from_the_environment_when_not_given(monkeypatch):
    import pytest as _pytest

    from voxbench.sim.raycast import resolve_threads

    monkeypatch.setenv("VOXBENCH_RAY_THREADS", "1")
    assert resolve_threads(None) == 1
    assert resolve_threads(3) == 3  # an explicit count wins
    monkeypatch.setenv("VOXBENCH_RAY_THREADS", "two")
    with _pytest.raises(ValueError, match="VOXBENCH_RAY_THREADS"):
        resolve_threads(None)


def test_hit_distances_are_recomputed_from_the_triangle_in_float64():
    # a square at z = 2.5 seen from below
    quad = trimesh.Trimesh(
        vertices=[[-5, -5, 2.5], [5, -5, 2.5], [5, 5, 2.5], [-5, 5, 2.5]], faces=[[0, 1, 2], [0, 2, 3]], process=False
    )
    caster = RayCaster(quad)
    # by hand: t along the direction as given (unit or not), a miss left alone
    o = np.array([[0, 0, 0], [1, 1, 0.5], [0, 0, 0]], np.float32)
    d = np.array([[0, 0, 1], [0, 0, 2], [0, 0, 1]], np.float32)
    out = np.full(3, 7.0, np.float32)
    triangle = np.array([0, 1, -1], np.int32)
    caster.decide_hits(o, d, triangle, out, np.float32(100))
    assert out.tolist() == [2.5, 1.0, 7.0]
    assert triangle.tolist() == [0, 0, -1]  # both rays cross the shared diagonal: the lower face (test_hit_choice)
    # cast: Euclidean distances 2.5 / cos(angle), to float32 rounding
    ang = np.linspace(0.0, 1.0, 50)
    hits = caster.cast(np.zeros((50, 3)), np.stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)], axis=1))
    np.testing.assert_allclose(hits.distance, 2.5 / np.cos(ang), rtol=2e-7)
