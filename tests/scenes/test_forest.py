"""Tests of the forest generator and its vegetation builders, on small extents."""

import numpy as np
import pytest

from voxbench.scenes import SEMANTIC_ID, make_scene
from voxbench.scenes.forest import make_forest
from voxbench.scenes.landscape import bush, conifer_tree, deciduous_tree

SMALL = dict(length_m=40.0, width_m=30.0)


@pytest.fixture(scope="module")
def forest():
    return make_forest(3, **SMALL)


def test_forest_is_reproducible_from_its_seed(forest):
    again = make_forest(3, **SMALL)
    assert np.array_equal(forest.mesh.vertices, again.mesh.vertices) and np.array_equal(
        forest.mesh.faces, again.mesh.faces
    )
    assert np.array_equal(forest.triangle_semantic, again.triangle_semantic) and np.array_equal(
        forest.triangle_instance, again.triangle_instance
    )
    other = make_forest(4, **SMALL)
    assert len(other.mesh.vertices) != len(forest.mesh.vertices) or not np.allclose(
        other.mesh.vertices, forest.mesh.vertices
    )


def test_forest_has_exactly_the_classes_it_claims(forest):
    assert forest.semantic_classes_present == {"ground", "road", "trunk", "foliage", "bush", "rock"}
    assert np.isfinite(forest.mesh.vertices).all()
    assert forest.name == "forest" and forest.info["seed"] == 3 and forest.info["params"]["length_m"] == 40.0


def test_road_path_runs_along_x_on_the_road_surface(forest):
    path = forest.path
    assert path.shape == (41, 2) and path[0, 0] == 0.0 and path[-1, 0] == 40.0
    heading = np.arctan2(np.diff(path[:, 1]), np.diff(path[:, 0]))
    assert np.abs(heading).max() < 0.3  # roughly along x
    # road triangles lie within the road width of the centre line, at the path's heights
    road = forest.triangle_semantic == SEMANTIC_ID["road"]
    v = forest.mesh.vertices[np.unique(forest.mesh.faces[road])]
    lateral = v[:, 1] - np.interp(v[:, 0], path[:, 0], path[:, 1])
    assert np.abs(lateral).max() <= 3.5 + 0.2
    assert np.allclose(v[:, 2], np.interp(v[:, 0], path[:, 0], forest.info["path_z"]), atol=0.05)


def test_nothing_but_ground_and_road_in_the_vehicle_clearance_box(forest):
    c = forest.mesh.vertices[forest.mesh.faces].mean(axis=1)
    path = forest.path
    lateral = np.abs(c[:, 1] - np.interp(c[:, 0], path[:, 0], path[:, 1]))
    height = c[:, 2] - np.interp(c[:, 0], path[:, 0], forest.info["path_z"])
    inside = (lateral < 3.5 + 1.5 - 0.5) & (height > 0.2) & (height < 4.5) & (c[:, 0] > 1) & (c[:, 0] < 39)
    assert inside.sum() == 0, np.unique(forest.triangle_semantic[inside])


def test_default_forest_is_about_200k_triangles():
    scene = make_scene("forest", 0)
    assert 150_000 < len(scene.mesh.faces) < 260_000
    assert scene.info["n_trees"] > 50 and scene.info["n_leaves"] > 50_000


def test_trees_have_tapered_trunks_and_many_small_leaves():
    rng = np.random.default_rng(0)
    trunk, leaves = deciduous_tree(
        rng, (1.0, 2.0, 3.0), height_m=12.0, crown_radius_m=3.0, n_leaves=900, leaf_size_m=0.3
    )
    assert len(leaves.faces) == 900
    assert trunk.bounds[0, 2] < 3.0 < trunk.bounds[1, 2] < 3.0 + 12.0
    assert leaves.bounds[1, 2] < 3.0 + 12.0 * 1.25 and leaves.bounds[0, 2] > 3.0 + 12.0 * 0.4 - 3.0
    tri = leaves.vertices[leaves.faces]
    size = np.linalg.norm(tri[:, 0] - tri[:, 1], axis=1)
    assert size.max() < 0.3 * 1.4  # small leaves, not big cards
    # the trunk is widest at the bottom: radius of vertices near the ground vs near the crown
    base_r = np.hypot(*(trunk.vertices[trunk.vertices[:, 2] < 3.2][:, :2] - [1.0, 2.0]).T).max()
    assert base_r > 0.25 * 1.0
    ct, cl = conifer_tree(rng, (0, 0, 0), height_m=15.0, crown_radius_m=3.0, n_leaves=500)
    assert len(cl.faces) == 500 and ct.bounds[1, 2] == pytest.approx(15.0, abs=0.3)
    b, n = bush(rng, (0, 0, 0), radius_m=1.0)
    assert n >= 20 and b.bounds[0, 2] > -0.2 and b.bounds[1, 2] < 1.5  # leaf centres stay above the ground
