"""A tiny forest scene dataset that several test modules generate (a module of its own: the suite has several
``conftest.py``, so ``from conftest import`` is ambiguous)."""

from pathlib import Path

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


def generate_tiny_forest(folder: Path, **splits):
    """forest-mini on a small stretch of forest (60 m by 30 m) with the given split sizes and ``shard_size``,
    ``frames_per_sequence``, written as ``folder/tiny-forest.toml`` and generated into ``folder/tiny-forest.h5``
    -> (recipe, dataset path)."""
    import re

    from voxbench.generate import generate
    from voxbench.recipes import load_recipe

    text = (GENERATORS / "forest-mini.toml").read_text()
    text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
    for key, value in splits.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    (folder / "tiny-forest.toml").write_text(text)
    recipe = load_recipe(folder / "tiny-forest.toml")
    path = folder / "tiny-forest.h5"
    generate(recipe, path, progress=False)
    return recipe, path
