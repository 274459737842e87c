"""The scene registry: one table of families, read by the recipes, the task builder and the command line."""

import inspect

import numpy as np
import pytest

from voxbench import recipes, scenes
from voxbench.cli import build_parser
from voxbench.scenes import geometry, registry


def test_every_reader_sees_the_one_registry():
    assert list(registry.SCENE_FAMILIES) == ["forest", "city", "residential"]
    assert scenes.SCENE_GENERATORS is registry.SCENE_GENERATORS
    assert not hasattr(recipes, "SCENE_GENERATORS")  # one owner: the registry
    assert registry.scene_generator("city") is scenes.make_city
    for name, family in registry.SCENE_FAMILIES.items():
        assert family.params is inspect.getmodule(family.make).PARAMS
        assert set(registry.scene_params(name)) <= set(family.params)


def test_an_unknown_family_is_named_with_the_known_ones():
    with pytest.raises(KeyError, match="unknown scene family 'moon'; known: forest, city, residential"):
        scenes.make_scene("moon", 0)
    with pytest.raises(recipes.RecipeError, match=r"scene.generator.*one of \('forest', 'city', 'residential'\)"):
        recipes.parse_recipe(
            '[dataset]\nname = "x"\nfamily = "scene"\n[splits]\ntest = 1\n[scene]\ngenerator = "moon"\n', path="x.toml"
        )
    with pytest.raises(SystemExit):
        build_parser().parse_args(["render-scan", "--scene", "moon"])
    assert build_parser().parse_args(["render-scan", "--scene", "city"]).scene == ["city"]


def test_place_turns_about_z_then_moves():
    m = geometry.mesh(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), np.array([[0, 1, 2]]))
    out = geometry.place(m, 10.0, -2.0, 0.5, yaw=np.pi / 2)
    assert np.allclose(out.vertices, [[10.0, -1.0, 0.5], [10.0, -2.0, 0.5], [10.0, -2.0, 1.5]])
    assert np.array_equal(m.vertices[0], [1.0, 0.0, 0.0])  # the input is left as it was
