"""voxbench.scenes.hull: the convex hulls and the revolved solids of the procedural meshes are trimesh's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from voxbench.scenes import geometry as g
from voxbench.scenes import hull
from voxbench.scenes.objects import OBJECT_CLASSES, make_object
from voxbench.scenes.objects import catalogue


def _trimesh_hull(points):
    m = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    return np.asarray(m.vertices), np.asarray(m.faces)


def _assert_same(got, want):
    assert got[0].dtype == want[0].dtype == np.float64
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


@pytest.mark.parametrize("seed", range(40))
def test_hull_of_random_points_is_trimeshs(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 60))
    points = rng.standard_normal((n, 3)) * rng.uniform(0.01, 3.0, 3)
    if seed % 4 == 0:  # repeated points and points inside: vertices qhull leaves out
        points = np.concatenate([points, points[:3], 0.01 * points])
    if seed % 4 == 1:  # a prism of a flat outline, as the object parts are made
        outline = rng.uniform(-1, 1, (n, 2))
        points = np.concatenate([np.c_[outline, np.zeros(n)], np.c_[outline, np.full(n, 0.008)]])
    _assert_same(hull.convex_hull_arrays(points), _trimesh_hull(points))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_degenerate_hulls_go_to_trimesh():
    flat = np.c_[np.random.default_rng(0).uniform(-1, 1, (20, 2)), np.zeros(20)]
    _assert_same(hull.convex_hull_arrays(flat), _trimesh_hull(flat))  # qhull fails, trimesh joggles
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    twice = np.concatenate([cube, cube + 1e-12])  # merged by trimesh
    _assert_same(hull.convex_hull_arrays(twice), _trimesh_hull(twice))


def test_clear_volume_sign():
    box = g.box((0, 0, 0), (1, 2, 3))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    assert hull.clear_volume(v, f) == pytest.approx(6.0)
    assert hull.clear_volume(v, f[:, ::-1]) == pytest.approx(-6.0)
    assert hull.clear_volume(v * [1, 1, 0], f) is None


def _old_revolve(profile, sections):
    """geometry.revolve as it was: the orientation from trimesh's volume."""
    profile = np.asarray(profile, dtype=np.float64)
    m = trimesh.creation.revolve(profile, sections=int(sections))
    v, f = g._on_exact_circles(np.asarray(m.vertices), profile, int(sections)), np.asarray(m.faces)
    out = g.mesh(v, f)
    return out if out.volume >= 0 else g.mesh(v, f[:, ::-1])


@pytest.mark.parametrize("clockwise", [False, True])
def test_revolve_orientation_is_trimeshs(clockwise):
    r, z = np.array([0.0, 0.3, 0.35, 0.2, 0.0]), np.array([0.0, 0.0, 0.5, 1.0, 1.0])
    profile = np.c_[r, z][::-1] if clockwise else np.c_[r, z]
    got, want = g.revolve(profile, 20), _old_revolve(profile, 20)
    assert np.array_equal(got.vertices, want.vertices) and np.array_equal(got.faces, want.faces)


@pytest.mark.parametrize("name", OBJECT_CLASSES)
def test_objects_are_those_of_trimeshs_hulls(name, monkeypatch):
    """Every class over several seeds: the same vertices and faces as with trimesh's hull and volume."""
    got = [make_object(name, np.random.default_rng(seed)) for seed in range(6)]
    monkeypatch.setattr(g, "convex", lambda points: trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64)))
    monkeypatch.setattr(g, "revolve", _old_revolve)
    for seed, mesh in enumerate(got):
        want = catalogue.make_object(name, np.random.default_rng(seed))
        assert np.array_equal(mesh.vertices, want.vertices), (name, seed)
        assert np.array_equal(mesh.faces, want.faces), (name, seed)
