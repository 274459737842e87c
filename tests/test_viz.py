"""Tests of the scan and scene pictures: range-image layout by hand-checkable rules, PNGs written."""

import matplotlib.image as mpimg
import numpy as np
import pytest

from voxbench.pose import make_pose
from voxbench.scenes import SEMANTIC_ID, SceneBuilder, Trajectory
from voxbench.scenes import geometry as g
from voxbench.sim.lidar import simulate_scan
from voxbench.sim.sensors import LidarModel
from voxbench.plots.scenes import (
    SEMANTIC_COLORS,
    range_image,
    render_camera,
    render_scan,
    render_scene_topdown,
    semantic_colors,
)


@pytest.fixture(scope="module")
def box_scene():
    """A road plane 1.73 m below the sensor and a building 10 m ahead (x = 10 .. 14)."""
    b = SceneBuilder("box")
    b.add(g.height_field(np.linspace(-30, 30, 13), np.linspace(-30, 30, 13), np.full((13, 13), -1.73)), "road", 0)
    b.add(g.box((10.0, -5.0, -1.73), (14.0, 5.0, 6.0)), "building")
    return b.build(path=np.array([[-30.0, 0.0], [30.0, 0.0]]))


@pytest.fixture(scope="module")
def scan(box_scene):
    sensor = LidarModel.preset("vlp16")
    return simulate_scan(box_scene, sensor, Trajectory.static(make_pose()), 0.0, np.random.default_rng(0))


def test_range_image_puts_each_return_at_its_ring_and_column(scan):
    sem, rng_img, elev, az = range_image(scan)
    n_l, n_c = scan.sensor.n_lasers, scan.sensor.columns_per_turn
    assert sem.shape == rng_img.shape == (n_l, n_c)
    assert np.all(np.diff(elev) < 0) and np.all(np.diff(az) <= 0)  # highest ring first; azimuth from +pi to -pi
    row = np.argsort(np.argsort(-scan.sensor.elevations_rad, kind="stable"), kind="stable")[scan.ring]
    col = np.argsort(np.argsort(-scan.sensor.column_azimuths_rad(), kind="stable"), kind="stable")[scan.column]
    assert np.array_equal(rng_img[row, col], scan.range_m.astype(np.float32))
    assert np.array_equal(sem[row, col], scan.semantic)
    assert (sem >= 0).sum() == len(scan)  # one pixel per return, the rest marked empty
    assert np.isnan(rng_img[sem < 0]).all()
    # the building ahead: returns near azimuth 0 above the horizon are about 10 m away
    ahead = (np.abs(scan.azimuth_rad) < 0.05) & (scan.ring == np.argmax(scan.sensor.elevations_rad))
    assert np.allclose(scan.range_true_m[ahead], 10.0 / np.cos(scan.sensor.elevations_rad.max()), atol=0.05)


def test_semantic_colours_follow_the_class_table():
    assert np.array_equal(semantic_colors(np.array([SEMANTIC_ID["car"], 99])), SEMANTIC_COLORS[[SEMANTIC_ID["car"], 0]])
    assert len({tuple(c) for c in SEMANTIC_COLORS}) == len(SEMANTIC_COLORS)  # every class its own colour


def test_render_scan_writes_a_png(scan, tmp_path):
    out = render_scan(scan, tmp_path / "sub" / "scan.png", title="box")
    img = mpimg.imread(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and img.shape[0] > 500 and img.shape[1] > 1000


def test_render_scene_topdown_and_camera(box_scene, tmp_path):
    top = mpimg.imread(render_scene_topdown(box_scene, tmp_path / "top.png"))
    assert top.shape[0] > 300 and top.shape[2] in (3, 4)
    cam = render_camera(box_scene, tmp_path / "cam.png", eye=(0.0, 0.0, 0.0), look_at=(10.0, 0.0, 0.0), size=(160, 90))
    img = mpimg.imread(cam)[..., :3]
    centre = img[img.shape[0] // 2, img.shape[1] // 2]
    assert not np.allclose(centre, [0.80, 0.88, 0.97], atol=0.03)  # the building, not sky


def test_flagged_voxels_counts_each_filters_voxels_in_its_legend(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt
    from types import SimpleNamespace

    from voxbench.plots.leaderboard import FlaggedFrame, flagged_voxels

    V, N = 5, 4
    rng = np.random.default_rng(0)
    batch = SimpleNamespace(
        points_ref=rng.normal(size=(V, N, 3)), points_new=rng.normal(size=(V, N, 3)), mean_ref=rng.normal(size=(V, 3))
    )
    # voxel 0: rejected by 2-sigma only; 1 and 2: by the DNN only; 3: by both; 4: kept by both
    keep_sigma = np.array([False, True, True, False, True])
    keep_dnn = np.array([True, False, False, False, True])
    biased = np.array([True, False, True, False, False])
    figures = []
    monkeypatch.setattr(plt, "close", figures.append)
    path = flagged_voxels(FlaggedFrame("city", 7, batch, keep_sigma, keep_dnn, biased), tmp_path / "flagged.png")
    assert mpimg.imread(path).shape[2] in (3, 4)
    labels = [t.get_text() for t in figures[0].axes[0].get_legend().get_texts()]
    monkeypatch.undo()
    plt.close(figures[0])
    assert labels[2:] == ["2-sigma only (1)", "DNN only (2)", "both (1)", "truly biased (2)"]


def test_table_ii_figure_groups_methods_by_family_with_one_colour_map_each():
    from voxbench.plots.tables import family_colours, method_family

    methods = [
        "T_init (no registration)",
        "D2D 2-sigma",
        "D2D 2-sigma @ iteration 2",
        "D2D 2-sigma + DNN",
        "D2D consensus",
        "small_gicp-gicp",
        "kiss-icp-odometry",
        "D2D oracle",
        "submission: mine",
    ]
    families = [method_family(m) for m in methods]
    assert families == [
        "floor",
        "D2D",
        "D2D",
        "D2D + DNN",
        "D2D consensus",
        "peers (GICP, VGICP)",
        "odometry (KISS-ICP)",
        "oracle",
        "D2D + DNN",
    ]
    colours = family_colours(methods)
    # the two D2D variants: one hue, two shades; T_init and D2D consensus: not the same colour
    assert colours["D2D 2-sigma"] != colours["D2D 2-sigma @ iteration 2"]
    assert colours["T_init (no registration)"] != colours["D2D consensus"]
    assert len(set(colours.values())) == len(methods)
