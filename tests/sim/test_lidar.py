"""Tests of voxbench.sim.lidar.simulate_scan: exact ranges, sweep distortion, actors, noise, dropout, sub-rays."""

import math

import numpy as np
import pytest
import trimesh

from voxbench.scenes.base import SEMANTIC_ID, SceneBuilder, Trajectory
from voxbench.pose import make_pose
from voxbench.sim.lidar import Scan, column_poses, simulate_scan
from voxbench.sim.sensors import LidarModel

QUIET = dict(
    range_noise_m=0.0,
    range_noise_per_m=0.0,
    range_noise_incidence_m=0.0,
    dropout_prob=0.0,
    dropout_range_coef=0.0,
    dropout_incidence_coef=0.0,
    min_range_m=0.1,
    max_range_m=100.0,
)


def box_at(extents, centre):
    m = trimesh.creation.box(extents)
    m.apply_translation(centre)
    return m


def sensor(elev_deg=(10.0, 0.0, -10.0), columns=360, **kw):
    return LidarModel(elevations_rad=np.deg2rad(elev_deg), columns_per_turn=columns, **{**QUIET, **kw})


def wall_scene(x=10.0):
    """A wall whose near face is the plane x = ``x``, 100 m wide and tall."""
    b = SceneBuilder("wall")
    b.add(box_at((1.0, 100.0, 100.0), (x + 0.5, 0, 0)), "building")
    return b.build()


STILL = Trajectory.static(np.eye(4))


def test_scan_of_a_wall_has_exact_ranges_and_misses_are_no_returns():
    s = sensor(start_azimuth_rad=0.0)
    scan = simulate_scan(wall_scene(10.0), s, STILL, 0.0, np.random.default_rng(0), threads=1)
    assert isinstance(scan, Scan) and len(scan) > 0
    el = s.elevations_rad[scan.ring]
    az = scan.azimuth_rad.astype(np.float64)
    expect = 10.0 / (np.cos(el) * np.cos(az))
    np.testing.assert_allclose(scan.range_m, expect, rtol=2e-6)
    np.testing.assert_array_equal(scan.range_m, scan.range_true_m)
    np.testing.assert_allclose(scan.points[:, 0], 10.0, atol=5e-5)
    np.testing.assert_allclose(scan.points_deskewed, scan.points, atol=1e-5)
    np.testing.assert_allclose(np.cos(scan.incidence_rad), np.cos(el) * np.cos(az), atol=1e-5)
    # the wall spans |y| <= 50 at x = 10: beams beyond atan(5) in azimuth, or facing away, miss
    hits_wall = np.abs(s.beam_azimuths_rad().T) < math.atan(5.0) - 0.01
    misses = np.abs(s.beam_azimuths_rad().T) > math.atan(5.0) + 0.01
    assert scan.no_return.shape == (3, 360) and scan.no_return.dtype == bool
    assert not scan.no_return[hits_wall].any() and scan.no_return[misses].all()
    assert (~scan.no_return).sum() == len(scan)
    assert not scan.no_return[scan.ring, scan.column].any()
    assert np.all(scan.semantic == SEMANTIC_ID["building"]) and np.all(scan.actor == -1)


def test_scan_fields_have_their_shapes_dtypes_and_beam_tables():
    s = sensor(start_azimuth_rad=0.0, rotation_hz=20.0)
    scan = simulate_scan(wall_scene(), s, STILL, 5.0, np.random.default_rng(0))
    p = len(scan)
    dtypes = {
        "points": np.float32,
        "points_deskewed": np.float32,
        "range_m": np.float32,
        "ring": np.int16,
        "column": np.int32,
        "azimuth_rad": np.float32,
        "time_s": np.float64,
        "triangle": np.int32,
        "instance": np.int32,
        "semantic": np.int16,
        "actor": np.int32,
        "incidence_rad": np.float32,
    }
    for name, dt in dtypes.items():
        a = getattr(scan, name)
        assert a.dtype == dt, name
        assert a.shape == ((p, 3) if name.startswith("points") else (p,)), name
    np.testing.assert_allclose(scan.time_s, 5.0 + scan.column / (360 * 20.0))
    np.testing.assert_array_equal(scan.azimuth_rad, s.beam_azimuths_rad()[scan.column, scan.ring])
    assert np.all(np.diff(scan.time_s) >= 0)  # returns come in firing order
    np.testing.assert_array_equal(scan.pose, np.eye(4))
    assert scan.t0 == 5.0 and scan.sensor is s


def test_driving_toward_a_wall_displaces_it_by_speed_times_sweep_time_and_deskew_removes_it():
    v = 10.0
    traj = Trajectory([0.0, 1.0], [make_pose(translation=(0, 0, 0)), make_pose(translation=(v, 0, 0))])
    s = sensor(elev_deg=(0.0,), columns=720, start_azimuth_rad=0.0)  # the sweep's seam looks at the wall
    scan = simulate_scan(wall_scene(20.0), s, traj, 0.0, np.random.default_rng(0))
    first = scan.column == 0
    last = scan.column == s.columns_per_turn - 1
    assert first.sum() == 1 and last.sum() == 1
    sweep = (s.columns_per_turn - 1) / s.columns_per_turn * s.sweep_time_s  # first to last column
    shift = scan.points[first, 0][0] - scan.points[last, 0][0]
    assert shift == pytest.approx(v * sweep, abs=1e-4)
    # every column sees the wall where the sensor was at that column's time
    np.testing.assert_allclose(scan.points[:, 0], 20.0 - v * scan.time_s, atol=1e-4)
    np.testing.assert_allclose(scan.points_deskewed[:, 0], 20.0, atol=1e-4)
    np.testing.assert_allclose(scan.pose, traj.pose_at([0.0])[0])


def test_a_moving_actor_appears_where_its_trajectory_puts_it_at_each_columns_time():
    b = SceneBuilder("crossing")
    b.add(box_at((1, 100, 100), (30.5, 0, 0)), "building")
    speed = 40.0  # m/s across the line of sight, 4 m during the sweep
    traj = Trajectory([0.0, 0.1], [make_pose(translation=(10, -2, 0)), make_pose(translation=(10, 2, 0))])
    b.add_actor(trimesh.creation.box((2, 2, 2)), traj, "car", name="car")
    scene = b.build()
    s = sensor(elev_deg=(3.0, 0.0, -3.0), columns=1440, start_azimuth_rad=math.pi)  # at az 0 mid-sweep
    scan = simulate_scan(scene, s, STILL, 0.0, np.random.default_rng(0))
    on = scan.actor == 0
    assert on.sum() > 10
    assert np.all(scan.semantic[on] == SEMANTIC_ID["car"]) and np.all(scan.instance[on] == scene.actors[0].instance_id)
    assert np.all(scan.triangle[on] < len(scene.actors[0].mesh.faces))
    world = scan.points_deskewed[on].astype(np.float64)  # the sensor stands still at the origin
    body = traj.pose_at(scan.time_s[on])
    local = np.einsum("nji,nj->ni", body[:, :3, :3], world - body[:, :3, 3])
    np.testing.assert_allclose(np.abs(local).max(axis=1), 1.0, atol=1e-4)  # on the cube's surface then
    at_t0 = world - traj.pose_at([0.0])[0, :3, 3]
    assert np.abs(np.abs(at_t0).max(axis=1) - 1.0).max() > 0.5  # ...and not where it was at t0
    assert speed * s.sweep_time_s == pytest.approx(4.0)
    split = simulate_scan(scene, s, STILL, 0.0, np.random.default_rng(0), threads=2)  # cast in chunks
    for f in ("points", "actor", "triangle", "incidence_rad"):
        np.testing.assert_array_equal(getattr(split, f), getattr(scan, f), err_msg=f)


def test_scans_cut_in_many_blocks_equal_one_block(monkeypatch):
    from voxbench.sim import lidar

    b = SceneBuilder("room")
    b.add(box_at((1, 100, 100), (10.5, 0, 0)), "building")
    b.add(box_at((1, 100, 100), (-12.5, 0, 0)), "fence")
    b.add(box_at((100, 1, 100), (0, 8.5, 0)), "hedge")
    s = sensor(elev_deg=np.linspace(10, -10, 8), columns=720)
    one = simulate_scan(b.build(), s, STILL, 0.0, np.random.default_rng(0), threads=1)
    monkeypatch.setattr(lidar, "BLOCK_BEAMS", 64)  # 90 blocks of 8 columns
    for threads in (1, 2):
        many = simulate_scan(b.build(), s, STILL, 0.0, np.random.default_rng(0), threads=threads)
        for f in (
            "points",
            "points_deskewed",
            "range_m",
            "ring",
            "column",
            "time_s",
            "triangle",
            "instance",
            "semantic",
            "actor",
            "incidence_rad",
            "no_return",
        ):
            np.testing.assert_array_equal(getattr(many, f), getattr(one, f), err_msg=f)
    # and every block's labels are those of the wall its points lie on
    x, y = one.points[:, 0], one.points[:, 1]
    np.testing.assert_array_equal(one.semantic[np.abs(x - 10) < 1e-3], SEMANTIC_ID["building"])
    np.testing.assert_array_equal(one.semantic[np.abs(x + 12) < 1e-3], SEMANTIC_ID["fence"])
    np.testing.assert_array_equal(one.semantic[np.abs(y - 8) < 1e-3], SEMANTIC_ID["hedge"])


def test_same_seed_gives_identical_scans_whatever_the_threads():
    s = sensor(range_noise_m=0.02, dropout_prob=0.2, start_azimuth_rad=0.0)
    scene = wall_scene()
    a = simulate_scan(scene, s, STILL, 0.0, np.random.default_rng(7), threads=1)
    b = simulate_scan(scene, s, STILL, 0.0, np.random.default_rng(7), threads=2)
    c = simulate_scan(scene, s, STILL, 0.0, np.random.default_rng(8), threads=1)
    for f in ("points", "points_deskewed", "range_m", "ring", "column", "triangle", "no_return"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert len(a) != len(c) or not np.array_equal(a.range_m, c.range_m)


def test_range_noise_has_the_models_standard_deviation_and_laser_bias_its_offset():
    s = sensor(
        elev_deg=np.linspace(8, -8, 9),
        columns=1440,
        start_azimuth_rad=0.0,
        range_noise_m=0.03,
        range_noise_per_m=0.002,
        range_noise_incidence_m=0.01,
        range_bias_m=np.linspace(-0.2, 0.2, 9),
    )
    scan = simulate_scan(wall_scene(), s, STILL, 0.0, np.random.default_rng(1))
    err = scan.range_m.astype(np.float64) - scan.range_true_m - s.range_bias_m[scan.ring]
    theta = np.minimum(scan.incidence_rad.astype(np.float64), np.deg2rad(85))
    sigma = 0.03 + 0.002 * scan.range_true_m + 0.01 * np.tan(theta)
    z = err / sigma
    assert len(z) > 5000
    assert abs(z.mean()) < 4 / math.sqrt(len(z))
    assert z.std() == pytest.approx(1.0, abs=0.04)
    biased = simulate_scan(
        wall_scene(),
        s.replace(range_noise_m=0.0, range_noise_per_m=0.0, range_noise_incidence_m=0.0),
        STILL,
        0.0,
        np.random.default_rng(1),
    )
    np.testing.assert_allclose(biased.range_m - biased.range_true_m, s.range_bias_m[biased.ring], atol=2e-6)


def test_dropout_probability_grows_with_incidence_and_range():
    s = sensor(elev_deg=np.linspace(8, -8, 9), columns=1440, start_azimuth_rad=0.0)
    scene = wall_scene()
    full = simulate_scan(scene, s, STILL, 0.0, np.random.default_rng(2))
    flat = simulate_scan(scene, s.replace(dropout_prob=0.3), STILL, 0.0, np.random.default_rng(2))
    assert len(flat) / len(full) == pytest.approx(0.7, abs=0.02)
    # p = 1 - cos(incidence): the kept fraction at each beam is cos(incidence)
    inc = simulate_scan(scene, s.replace(dropout_incidence_coef=1.0), STILL, 0.0, np.random.default_rng(3))
    assert len(inc) / len(full) == pytest.approx(np.cos(full.incidence_rad).mean(), abs=0.02)
    # p = r / max_range: far beams drop more
    rng_drop = simulate_scan(scene, s.replace(dropout_range_coef=1.0), STILL, 0.0, np.random.default_rng(4))
    expect = (1 - full.range_true_m / s.max_range_m).sum()
    assert len(rng_drop) == pytest.approx(expect, rel=0.03)


def test_subrays_give_mixed_points_at_an_edge_and_pick_echoes_by_return_mode():
    def edge_scene(back_x):
        b = SceneBuilder("edge")
        b.add(box_at((1.0, 20.0, 20.0), (10.5, -10.0, 0)), "building")  # face x = 10 on y < 0
        b.add(box_at((1.0, 100.0, 100.0), (back_x + 0.5, 0, 0)), "building")  # behind, everywhere
        return b.build()

    div = 0.02
    s = sensor(elev_deg=(0.0,), columns=7200, start_azimuth_rad=0.0, subrays=16, beam_divergence_rad=div)
    near = np.abs(s.beam_azimuths_rad()[:, 0]) < 0.6 * div
    cols_near = set(np.flatnonzero(near))
    mixed = simulate_scan(edge_scene(10.3), s, STILL, 0.0, np.random.default_rng(0))
    x = mixed.points[:, 0]  # depth: 10 on the foreground, 10.3 on the background
    front = np.abs(mixed.azimuth_rad) < 0.5  # away from grazing incidence on the walls
    inside = front & (x > 10.03) & (x < 10.27)
    assert inside.sum() >= 3  # averaged fore- and background: mixed points at the edge
    assert set(mixed.column[inside]) <= cols_near
    far = edge_scene(15.0)
    for mode, lo, hi in (("first", 9.99, 10.05), ("last", 14.99, 15.1)):
        scan = simulate_scan(far, s.replace(return_mode=mode), STILL, 0.0, np.random.default_rng(0))
        at_edge = np.abs(scan.azimuth_rad) < 0.2 * div  # some sub-rays on either side of the edge
        assert at_edge.sum() > 3
        x = scan.points[:, 0]
        assert np.all((x[at_edge] > lo) & (x[at_edge] < hi)), mode
        front = np.abs(scan.azimuth_rad) < 0.5
        assert not np.any(front & (x > 10.5) & (x < 14.5))  # two echoes never mix
    strongest = simulate_scan(far, s, STILL, 0.0, np.random.default_rng(0))
    fore = (strongest.azimuth_rad < -0.6 * div) & (strongest.azimuth_rad > -0.5)
    # all sub-rays on the foreground: its echo (the mean over the cone, a hair beyond the axis' range)
    np.testing.assert_allclose(strongest.points[fore, 0], 10.0, atol=2e-3)
    edge = np.abs(strongest.azimuth_rad) < 0.1 * div  # sub-rays split about evenly: either surface
    x = strongest.points[edge, 0]
    assert len(x) > 0 and np.all((np.abs(x - 10.0) < 0.01) | (np.abs(x - 15.0) < 0.01))


def test_incidence_on_flat_ground_is_ninety_degrees_minus_the_beam_elevation():
    b = SceneBuilder("ground")
    b.add(box_at((200.0, 200.0, 1.0), (0, 0, -2.23)), "ground")  # top face z = -1.73
    s = sensor(elev_deg=(-5.0, -10.0, -20.0), columns=90)
    scan = simulate_scan(b.build(), s, STILL, 0.0, np.random.default_rng(0))
    assert len(scan) == 270
    el = s.elevations_rad[scan.ring]
    np.testing.assert_allclose(scan.incidence_rad, np.pi / 2 + el, atol=2e-4)
    np.testing.assert_allclose(scan.range_m, 1.73 / np.sin(-el), rtol=2e-6)


def test_column_poses_match_trajectory_pose_at():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    k = 30
    poses = np.tile(np.eye(4), (k, 1, 1))
    poses[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.4, size=(k, 3))).as_matrix()
    poses[:, :3, 3] = rng.normal(size=(k, 3)).cumsum(axis=0)
    traj = Trajectory(np.sort(rng.uniform(0, 3, k)), poses)
    for t in (np.linspace(-1, 4, 3001), traj.times, np.linspace(1.0, 1.1, 2048)):
        np.testing.assert_allclose(column_poses(traj, t), traj.pose_at(t), atol=1e-12)


def test_wrong_argument_types_are_named():
    with pytest.raises(TypeError, match="sensor"):
        simulate_scan(wall_scene(), "hdl64e", STILL, 0.0, np.random.default_rng(0))
    with pytest.raises(TypeError, match="rng"):
        simulate_scan(wall_scene(), sensor(), STILL, 0.0, 0)


def test_a_column_window_fires_only_those_columns_and_sees_the_same_geometry():
    import trimesh as _trimesh

    from voxbench.scenes.base import SceneBuilder as _Builder, Trajectory as _Trajectory
    from voxbench.sim.lidar import columns_facing as _facing, simulate_scan as _simulate
    from voxbench.sim.sensors import LidarModel as _Lidar

    sensor = _Lidar.preset("vlp16").replace(
        range_noise_m=0.0,
        range_noise_per_m=0.0,
        range_noise_incidence_m=0.0,
        dropout_prob=0.0,
        dropout_range_coef=0.0,
        dropout_incidence_coef=0.0,
    )
    box = _trimesh.creation.box((1.0, 1.0, 2.0))
    box.apply_translation((0.0, 6.0, 0.0))  # to the left: azimuth +pi/2
    builder = _Builder("box")
    builder.add(box, "object")
    scene = builder.build()
    still = _Trajectory.static(np.eye(4))
    full = _simulate(scene, sensor, still, 0.0, np.random.default_rng(0))
    window = _facing(sensor, np.pi / 2, np.arcsin(0.75 / 6.0))
    assert window is not None and window[1] - window[0] < sensor.columns_per_turn // 8
    part = _simulate(scene, sensor, still, 0.0, np.random.default_rng(0), columns=window)
    assert np.all((part.column >= window[0]) & (part.column < window[1]))
    assert part.no_return[:, : window[0]].all() and part.no_return[:, window[1] :].all()
    # every return of the full sweep lies in the window, and the window finds the same ones
    assert len(part) == len(full)
    np.testing.assert_allclose(np.sort(part.points, axis=0), np.sort(full.points, axis=0), atol=1e-6)
    assert _facing(sensor, 0.0, np.pi) is None  # every column


def test_a_column_window_across_the_seam_fires_both_ends_of_the_sweep():
    import trimesh as _trimesh

    from voxbench.scenes.base import SceneBuilder as _Builder, Trajectory as _Trajectory
    from voxbench.sim.lidar import columns_facing as _facing, simulate_scan as _simulate
    from voxbench.sim.sensors import LidarModel as _Lidar

    sensor = _Lidar.preset("vlp16").replace(range_noise_m=0.0, dropout_prob=0.0, noise_draws="per-beam")
    box = _trimesh.creation.box((1.0, 1.0, 2.0))
    box.apply_translation((-6.0, 0.0, 0.0))  # behind the sensor, where the sweep starts and ends
    builder = _Builder("box")
    builder.add(box, "object")
    scene = builder.build()
    still = _Trajectory.static(np.eye(4))
    full = _simulate(scene, sensor, still, 0.0, np.random.default_rng(0))
    start, stop = _facing(sensor, np.pi, np.arcsin(0.75 / 6.0))
    assert stop < start and stop + sensor.columns_per_turn - start < sensor.columns_per_turn // 8
    part = _simulate(scene, sensor, still, 0.0, np.random.default_rng(0), columns=(start, stop))
    assert np.all((part.column >= start) | (part.column < stop))
    assert part.no_return[:, stop:start].all()
    assert part.column.min() < stop and part.column.max() >= start  # both ends of the sweep see the box
    assert len(part) == len(full)
    for name in ("points", "range_m", "column", "ring", "time_s"):  # the full sweep's returns, in its order
        np.testing.assert_array_equal(getattr(part, name), getattr(full, name), err_msg=name)
    for bad in ((5, 5), (-1, 3), (0, sensor.columns_per_turn + 1)):
        with pytest.raises(ValueError, match="columns"):
            _simulate(scene, sensor, still, 0.0, np.random.default_rng(0), columns=bad)
