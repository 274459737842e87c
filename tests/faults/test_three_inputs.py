"""Round 4's three inputs that were accepted: a class named twice in a recipe, ``VOXBENCH_DEBUG=0``, and a
non-finite or non-positive number for ``voxbench train``'s and ``sweep``'s options. Each is one named error,
exit 2, and nothing written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from voxbench.cli import main
from voxbench.recipes import RecipeError, parse_recipe

GENERATORS = Path(__file__).resolve().parents[2] / "generators"


def _objects_recipe(tmp_path: Path, classes: str | None) -> Path:
    """modelnet40-lidar-mini cut to 2 test tasks, with ``classes = <classes>`` in [objects] when given."""
    text = (GENERATORS / "modelnet40-lidar-mini.toml").read_text()
    for key, value in dict(train=0, val=0, test=2, shard_size=2).items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    if classes is not None:
        text = text.replace('source = "procedural"', f'source = "procedural"\nclasses = {classes}')
    path = tmp_path / "objects.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "classes, message",
    [
        ('["chair", "chair"]', "objects.classes: names 'chair' more than once"),
        ('["chair", "table", "chair", "table"]', "names 'chair', 'table' more than once"),
        ('["chair", 3]', "objects.classes: must be class names"),
        ('["chair", ""]', "objects.classes: must be class names"),
    ],
)
def test_a_class_named_twice_or_not_a_name_is_refused_at_load_time(tmp_path, classes, message):
    recipe = _objects_recipe(tmp_path, classes)
    with pytest.raises(RecipeError, match=re.escape(message)):
        parse_recipe(recipe.read_text(), path=str(recipe))


def test_generate_of_a_recipe_naming_a_class_twice_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("VOXBENCH_DEBUG", raising=False)
    out = tmp_path / "out" / "x.h5"
    assert main(["generate", str(_objects_recipe(tmp_path, '["chair", "chair"]')), "-o", str(out), "-q"]) == 2
    assert "objects.classes: names 'chair' more than once" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("value", ["0", "false", "no", "off", "", " FALSE "])
def test_voxbench_debug_off_values_print_one_line_not_a_traceback(tmp_path, capsys, monkeypatch, value):
    monkeypatch.setenv("VOXBENCH_DEBUG", value)
    assert main(["generate", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("voxbench generate: error: ") and "recipe file not found" in err and len(err.splitlines()) == 1
    )


@pytest.mark.parametrize("value", ["1", "true", "yes", "On"])
def test_voxbench_debug_on_values_show_the_traceback(tmp_path, monkeypatch, value):
    monkeypatch.setenv("VOXBENCH_DEBUG", value)
    with pytest.raises(RecipeError):
        main(["generate", str(tmp_path / "nope.toml")])


def test_an_unknown_voxbench_debug_value_is_named_and_nothing_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VOXBENCH_DEBUG", "verbose")
    out = tmp_path / "out" / "x.h5"
    assert main(["generate", str(_objects_recipe(tmp_path, None)), "-o", str(out), "-q"]) == 2
    assert "VOXBENCH_DEBUG='verbose': expected 1, true, yes or on" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


TRAIN_OPTIONS = [
    ("--max-seconds", "nan"),
    ("--max-seconds", "inf"),
    ("--max-seconds", "-5"),
    ("--max-seconds", "0"),
    ("--max-seconds", "1e400"),
    ("--epochs", "0"),
    ("--epochs", "-1"),
    ("--patience", "0"),
    ("--max-train-tasks", "-3"),
    ("--iterations", "0"),
    ("--seed", "-1"),
]


@pytest.mark.parametrize("option, value", TRAIN_OPTIONS)
def test_train_refuses_a_bad_number_before_any_work(object_dataset, tmp_path, capsys, option, value):
    out = tmp_path / "ckpt"
    argv = ["train", "baselines/pointnet", "--data", str(object_dataset), "--out", str(out), f"{option}={value}"]
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert f"argument {option}" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-2"])
def test_sweep_refuses_a_max_frames_below_one(tmp_path, capsys, value):
    out = tmp_path / "sweeps"
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "speed", "--quick", "--out", str(out), f"--max-frames={value}"])
    assert exit_.value.code == 2 and "argument --max-frames: must be at least 1" in capsys.readouterr().err
    assert not out.exists()
