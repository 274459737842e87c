"""Generation inputs: empty splits fail naming why, split sizes are bounded, every scene parameter is typed and
ranged, and a degenerate mesh is named by its file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from voxbench.cli import main
from voxbench.recipes import MAX_SPLIT_UNITS, RecipeError, load_recipe, parse_recipe
from voxbench.scenes.registry import SCENE_GENERATORS, scene_params

GENERATORS = Path(__file__).resolve().parents[2] / "generators"


def _forest(tmp_path, name: str, **replace) -> Path:
    """A one-scan-pair forest recipe (60 x 30 m scene) with ``replace`` {old text: new text} applied."""
    text = (GENERATORS / "forest-mini.toml").read_text()
    for key, value in dict(train=0, val=0, test=1, shard_size=1, frames_per_sequence=1).items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
    text = text.replace('name = "forest-mini"', f'name = "{name}"')
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "name, replace, why",
    [
        ("min-points", {"min_points = 50": "min_points = 100000"}, "1 keyframe without a voxel of 100000 points"),
        (
            "one-column",
            {
                'overrides = { noise_draws = "per-beam" }': 'overrides = { noise_draws = "per-beam", columns_per_turn = 1 }'
            },
            "1 keyframe without a voxel of 50 points",
        ),
    ],
)
def test_a_recipe_whose_split_comes_out_empty_fails_and_says_why(tmp_path, capsys, monkeypatch, name, replace, why):
    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)
    recipe = _forest(tmp_path, name, **replace)
    out = tmp_path / f"{name}.h5"
    assert main(["generate", str(recipe), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    version = load_recipe(recipe).dataset.version
    assert f"split 'test' of dataset voxbench/{name}-v{version} has no tasks (it is empty; dropped: {why})" in err
    assert "Traceback (most recent call last)" not in err and not out.exists()


def _collinear_off(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("OFF\n4 2 0\n0 0 0\n1 1 1\n2 2 2\n3 3 3\n3 0 1 2\n3 1 2 3\n")


def _one_test_mesh_recipe(modelnet: Path, recipe: Path) -> Path:
    """modelnet40-uniform-mini on the ModelNet40 folder ``modelnet``, one test task and no train or val, at ``recipe``."""
    text = (GENERATORS / "modelnet40-uniform-mini.toml").read_text()
    text = text.replace('source = "procedural"', f'source = "{modelnet}"')
    text = re.sub(r"(?m)^(train|val) = .*$", r"\1 = 0", text)
    recipe.write_text(re.sub(r"(?m)^test = .*$", "test = 1", text))
    return recipe


def test_a_mesh_of_collinear_triangles_is_named_by_its_file(tmp_path, capsys, monkeypatch):
    from voxbench.scenes.modelnet import ModelNetError, load_off

    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)
    bad = tmp_path / "ModelNet40" / "line" / "test" / "line_0001.off"
    _collinear_off(bad)
    for k in (2, 3):  # train/ needs two meshes (train and val take theirs from it)
        _collinear_off(tmp_path / "ModelNet40" / "line" / "train" / f"line_000{k}.off")
    with pytest.raises(ModelNetError, match=re.escape(f"{bad}: every one of its 2 faces is degenerate (zero area")):
        load_off(bad)
    recipe = _one_test_mesh_recipe(tmp_path / "ModelNet40", tmp_path / "collinear.toml")
    assert main(["generate", str(recipe), "-o", str(tmp_path / "c.h5"), "-q"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: every one of its 2 faces is degenerate" in err and "Probabilities contain NaN" not in err


def test_an_off_mesh_that_is_a_fifo_is_refused_by_name_not_waited_on(tmp_path, capsys, monkeypatch):
    """A FIFO where a mesh should be blocked the read (the generation hung): it is refused before it is opened."""
    import os

    from voxbench.scenes.modelnet import ModelNetError, load_off

    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)
    fifo = tmp_path / "ModelNet40" / "chair" / "test" / "chair_0001.off"
    fifo.parent.mkdir(parents=True)
    os.mkfifo(fifo)
    for k in (2, 3):
        _collinear_off(tmp_path / "ModelNet40" / "chair" / "train" / f"chair_000{k}.off")
    with pytest.raises(ModelNetError, match=re.escape(f"{fifo}: OFF mesh is a FIFO (named pipe), not a regular file")):
        load_off(fifo)
    with pytest.raises(ModelNetError, match="OFF mesh is a character device"):
        load_off("/dev/zero")
    recipe = _one_test_mesh_recipe(tmp_path / "ModelNet40", tmp_path / "fifo.toml")
    assert main(["generate", str(recipe), "-o", str(tmp_path / "f.h5"), "-q"]) == 2
    assert f"{fifo}: OFF mesh is a FIFO" in capsys.readouterr().err


def test_sample_surface_of_a_mesh_without_area_says_so():
    import numpy as np
    import trimesh

    from voxbench.tasks import sample_surface

    line = trimesh.Trimesh(np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]]), np.array([[0, 1, 2]]), process=False)
    with pytest.raises(ValueError, match=r"no surface to sample \(1 triangles, total area 0 m\^2"):
        sample_surface(line, 10, np.random.default_rng(0))


def test_split_sizes_are_bounded(tmp_path):
    text = (GENERATORS / "modelnet40-uniform-mini.toml").read_text()
    with pytest.raises(
        RecipeError, match=rf"splits.test: must be at most {MAX_SPLIT_UNITS:,} units.*got 1,000,000,000,000"
    ):
        parse_recipe(re.sub(r"(?m)^test = .*$", "test = 1000000000000", text), path="big.toml")
    with pytest.raises(RecipeError, match=r"splits.test: expected an integer, got 1000000000000.0"):
        parse_recipe(re.sub(r"(?m)^test = .*$", "test = 1e12", text), path="big.toml")
    with pytest.raises(RecipeError, match=r"splits.shard_size: must be in \[1, 100,000\]"):
        parse_recipe(re.sub(r"(?m)^shard_size = .*$", "shard_size = 1000000", text), path="big.toml")


@pytest.mark.parametrize(
    "params, message",
    [
        ("{ length_m = -80.0 }", r"scene.params.length_m: must be in \[20, 5000\] m, got -80.0"),
        ('{ length_m = "long" }', r"scene.params.length_m: expected a number m, got 'long'"),
        ("{ n_logs = 2.5 }", r"scene.params.n_logs: expected an integer, got 2.5"),
        ("{ n_logs = true }", r"scene.params.n_logs: expected an integer, got True"),
        ("{ tree_height_m = [20.0, 9.0] }", r"scene.params.tree_height_m: expected \[min, max\] with min <= max"),
        ("{ tree_height_m = 9.0 }", r"scene.params.tree_height_m: expected \[min, max\], two numbers m, got 9.0"),
        ("{ conifer_fraction = 1.5 }", r"scene.params.conifer_fraction: must be in \[0, 1\], got 1.5"),
        ("{ leaf_size_m = nan }", r"scene.params.leaf_size_m: must be in \[0.01, 5\] m, got nan"),
    ],
)
def test_scene_params_are_typed_and_ranged_at_load_time(params, message):
    text = (GENERATORS / "forest-mini.toml").read_text().replace("params = { length_m = 80.0 }", f"params = {params}")
    with pytest.raises(RecipeError, match=r"^forest.toml: " + message):
        parse_recipe(text, path="forest.toml")


@pytest.mark.parametrize("generator", SCENE_GENERATORS)
def test_every_scene_keyword_declares_a_unit_and_a_range_that_holds_its_default(generator):
    params = scene_params(generator)
    assert params
    for key, (default, spec) in params.items():
        values = default if isinstance(default, tuple) else (default,)
        assert all(spec.low <= v <= spec.high for v in values), (key, default, spec)
        suffix = {"_m": "m", "_mps": "m/s", "_s": "s"}
        named = next((unit for end, unit in suffix.items() if key.endswith(end)), None)
        assert spec.unit == named if named else spec.unit in ("1", "count"), (key, spec.unit)
        assert (spec.unit == "count") == all(isinstance(v, int) for v in values), key
