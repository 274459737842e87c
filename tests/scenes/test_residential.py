"""Tests of the residential generator on a short street: reproducibility, classes, houses, hedges, fences."""

import numpy as np
import pytest

from voxbench.scenes import SEMANTIC_ID
from voxbench.scenes.residential import make_residential
from voxbench.scenes.residential_parts import _pitched_roof, board_fence, hedge, house, picket_fence

SMALL = dict(length_m=70.0, lot_depth_m=24.0, n_moving_cars=1, n_pedestrians=2, actor_duration_s=10.0)
CLASSES = {
    "lawn",
    "road",
    "sidewalk",
    "building",
    "roof",
    "hedge",
    "fence",
    "trunk",
    "foliage",
    "bush",
    "ground",
    "car",
    "pedestrian",
}


@pytest.fixture(scope="module")
def street():
    return make_residential(2, **SMALL)


def test_residential_is_reproducible_and_has_its_classes(street):
    again = make_residential(2, **SMALL)
    assert np.array_equal(street.mesh.vertices, again.mesh.vertices) and np.array_equal(
        street.triangle_instance, again.triangle_instance
    )
    assert street.semantic_classes_present == CLASSES
    assert street.info["speed_mps"] == 8.0 and street.path.shape == (71, 2)


def test_the_street_is_clear_to_drive(street):
    c = street.mesh.vertices[street.mesh.faces].mean(axis=1)
    path = street.path
    lateral = np.abs(c[:, 1] - np.interp(c[:, 0], path[:, 0], path[:, 1]))
    height = c[:, 2] - np.interp(c[:, 0], path[:, 0], street.info["path_z"])
    box = (lateral < 2.6) & (height > 0.2) & (height < 4.0) & (c[:, 0] > 1) & (c[:, 0] < 69)
    assert box.sum() == 0, np.unique(street.triangle_semantic[box])


def test_gable_roof_ridge_height_and_hip_roof_footprint():
    pitch = np.deg2rad(30)
    roof = _pitched_roof(10.0, 8.0, 3.0, pitch, 0.5, hip=False, ridge_along_x=True)
    assert roof.bounds[1, 2] == pytest.approx(3.0 + 4.0 * np.tan(pitch))
    assert np.allclose(roof.bounds[:, 1], [-0.5, 8.5])  # eaves overhang the long walls
    swapped = _pitched_roof(10.0, 8.0, 3.0, pitch, 0.5, hip=True, ridge_along_x=False)
    assert swapped.bounds[1, 2] == pytest.approx(3.0 + 5.0 * np.tan(pitch))  # the span is now the 10 m side
    assert np.allclose(swapped.bounds[:, 0], [-5.5, 5.5]) and np.allclose(swapped.bounds[:, 1], [-0.5, 8.5])


def test_house_roof_faces_up_and_walls_stand_on_the_lot():
    walls, roof = house(np.random.default_rng(1), width_m=12.0, depth_m=9.0, storeys=2, garage=False)
    nz = roof.face_normals[:, 2]
    projected = (roof.area_faces * nz)[nz > 0.15].sum()
    assert projected >= 12.0 * 9.0  # the slopes cover the whole footprint (and the eaves overhang it)
    assert np.abs(walls.face_normals[:, 2]).max() == pytest.approx(1.0)
    assert walls.bounds[0, 2] == pytest.approx(-0.6) and roof.bounds[1, 2] > 2 * 2.7 + 0.4


def test_hedges_and_fences_have_known_sizes():
    rng = np.random.default_rng(0)
    h = hedge(rng, 10.0, height_m=1.5, thickness_m=0.8, leaves_per_m2=20.0)
    area = 2 * 10.0 * 1.5 + 10.0 * 0.8
    assert len(h.faces) == 12 + int(20.0 * area)
    assert h.bounds[1, 2] < 1.5 + 0.3 and np.allclose(h.bounds[:, 0], [0, 10], atol=0.35)
    p = picket_fence(rng, 5.0, spacing_m=0.25)
    assert len(p.faces) == 12 * (3 + 2 + 20)  # 3 posts, 2 rails, 20 pickets
    b = board_fence(rng, 4.8)
    assert len(b.faces) == 12 * (3 + 2)


def test_houses_face_the_street(street):
    assert street.info["n_houses"] == street.info["n_lots"] >= 4
    roof = street.triangle_semantic == SEMANTIC_ID["roof"]
    c = street.mesh.vertices[street.mesh.faces[roof]].mean(axis=1)
    lateral = np.abs(c[:, 1] - np.interp(c[:, 0], street.path[:, 0], street.path[:, 1]))
    assert lateral.min() > 5.0 + 2.0 + 1.6  # behind the verge and the sidewalk
