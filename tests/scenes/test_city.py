"""Tests of the city generator on a short street: reproducibility, classes, facade relief, traffic."""

import numpy as np
import pytest

from voxbench.scenes import SEMANTIC_ID, drive_scene
from voxbench.scenes.city import building, make_city

SMALL = dict(
    length_m=90.0, block_depth_m=25.0, n_moving_cars=4, n_pedestrians=5, n_standing_pedestrians=2, actor_duration_s=20.0
)
CLASSES = {"road", "sidewalk", "building", "roof", "pole", "sign", "car", "pedestrian", "trunk", "foliage", "ground"}


@pytest.fixture(scope="module")
def city():
    return make_city(5, **SMALL)


def test_city_is_reproducible_and_has_its_classes(city):
    again = make_city(5, **SMALL)
    assert np.array_equal(city.mesh.vertices, again.mesh.vertices) and np.array_equal(
        city.triangle_semantic, again.triangle_semantic
    )
    assert len(again.actors) == len(city.actors)
    for a, b in zip(city.actors, again.actors):
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and np.array_equal(
            a.trajectory.poses, b.trajectory.poses
        )
    assert city.semantic_classes_present == CLASSES
    assert not np.allclose(make_city(6, **SMALL).mesh.vertices[:100], city.mesh.vertices[:100])


def test_actors_move_along_their_lanes_at_their_speeds_and_keep_out_of_the_ego_lane(city):
    lane_w = city.info["params"]["lane_width_m"]
    ego_y = city.info["ego_lateral_offset_m"]
    t = np.linspace(0.5, 19.5, 40)
    cars = [a for a in city.actors if a.semantic_id == SEMANTIC_ID["car"]]
    walkers = [a for a in city.actors if a.semantic_id == SEMANTIC_ID["pedestrian"]]
    assert len(cars) == 4 and len(walkers) == 5
    for a in cars:
        pos = a.trajectory.pose_at(t)[:, :3, 3]
        speed = np.linalg.norm(a.trajectory.velocity_at(t), axis=1)
        assert np.allclose(speed, speed[0], rtol=1e-6) and 4.0 <= speed[0] <= 12.0
        assert np.all(np.abs(pos[:, 1] - ego_y) >= lane_w - 1e-6)  # another lane
        heading = a.trajectory.pose_at(t)[:, :2, 0]
        assert np.all(np.sign(heading[:, 0]) == -np.sign(pos[:, 1]))  # keeps to the right
    curb = city.info["params"]["lanes_per_direction"] * lane_w + city.info["params"]["parking_lane_m"]
    for a in walkers:
        y = a.trajectory.pose_at(t)[:, 1, 3]
        assert np.all((np.abs(y) > curb) & (np.abs(y) < curb + city.info["params"]["sidewalk_width_m"]))
        assert 0.9 <= np.linalg.norm(a.trajectory.velocity_at(t[:1]), axis=1)[0] <= 1.6 + 1e-9


def test_the_ego_lane_is_clear_to_drive(city):
    traj = drive_scene(city, 5.0, start_s=10.0, rng=np.random.default_rng(0))
    assert np.allclose(traj.poses[:, 1, 3], city.info["ego_lateral_offset_m"])
    c = city.mesh.vertices[city.mesh.faces].mean(axis=1)
    box = (np.abs(c[:, 1] - city.info["ego_lateral_offset_m"]) < 1.3) & (c[:, 2] > 0.1) & (c[:, 2] < 4.5)
    assert box.sum() == 0, np.unique(city.triangle_semantic[box])


def test_facades_are_recessed_behind_piers_and_bands():
    rng = np.random.default_rng(0)
    walls, roof = building(rng, 12.0, 15.0, 20.0, style="grid")
    n = walls.face_normals
    c = walls.vertices[walls.faces].mean(axis=1)
    front = n[:, 1] < -0.99  # faces looking at the street (-y)
    depths = np.unique(np.round(c[front, 1], 3))
    assert np.any(
        np.isclose(depths, 0.0)
    )  # pier and band faces at the facade plane (cornice and awning stick out further)
    assert np.any((depths > 0.2) & (depths <= 0.5))  # the window wall, recessed behind them
    up = roof.face_normals[:, 2] > 0.99
    assert roof.area_faces[up].sum() >= 12.0 * (15.0 - 0.5) - 1e-6  # the core's flat top (plus rooftop units' tops)
    assert np.all(roof.vertices[roof.faces[~up]][:, :, 2] >= 20.0 - 1e-9)  # the rest: rooftop units on the roof
    plain, _ = building(np.random.default_rng(0), 12.0, 15.0, 20.0, relief=False)
    assert len(plain.faces) == 10  # a box without its top


def test_buildings_line_the_street_behind_the_sidewalks(city):
    p = city.info["params"]
    curb = p["lanes_per_direction"] * p["lane_width_m"] + p["parking_lane_m"]
    bld = city.triangle_semantic == SEMANTIC_ID["building"]
    y = np.abs(city.mesh.vertices[np.unique(city.mesh.faces[bld])][:, 1])
    assert y.min() >= curb + p["sidewalk_width_m"] - 1.7  # balconies, awnings and cornices may overhang the sidewalk
    assert city.info["n_buildings"] >= 6
    sw = city.triangle_semantic == SEMANTIC_ID["sidewalk"]
    assert city.mesh.vertices[np.unique(city.mesh.faces[sw])][:, 2].max() == pytest.approx(p["curb_height_m"])
