"""Table II's rows cache (voxbench.scan.row_cache): an unchanged row is read back as computed, a changed one is not,
and adding a row computes that row only."""

import functools
import json

import numpy as np
import pandas as pd
import pytest

from voxbench.scan import row_cache
from voxbench.scan.filters import sigma2_filter, standard_filters
from voxbench.scan.names import D2D_NONE, D2D_SIGMA2
from voxbench.scan.table import run_scan_table

ERRORS = ["frame", "method", "forward_m", "lateral_m", "translation_m", "rotation_rad", "n_voxels", "n_rejected"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from tiny_forest import generate_tiny_forest

    return generate_tiny_forest(
        tmp_path_factory.mktemp("row-cache"), train=0, val=0, test=2, shard_size=1, frames_per_sequence=2
    )


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "scan_rows"


def _run(tiny, filters, peers=()):
    recipe, path = tiny
    return run_scan_table(recipe, filters=filters, peers=peers, dataset=path, progress=False, floor=True)


def test_a_second_run_reads_every_row_back_equal_and_says_so(tiny, cache):
    filters = standard_filters(None, early_iterations=())
    first = _run(tiny, filters, peers=("small_gicp-gicp",))
    assert first.attrs["rows_reused"] == 0 and first.attrs["rows_computed"] == len(first)
    second = _run(tiny, filters, peers=("small_gicp-gicp",))
    assert second.attrs["rows_reused"] == len(second) and second.attrs["rows_computed"] == 0
    pd.testing.assert_frame_equal(first, second)  # times too: a reused row is the row as it ran
    for key in first.attrs["poses"]:
        np.testing.assert_array_equal(first.attrs["poses"][key], second.attrs["poses"][key])
    both = pd.concat([first, second], ignore_index=True)  # frames with poses concatenate (as the leaderboard's CSV)
    assert len(both) == 2 * len(first)


def test_adding_a_row_computes_it_alone_and_it_equals_an_uncached_run(tiny, cache, monkeypatch):
    _run(tiny, {D2D_NONE: None})
    both = _run(tiny, {D2D_NONE: None, D2D_SIGMA2: standard_filters(None)[D2D_SIGMA2]})
    assert both.attrs["rows_reused"] == 2 + 2  # the floor and the no-rejection row of both frames
    assert both.attrs["rows_computed"] == 2
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", "")  # no cache at all
    fresh = _run(tiny, {D2D_NONE: None, D2D_SIGMA2: standard_filters(None)[D2D_SIGMA2]})
    pd.testing.assert_frame_equal(both[ERRORS], fresh[ERRORS])


def test_another_setting_of_a_row_is_another_entry(tiny, cache):
    _run(tiny, {D2D_SIGMA2: standard_filters(None)[D2D_SIGMA2]})
    other = _run(tiny, {D2D_SIGMA2: (standard_filters(None)[D2D_SIGMA2], {"filter_iteration": 2})})
    assert other.attrs["rows_computed"] == 2  # the same name, another iteration: computed
    k3 = _run(tiny, {D2D_SIGMA2: row_cache_partial(3.0)})
    assert k3.attrs["rows_computed"] == 2


def row_cache_partial(k):
    from voxbench.scan.filters import _Fixed

    return _Fixed(functools.partial(sigma2_filter, k=k))


def test_a_truncated_or_foreign_entry_is_computed_again(tiny, cache):
    first = _run(tiny, {D2D_NONE: None})
    entries = sorted(cache.glob("*.json"))
    assert len(entries) == 4  # floor and row, two frames
    for path in entries[:2]:
        path.write_text(path.read_text()[:40])  # cut mid-way, as a crash would leave a non-atomic write
    entries[2].write_text(json.dumps({"format": "something else", "value": {}}))
    again = _run(tiny, {D2D_NONE: None})
    assert again.attrs["rows_computed"] == 3 and again.attrs["rows_reused"] == 1
    pd.testing.assert_frame_equal(first[ERRORS], again[ERRORS])


def test_keys_change_with_the_code_the_dataset_and_the_row(monkeypatch):
    a = row_cache.entry_key("recipe text", 0, D2D_SIGMA2, {"filter_iteration": 7})
    assert a == row_cache.entry_key("recipe text", 0, D2D_SIGMA2, {"filter_iteration": 7})
    assert a != row_cache.entry_key("recipe text", 0, D2D_SIGMA2, {"filter_iteration": 2})
    assert a != row_cache.entry_key("recipe text!", 0, D2D_SIGMA2, {"filter_iteration": 7})
    assert a != row_cache.entry_key("recipe text", 1, D2D_SIGMA2, {"filter_iteration": 7})
    monkeypatch.setattr(row_cache, "code_digest", lambda: "another version of the code")
    assert a != row_cache.entry_key("recipe text", 0, D2D_SIGMA2, {"filter_iteration": 7})


def test_what_cannot_be_keyed_is_not_cached():
    assert row_cache.entry_key(lambda voxels, solution: None) is None  # a lambda has no stable name
    assert row_cache.token(sigma2_filter) == "voxbench.scan.filters.sigma2_filter"
    assert row_cache.token(functools.partial(sigma2_filter, k=3)) != row_cache.token(sigma2_filter)
