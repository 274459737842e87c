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
    # every recipe bumped once for the platform-independent arithmetic and the keyed per-voxel sampling;
    # the object-LIDAR family had already been bumped for its per-beam draws and windowed casting, and the
    # families with a frames table for its placement_sigma_m (format 3) and the placements across the solve
    version = 3 if recipe.dataset.family in ("modelnet-lidar", "scene", "kitti") else 2
    assert recipe.dataset_id == f"voxbench/{path.stem}-v{version}"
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


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("bias_threshold_m = 0.05", "bias_threshold_m = -0.05", "dataset.bias_threshold_m"),
        ("fid = 50", "fid = 1", "grid.fid"),
        ("speed_mps = [11.0, 22.0]", "speed_mps = [22.0, 11.0]", "scene.speed_mps"),
        ('kind = "spherical"', 'kind = "hexagonal"', "grid.kind"),
        ("points_per_voxel = 100", 'points_per_voxel = "many"', "dataset.points_per_voxel"),
        ('preset = "hdl64e"', 'preset = "hdl65e"', "sensor"),
        ("length_m = 80.0", "lenght_m = 80.0", "scene.params.lenght_m"),
    ],
)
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


# --------------------------------------------------------------------------------------
# Scene recipes: motion compensation, the residual perturbation, the variants and the control
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old,new,message",
    [
        (
            'compensation = "ego"',
            'compensation = "deskewed"',
            r"scene\.compensation: must be one of \('none', 'ego', 'constant-velocity'\), got 'deskewed'",
        ),
        ('compensation = "ego"', "compensation = 1", r"scene\.compensation: expected a string"),
        (
            'compensation = "ego"',
            'compensation = "constant-velocity"\nstart_s = 0.05',
            r"scene\.start_s: must be >= one scan interval \(1 / scene\.scan_rate_hz = 0\.1 s\)",
        ),
        (
            "residual_translation_sigma_m = [0.2, 0.2, 0.05]",
            "residual_translation_sigma_m = [0.02, -0.02, 0.01]",
            r"perturbation\.residual_translation_sigma_m: must be in \[0, 10\] m",
        ),
        (
            "residual_translation_sigma_m = [0.2, 0.2, 0.05]",
            "residual_translation_sigma_m = [0.02, 0.01]",
            r"perturbation\.residual_translation_sigma_m: expected 3 values",
        ),
        (
            "residual_rotation_sigma_deg = [0.1, 0.1, 0.5]",
            "residual_rotation_sigma_deg = [0.02, 0.02, 45.0]",
            r"perturbation\.residual_rotation_sigma_deg: must be in \[0, 10\] degrees",
        ),
    ],
)
def test_bad_compensation_or_residual_perturbation_is_named(old, new, message):
    with pytest.raises(RecipeError, match=r"r\.toml: " + message):
        parse_recipe(_text(**{old: new}), path="r.toml")


def test_compensation_and_residual_defaults_and_constant_velocity_from_one_interval_on():
    bare = parse_recipe(
        _text(
            **{
                'compensation = "ego"': "",
                "residual_translation_sigma_m = [0.2, 0.2, 0.05]": "",
                "residual_rotation_sigma_deg = [0.1, 0.1, 0.5]": "",
                "placement_scale = [0.05, 1.0]": "",
            }
        )
    )
    assert bare.scene.compensation == "ego"
    assert bare.perturbation.residual_translation_sigma_m == (0.02, 0.02, 0.01)
    assert bare.perturbation.residual_rotation_sigma_deg == (0.02, 0.02, 0.05)
    assert bare.perturbation.placement_scale == (1.0, 1.0)  # nothing drawn: the converged placement
    cv = parse_recipe(_text(**{'compensation = "ego"': 'compensation = "constant-velocity"\nstart_s = 0.1'}))
    assert cv.scene.compensation == "constant-velocity" and cv.scene.start_s == 0.1
    assert parse_recipe(_text(**{'compensation = "ego"': 'compensation = "none"\nstart_s = 0.0'})).scene.start_s == 0.0


def test_table_ii_recipes_are_ego_compensated_and_the_forest_variants_differ_only_in_compensation():
    for base in ("forest", "city", "residential"):
        for suffix in ("", "-mini"):
            assert load_recipe(GENERATORS / f"{base}{suffix}.toml").scene.compensation == "ego"
    for suffix in ("", "-mini"):
        for variant, mode in (("raw", "none"), ("cv", "constant-velocity")):
            ego = load_recipe(GENERATORS / f"forest{suffix}.toml").as_dict()
            other = load_recipe(GENERATORS / f"forest-{variant}{suffix}.toml").as_dict()
            assert other["scene"]["compensation"] == mode and other["dataset"]["name"] == f"forest-{variant}{suffix}"
            for d in (ego, other):  # same seed, scenes, scans and perturbations: only the mode and the name differ
                d["scene"].pop("compensation")
                d["dataset"].pop("name")
                d["dataset"].pop("description")
            assert other == ego


def test_control_recipe_is_a_static_ego_compensated_scene():
    for suffix in ("", "-mini"):
        r = load_recipe(GENERATORS / f"control-static{suffix}.toml")
        assert r.scene.compensation == "ego" and r.dataset.family == "scene"
        assert (
            r.scene.generator == "city"
            and r.scene.params["n_moving_cars"] == 0
            and r.scene.params["n_pedestrians"] == 0
        )
        assert r.split_sizes == {"test": r.splits.test}


def test_resolved_metadata_holds_only_the_sections_the_family_reads():
    from voxbench.families import FAMILIES
    from voxbench.recipes import _SECTIONS

    assert all(set(f.sections) <= set(_SECTIONS) for f in FAMILIES.values())
    generators = Path(__file__).resolve().parents[1] / "generators"
    objects = load_recipe(generators / "modelnet40-lidar-mini.toml").as_dict(used_only=True)
    assert "scene" not in objects and "perturbation" not in objects and objects["sensor"]["preset"] == "paper-matlab"
    scene = load_recipe(generators / "forest-mini.toml").as_dict(used_only=True)
    assert "objects" not in scene and "motion" not in scene and "perturbation" in scene
    assert set(load_recipe(generators / "forest-mini.toml").as_dict()) >= set(scene)  # the full record keeps all


def test_unknown_noise_draws_is_named_with_the_choices():
    text = (Path(__file__).resolve().parents[1] / "generators" / "modelnet40-lidar-mini.toml").read_text()
    assert 'noise_draws = "per-beam"' in text
    with pytest.raises(
        RecipeError, match=r"r\.toml: sensor: .*'noise_draws' must be one of \('per-return', 'per-beam'\)"
    ):
        parse_recipe(text.replace('"per-beam"', '"per-ray"'), path="r.toml")
