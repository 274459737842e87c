"""Table II's regeneration check (voxbench.regeneration.check_pair): a platform difference passes, another recipe fails."""

import re

import numpy as np
import pytest

from test_scan_table import tiny  # noqa: F401 (the module's tiny forest dataset, a fixture)
from voxbench.recipes import parse_recipe
from voxbench.regeneration import MEAN_ATOL_M, MIN_AGREEING_SHARE, RegenerationError, StoredSplit, check_pair
from voxbench.tasks import scan_pair


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    for name in ("HOME", "VOXBENCH_DATA_DIR", "VOXBENCH_CACHE_DIR"):
        monkeypatch.setenv(name, str(tmp_path / name.lower()))


def _check(recipe, pair, stored):
    check_pair(pair, stored, min_points=recipe.grid.min_points)


def test_the_stated_rule():
    assert MIN_AGREEING_SHARE == 0.99 and MEAN_ATOL_M == 1e-5


def test_a_platform_difference_passes(tiny):  # noqa: F811
    recipe, path = tiny
    pair = scan_pair(recipe, "test", 0)
    stored = StoredSplit.load(path, "test")
    rows = stored.rows_of[0]
    assert len(rows) >= 100  # one voxel is at most 1 %
    _check(recipe, pair, stored)
    # float rounding of every point: each mean off by a few micrometres
    stored.tasks["mean_ref"] = stored.tasks["mean_ref"] + 3e-6
    stored.tasks["mean_new"] = stored.tasks["mean_new"] - 4e-6
    _check(recipe, pair, stored)
    # a point on a voxel boundary fell on the other side: one voxel has one point more, its mean moved by 4 mm
    stored.tasks["count_new"] = stored.tasks["count_new"].copy()
    stored.tasks["count_new"][rows[7]] += 1
    stored.tasks["mean_new"][rows[7]] += 0.004
    _check(recipe, pair, stored)
    # ... or a voxel was dropped (one point too few) where the regenerated pair keeps it
    again = StoredSplit.load(path, "test")
    again.rows_of[0] = np.delete(again.rows_of[0], 11)
    _check(recipe, pair, again)


def test_many_voxels_that_differ_fail_naming_the_counts(tiny):  # noqa: F811
    recipe, path = tiny
    pair = scan_pair(recipe, "test", 1)
    stored = StoredSplit.load(path, "test")
    rows = stored.rows_of[1]
    n_bad = int(np.ceil(0.03 * len(rows)))  # 3 %
    stored.tasks["count_ref"] = stored.tasks["count_ref"].copy()
    stored.tasks["count_ref"][rows[:n_bad]] += 1
    expect = rf"frame 1: the regenerated pair and the dataset agree on {len(rows) - n_bad} of {len(rows)} voxels .*"
    expect += rf"at least 99% must.*: 0 kept here only, 0 in the dataset only, {n_bad} with other counts"
    with pytest.raises(RegenerationError, match=expect):
        _check(recipe, pair, stored)
    # a voxel of the same points whose mean moved by a tenth of a millimetre is not float rounding
    stored = StoredSplit.load(path, "test")
    stored.tasks["mean_ref"][rows[2], 0] += 1e-4
    with pytest.raises(RegenerationError, match="frame 1: the regenerated pair's mean_ref differs by 0.0001 m"):
        _check(recipe, pair, stored)


@pytest.mark.parametrize(
    "field, value",
    [
        ("residual_translation_sigma_m", "[0.03, 0.02, 0.01]"),  # another converged placement: poses differ
        ("seed", "4"),  # another scene, drive and scans
    ],
)
def test_another_recipe_fails(tiny, field, value):  # noqa: F811
    recipe, path = tiny
    text, n = re.subn(rf"(?m)^{field} = .*$", f"{field} = {value}", recipe.text)
    assert n == 1
    other = parse_recipe(text, path=recipe.path)
    assert other.as_dict() != recipe.as_dict()
    with pytest.raises(RegenerationError, match=r"frame 0: the regenerated pair's T_\w+ differs"):
        _check(recipe, scan_pair(other, "test", 0), StoredSplit.load(path, "test"))
