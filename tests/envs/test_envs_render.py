"""Tests of voxbench/plots/envs.py and the envs' rgb_array render."""

import gymnasium as gym
import numpy as np

from voxbench.plots.envs import figure_to_rgb, render_scan, render_voxel


def test_figure_to_rgb_gives_the_canvas_pixels():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1, 0.5), dpi=100, facecolor=(1.0, 0.0, 0.0))
    FigureCanvasAgg(fig)
    img = figure_to_rgb(fig)
    assert img.shape == (50, 100, 3) and img.dtype == np.uint8
    assert (img == [255, 0, 0]).all()


def test_voxel_frame_shows_points_axes_and_arrows():
    rng = np.random.default_rng(0)
    pr, pn = rng.normal(0, 0.3, (20, 3)), rng.normal(0, 0.3, (20, 3))
    plain = render_voxel(pr, pn, np.eye(3), np.array([0.01, 0.04, 0.09]), np.array([True, True, False]))
    arrows = render_voxel(
        pr,
        pn,
        np.eye(3),
        np.array([0.01, 0.04, 0.09]),
        np.array([True, True, False]),
        estimate=np.array([0.2, 0.0, 0.0]),
        t_true=np.array([0.0, 0.2, 0.0]),
    )
    assert plain.shape == (320, 320, 3) and plain.dtype == np.uint8
    assert len(np.unique(plain.reshape(-1, 3), axis=0)) > 10  # not a blank frame
    assert (plain != arrows).any()


def test_scan_frame_draws_kept_and_rejected_voxels():
    c = np.array([[5.0, 0.0, 0.0], [0.0, 8.0, 0.0], [-6.0, -2.0, 0.0]])
    d = np.full((3, 3), 0.1)
    img = render_scan(
        c, d, np.array([True, True, False]), np.array([False, False, True]), np.zeros(3), np.ones(3) * 0.1
    )
    assert img.shape == (320, 320, 3) and img.dtype == np.uint8
    red = (img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] < 80)
    assert red.any()  # the rejected voxel


def test_envs_render_rgb_arrays(scene_dataset):
    env = gym.make("voxbench/VoxelRegistration-v0", dataset=scene_dataset, render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    env.step(np.array([0.5, 0.0, 0.0], np.float32))
    after = env.render()
    assert before.shape == after.shape == (320, 320, 3) and (before != after).any()
    scan = gym.make("voxbench/ScanRegistration-v0", dataset=scene_dataset, render_mode="rgb_array")
    obs, _ = scan.reset(seed=0)
    assert scan.render().dtype == np.uint8
    scan.step(obs["mask"])
    assert scan.render().shape == (320, 320, 3)
