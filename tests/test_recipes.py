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
    assert recipe.dataset_id == f"voxbench/{path.stem}-v1"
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


def _objects_text(line: str) -> str:
    text = (GENERATORS / "modelnet40-uniform-mini.toml").read_text()
    return text.replace("[objects]\n", f"[objects]\n{line}\n", 1)


def test_removed_modelnet_split_is_refused_saying_what_replaced_it():
    with pytest.raises(RecipeError) as e:
        parse_recipe(_objects_text('modelnet_split = "test"'), path="r.toml")
    msg = str(e.value)
    assert msg.startswith("r.toml: objects.modelnet_split: was removed")
    assert "modelnet_val_fraction" in msg and "test/" in msg and "unknown field" not in msg


@pytest.mark.parametrize("value", ["0.0", "0.6", "-0.1", '"a tenth"'])
def test_modelnet_val_fraction_outside_zero_to_a_half_is_named(value):
    with pytest.raises(RecipeError, match=r"r\.toml: objects\.modelnet_val_fraction"):
        parse_recipe(_objects_text(f"modelnet_val_fraction = {value}"), path="r.toml")


def test_modelnet_val_fraction_defaults_to_a_tenth_and_accepts_a_half():
    assert parse_recipe(_objects_text("")).objects.modelnet_val_fraction == 0.1
    assert parse_recipe(_objects_text("modelnet_val_fraction = 0.5")).objects.modelnet_val_fraction == 0.5
