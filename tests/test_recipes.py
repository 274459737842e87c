"""Recipes: every shipped recipe loads; bad fields fail before any work, naming the field."""

from pathlib import Path

import pytest

from voxbench.recipes import RecipeError, load_recipe, parse_recipe

GENERATORS = Path(__file__).resolve().parents[1] / "generators"
RECIPES = sorted(GENERATORS.glob("*.toml"))


def test_every_dataset_has_a_full_and_a_mini_recipe():
    names = {p.stem for p in RECIPES}
    for base in ("modelnet40-uniform", "modelnet40-lidar", "forest", "city", "residential"):
        assert base in names and f"{base}-mini" in names


@pytest.mark.parametrize("path", RECIPES, ids=lambda p: p.stem)
def test_shipped_recipe_loads_and_its_id_matches_the_file_name(path):
    recipe = load_recipe(path)
    assert recipe.dataset_id == f"voxbench/{path.stem}-v0"
    assert sum(recipe.split_sizes.values()) > 0


def _text(**replace):
    text = (GENERATORS / "forest-mini.toml").read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    return text


def test_misspelt_field_is_named_with_a_suggestion():
    with pytest.raises(RecipeError, match=r"r\.toml: scene\.speed_mp.*did you mean 'speed_mps'"):
        parse_recipe(_text(speed_mps="speed_mp"), path="r.toml")


def test_unknown_section_is_named():
    with pytest.raises(RecipeError, match=r"\[gird\].*did you mean \[grid\]"):
        parse_recipe(_text(**{"[grid]": "[gird]"}), path="r.toml")


@pytest.mark.parametrize("old,new,field", [
    ("bias_threshold_m = 0.05", "bias_threshold_m = -0.05", "dataset.bias_threshold_m"),
    ("fid = 50", "fid = 1", "grid.fid"),
    ("speed_mps = [11.0, 22.0]", "speed_mps = [22.0, 11.0]", "scene.speed_mps"),
    ('kind = "spherical"', 'kind = "hexagonal"', "grid.kind"),
    ("points_per_voxel = 100", 'points_per_voxel = "many"', "dataset.points_per_voxel"),
    ('preset = "hdl64e"', 'preset = "hdl65e"', "sensor"),
    ("length_m = 80.0", "lenght_m = 80.0", "scene.params.lenght_m"),
])
def test_out_of_range_or_mistyped_field_is_named(old, new, field):
    with pytest.raises(RecipeError, match=field.replace(".", r"\.")):
        parse_recipe(_text(**{old: new}), path="r.toml")


def test_invalid_toml_names_the_file(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("[dataset\nname = 'x'")
    with pytest.raises(RecipeError, match="broken.toml: not valid TOML"):
        load_recipe(bad)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(RecipeError, match="nope.toml: recipe file not found"):
        load_recipe(tmp_path / "nope.toml")
