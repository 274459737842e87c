"""Tests of the procedural object set: every class builds, is finite, fits the unit sphere and varies."""

import numpy as np
import pytest

from voxbench.scenes.objects import OBJECT_CLASSES, UnknownObjectError, make_car, make_object, make_person

REQUIRED = ("chair", "table", "bottle", "lamp", "person", "car", "plant", "sofa", "bench", "monitor", "cone", "bathtub")


def test_the_required_modelnet_categories_are_present():
    assert set(REQUIRED) <= set(OBJECT_CLASSES) and len(OBJECT_CLASSES) >= 12


@pytest.mark.parametrize("name", OBJECT_CLASSES)
def test_object_is_finite_normalised_modest_and_varies_with_the_seed(name):
    a = make_object(name, np.random.default_rng(1))
    again = make_object(name, np.random.default_rng(1))
    assert np.array_equal(a.vertices, again.vertices) and np.array_equal(a.faces, again.faces)
    assert np.isfinite(a.vertices).all()
    assert 12 <= len(a.faces) <= 5000
    assert a.faces.min() >= 0 and a.faces.max() < len(a.vertices)
    r = np.linalg.norm(a.vertices, axis=1)
    assert r.max() == pytest.approx(1.0, abs=1e-9)  # fits the unit sphere, touching it
    assert np.allclose(a.bounds.mean(axis=0), 0.0, atol=1e-9)  # bounding box centred at the origin
    # another seed gives another shape (proportions, not just a rescale): compare bbox aspect ratios
    shapes = {
        tuple(np.round(np.ptp(make_object(name, np.random.default_rng(s)).vertices, axis=0), 6)) for s in range(4)
    }
    assert len(shapes) >= 3, f"{name} barely varies with the seed"


def test_real_size_objects_rest_on_the_ground():
    car = make_object("car", np.random.default_rng(0), normalize=False)
    lo, hi = car.bounds
    assert lo[2] == pytest.approx(0.0) and np.allclose((lo[:2] + hi[:2]) / 2, 0.0)
    assert 3.5 < hi[0] - lo[0] < 5.8 and 1.6 < hi[1] - lo[1] < 2.3  # a car, x forward (longest along x)
    person = make_person(np.random.default_rng(0), height_m=1.8, stride_rad=0.0)
    assert person.bounds[0, 2] == pytest.approx(0.0)
    assert 1.72 < person.bounds[1, 2] < 1.9  # top of the head near the requested height
    van = make_car(np.random.default_rng(0), kind="van")
    assert van.bounds[1, 2] > 1.8


def test_unknown_object_lists_the_known_ones():
    with pytest.raises(UnknownObjectError, match="unknown object class 'spaceship'.*chair"):
        make_object("spaceship", np.random.default_rng(0))
