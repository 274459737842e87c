"""Known-answer tests of the vectorised mesh helpers."""

import numpy as np
import pytest

from voxbench.scenes import geometry as g


def test_boxes_have_the_requested_volume_centre_and_yaw():
    b = g.boxes([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]], [[2.0, 4.0, 6.0], [1.0, 1.0, 1.0]], yaw=[np.pi / 2, 0.0])
    assert len(b.faces) == 24 and b.is_watertight
    assert b.volume == pytest.approx(48.0 + 1.0)
    first = b.vertices[:8]
    assert np.allclose(first.mean(axis=0), [1, 2, 3])
    assert np.allclose(np.ptp(first, axis=0), [4.0, 2.0, 6.0])  # rotated by 90 degrees: x and y swap


def test_frustum_volume_matches_the_prismatoid_formula():
    n, h, r0, r1 = 8, 2.0, 0.5, 0.2
    f = g.frustums([[0, 0, 0]], [[0, 0, h]], [r0], [r1], sections=n)
    a0, a1 = n / 2 * r0**2 * np.sin(2 * np.pi / n), n / 2 * r1**2 * np.sin(2 * np.pi / n)
    assert f.is_watertight
    assert f.volume == pytest.approx(h / 3 * (a0 + np.sqrt(a0 * a1) + a1))
    tilted = g.frustums([[1, 1, 1]], [[1 + h, 1, 1]], [r0], [r1], sections=n)  # along x
    assert tilted.volume == pytest.approx(f.volume) and np.ptp(tilted.vertices[:, 0]) == pytest.approx(h)
    assert len(g.frustums([[0, 0, 0]], [[0, 0, 1]], [1], [1], sections=6, caps=False).faces) == 12


def test_height_field_and_ribbon_cover_the_right_area_facing_up():
    xs, ys = np.linspace(0, 4, 5), np.linspace(0, 2, 3)
    hf = g.height_field(xs, ys, np.zeros((3, 5)))
    assert len(hf.faces) == 2 * 4 * 2 and hf.area == pytest.approx(8.0) and np.all(hf.face_normals[:, 2] > 0.99)
    path = np.c_[np.linspace(0, 10, 11), np.zeros(11)]
    r = g.ribbon(path, np.full(11, 1.5), left_m=2.0, right_m=1.0, across=3)
    assert r.area == pytest.approx(30.0) and np.all(r.face_normals[:, 2] > 0.99)
    assert np.allclose(r.bounds, [[0, -1, 1.5], [10, 2, 1.5]])


def test_triangle_soup_makes_one_leaf_per_centre_of_the_given_size():
    rng = np.random.default_rng(0)
    c = rng.uniform(-5, 5, (1000, 3))
    leaves = g.triangle_soup(rng, c, 0.3)
    assert leaves.faces.shape == (1000, 3) and leaves.vertices.shape == (3000, 3)
    tri = leaves.vertices[leaves.faces]
    assert np.allclose(np.linalg.norm(tri[:, 0] - tri[:, 1], axis=1), 0.3)  # unit equilateral template scaled
    normals = leaves.face_normals
    assert abs(normals[:, 2].mean()) < 0.1  # random orientations, not all facing up
    assert len(g.triangle_soup(rng, c[:10], 0.3, shape="quad").faces) == 20


def test_normalise_centres_the_box_and_touches_the_unit_sphere():
    m = g.boxes([[10.0, -3.0, 5.0]], [[2.0, 2.0, 4.0]])
    n = g.normalize_to_unit_sphere(m)
    assert np.allclose(n.bounds.mean(axis=0), 0)
    assert np.linalg.norm(n.vertices, axis=1).max() == pytest.approx(1.0)
    assert np.ptp(n.vertices[:, 2]) / np.ptp(n.vertices[:, 0]) == pytest.approx(2.0)  # proportions kept
    with pytest.raises(ValueError):
        g.normalize_to_unit_sphere(g.mesh(np.zeros((0, 3)), np.zeros((0, 3), int)))


def test_rotations_are_proper_and_frames_map_z_to_the_direction():
    rng = np.random.default_rng(1)
    r = g.random_rotations(rng, 100)
    assert np.allclose(r @ np.transpose(r, (0, 2, 1)), np.eye(3)) and np.allclose(np.linalg.det(r), 1)
    d = rng.standard_normal((50, 3))
    f = g.frames_along(d)
    assert np.allclose(f[:, :, 2], d / np.linalg.norm(d, axis=1, keepdims=True))
    assert np.allclose(np.linalg.det(f), 1)
    assert np.allclose(g.rotation_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0])


def test_smooth_noise_has_the_requested_amplitude_and_jittered_grid_keeps_its_spacing():
    rng = np.random.default_rng(2)
    field = g.SmoothNoise2D(rng, 2.0, (20.0, 100.0), n_waves=64)
    x, y = np.meshgrid(np.linspace(0, 2000, 200), np.linspace(0, 2000, 200))
    assert field(x, y).std() == pytest.approx(2.0, rel=0.25)
    pts = g.jittered_grid(rng, (0, 0), (100, 50), 5.0, jitter=0.3)
    assert len(pts) == 20 * 10
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts)) * 1e9
    assert d.min() >= (1 - 2 * 0.3) * 5.0 - 1e-9


def test_corridor_mask_and_face_dropping():
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    z = np.array([0.0, 1.0])
    pts = np.array([[5.0, 1.0, 2.0], [5.0, 3.0, 0.0], [5.0, 0.0, 5.0], [10.0, 0.5, 4.9]])
    assert g.corridor_mask(pts, path, z, 2.0, 4.0).tolist() == [True, False, False, True]
    boxes = g.boxes([[5.0, 0.0, 1.0], [5.0, 6.0, 1.0]], [[1.0, 1.0, 1.0]] * 2)
    kept = g.drop_faces_in_corridor(boxes, path, z, 2.0, 4.0)
    assert len(kept.faces) == 12 and kept.vertices[kept.faces].reshape(-1, 3)[:, 1].min() > 5
