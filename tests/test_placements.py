"""Placements across the solve: the per-pair scale, the frames table's placement_sigma_m, the bands, the format."""

import re
from pathlib import Path

import numpy as np
import pytest

from voxbench import evaluation as ev
from voxbench.recipes import RecipeError, parse_recipe
from voxbench.tasks import pair_placements, placement_scale, unit_rng

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


def _recipe(name="forest-mini", **fields):
    text = (GENERATORS / f"{name}.toml").read_text()
    for key, value in fields.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    return parse_recipe(text, path=f"{name}.toml")


def test_a_constant_scale_draws_nothing_and_a_range_is_log_uniform_over_it():
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    assert placement_scale((1.0, 1.0), rng) == 1.0
    assert rng.bit_generator.state == state  # a recipe without a range draws what it drew before ranges existed
    draws = np.array([placement_scale((0.05, 1.0), np.random.default_rng(s)) for s in range(4000)])
    assert draws.min() >= 0.05 and draws.max() <= 1.0
    # log-uniform: log(s) uniform over [log 0.05, 0]; a quarter of the log range holds a quarter of the draws
    u = (np.log(draws) - np.log(0.05)) / -np.log(0.05)
    np.testing.assert_allclose(np.histogram(u, bins=4, range=(0, 1))[0] / len(u), 0.25, atol=0.03)
    # the same uniform gives the same factor: exp(log lo + u (log hi - log lo))
    u0 = np.random.default_rng(7).random()
    assert placement_scale((0.05, 1.0), np.random.default_rng(7)) == pytest.approx(0.05 * (1.0 / 0.05) ** u0, rel=1e-14)


def test_the_placement_error_is_the_residual_sigma_times_the_pairs_scale():
    recipe = _recipe()
    assert recipe.perturbation.placement_scale == (0.05, 1.0)
    p = pair_placements(recipe, "train", 3, np.eye(4))
    # replay the unit's stream: T_perturbation (6 normals), the scale (1 uniform), then T_residual (6 normals)
    rng = unit_rng(recipe, "train", 3, 4)
    rng.standard_normal(3), rng.standard_normal(3)
    scale = 0.05 * (1.0 / 0.05) ** rng.random()
    rng.standard_normal(3)  # the residual's angles
    shift = rng.standard_normal(3)
    assert p["placement_scale"] == pytest.approx(scale, rel=1e-14)
    assert p["placement_sigma_m"] == pytest.approx(0.2 * scale, rel=1e-14)
    np.testing.assert_allclose(p["T_residual"][:3, 3], scale * np.array([0.2, 0.2, 0.05]) * shift, rtol=1e-12)
    # and T_perturbation is drawn first, as before: the scan-level start of Table II does not move
    constant = pair_placements(_recipe(placement_scale="[1.0, 1.0]"), "train", 3, np.eye(4))
    np.testing.assert_array_equal(constant["T_perturbation"], p["T_perturbation"])
    assert constant["placement_scale"] == 1.0 and constant["placement_sigma_m"] == 0.2


def test_a_scale_range_upside_down_or_not_positive_is_refused_naming_the_field():
    with pytest.raises(RecipeError, match=r"perturbation\.placement_scale.*min <= max"):
        _recipe(placement_scale="[1.0, 0.5]")
    with pytest.raises(RecipeError, match=r"perturbation\.placement_scale"):
        _recipe(placement_scale="[0.0, 1.0]")


def test_placement_bands_cut_at_2_and_7_cm():
    sigma = [0.005, 0.02, 0.0200001, 0.07, 0.0700001, 0.2, np.nan]
    assert list(ev.placement_band(sigma)) == ["converged", "converged", "middle", "middle", "far", "far", ""]


def test_a_scene_dataset_stores_each_pairs_placement_sigma_and_is_format_3(tmp_path):
    from voxbench.data import FORMAT_VERSION, open_dataset
    from voxbench.generate import generate
    from voxbench.tasks import scan_pair

    recipe = _recipe(train="2", val="0", test="0", frames_per_sequence="2")
    generate(recipe, tmp_path / "f.h5", progress=False)
    with open_dataset(tmp_path / "f.h5") as ds:
        assert ds.metadata["format_version"] == FORMAT_VERSION == 3
        frames = ds["train"].frames()
        df = ds["train"].to_dataframe()
    for i in range(2):
        assert frames["placement_sigma_m"][i] == scan_pair(recipe, "train", i).placement_sigma_m
    np.testing.assert_array_equal(df["placement_sigma_m"], frames["placement_sigma_m"][df["frame"]])
    assert 0.01 <= frames["placement_sigma_m"].min() and frames["placement_sigma_m"].max() <= 0.2


def test_an_object_dataset_stays_format_2_and_a_format_2_scene_file_is_refused(tmp_path):
    import json

    import h5py

    from voxbench.data import DatasetFormatError, open_dataset
    from voxbench.generate import generate

    obj = parse_recipe((GENERATORS / "modelnet40-uniform-mini.toml").read_text(), path="m.toml")
    generate(obj, tmp_path / "m.h5", progress=False)
    with open_dataset(tmp_path / "m.h5") as ds:
        assert ds.metadata["format_version"] == 2  # no frames table: the same bytes as before format 3
    scene = _recipe(train="1", val="0", test="0", frames_per_sequence="1")
    generate(scene, tmp_path / "s.h5", progress=False)
    with h5py.File(tmp_path / "s.h5", "r+") as f:
        meta = json.loads(f.attrs["metadata"])
        meta["format_version"] = 2
        f.attrs["metadata"] = json.dumps(meta)
    with pytest.raises(DatasetFormatError, match=r"s\.h5.*format_version 2 with a frames table.*placement_sigma_m"):
        open_dataset(tmp_path / "s.h5")
