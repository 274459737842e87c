"""solve_scan_variants: several solve_scan_points of one scan pair, their common steps taken once.

Every variant's solution must equal, field by field, its solve_scan_points alone (the same options,
a fresh generator of the same stream, the same frame). The pairs are regenerated from the -mini
recipes: residential-mini's test frame 0 converges before ICET's step 7 (the filters run at 6),
forest-mini's test frame 0 does not (they run at 7).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path

import numpy as np
import pytest

from voxbench.scan.voxels import ScanSolution
from voxbench.scan.rebin import _Rebinner, keyframe_voxels
from voxbench.scan.filters import combine_filters, monitor_filter, sigma2_filter
from voxbench.scan.icet import solve_scan_points, solve_scan_variants

GENERATORS = Path(__file__).resolve().parents[1] / "generators"
SEED = 2024


@pytest.fixture(scope="module")
def pairs():
    """{recipe name: test pair 0} of residential-mini (filters at step 6) and forest-mini (at step 7)."""
    from voxbench.recipes import load_recipe
    from voxbench.tasks import scan_pair

    return {
        name: scan_pair(load_recipe(GENERATORS / f"{name}.toml"), "test", 0)
        for name in ("residential-mini", "forest-mini")
    }


def frame_rng(frame: int = 0) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(SEED, spawn_key=(frame,)))


def args(pair):
    return pair.points_ref, pair.points_new, pair.voxelization, pair.T_init


def assert_same(a: ScanSolution, b: ScanSolution, where: str) -> None:
    """Every field equal: arrays by dtype and value (NaN equal to NaN), the rest by type and ==."""
    for f in dataclasses.fields(ScanSolution):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and isinstance(y, np.ndarray), f"{where}: {f.name}"
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), f"{where}: {f.name}"
        else:
            assert type(x) is type(y) and x == y, f"{where}: {f.name}: {x!r} != {y!r}"


def check(pair, variants, *, frame=0, **common):
    """solve_scan_variants against each variant's solve_scan_points alone; returns (results, wall time s)."""
    start = time.perf_counter()
    res = solve_scan_variants(*args(pair), variants, rng_factory=lambda: frame_rng(frame), frame=frame, **common)
    wall = time.perf_counter() - start
    assert list(res) == list(variants)
    for name, v in variants.items():
        alone = solve_scan_points(*args(pair), **common, **v, rng=frame_rng(frame), frame=frame)
        assert_same(res[name].solution, alone, name)
        assert 0 < res[name].seconds <= wall
    return res, wall


def table_rows(pair) -> dict:
    """Table II's D2D rows: no rejection, 2-sigma, 2-sigma + a monitor filter (the DNN's place, around the
    sampled D2D), ICET's moving test + 2-sigma, Geman-McClure, the oracle."""
    from voxbench.scan.filters import oracle_filter

    dnn = combine_filters(sigma2_filter, monitor_filter(lambda batch: batch.d2d_sampled, 0.05))
    return {
        "none": {"voxel_filter": None},
        "sigma2": {"voxel_filter": sigma2_filter},
        "sigma2+dnn": {"voxel_filter": dnn},
        "moving": {"voxel_filter": sigma2_filter, "remove_moving": True},
        "kernel": {"robust_kernel": "geman-mcclure", "kernel_scale_m": 0.05},
        "oracle": {"voxel_filter": oracle_filter(pair.T_key_new, 0.05)},
    }


@pytest.mark.parametrize("name, filter_step", [("residential-mini", 6), ("forest-mini", 7)])
def test_the_table_rows_equal_their_solves_alone_with_the_filter_before_and_at_step_7(pairs, name, filter_step):
    res, _ = check(pairs[name], table_rows(pairs[name]))
    assert res["sigma2"].solution.filter_iteration == filter_step
    assert res["moving"].solution.moving is not None and res["kernel"].solution.weights is not None
    assert res["none"].solution.rejected is None and res["sigma2"].solution.rejected.any()


def test_a_filter_that_rejects_everything_fails_as_alone_and_the_others_go_on(pairs):
    pair = pairs["residential-mini"]
    reject_all = lambda voxels, prelim: np.zeros(len(voxels), dtype=bool)  # noqa: E731
    res, _ = check(pair, {"all": {"voxel_filter": reject_all}, "sigma2": {"voxel_filter": sigma2_filter}, "none": {}})
    assert "the voxel filter rejected" in res["all"].solution.failure
    assert res["sigma2"].solution.failure is None and res["none"].solution.failure is None


def test_max_iterations_reached_and_other_step_limits_as_alone(pairs):
    pair = pairs["forest-mini"]
    variants = {
        "3 steps": {"max_iterations": 3},
        "8 steps, filter at 7": {"max_iterations": 8, "voxel_filter": sigma2_filter},
        "filter at 2, moving from 1": {
            "filter_iteration": 2,
            "voxel_filter": sigma2_filter,
            "remove_moving": True,
            "moving_start_iteration": 1,
        },
        "moving from 1": {"remove_moving": True, "moving_start_iteration": 1},
        "filter at 0": {"filter_iteration": 0, "voxel_filter": sigma2_filter},
        "default": {},
    }
    res, _ = check(pair, variants)
    for key, n in (("3 steps", 3), ("8 steps, filter at 7", 8)):
        assert res[key].solution.iterations == n and not res[key].solution.converged
    assert res["filter at 0"].solution.filter_iteration == 0


def test_one_variant_is_its_solve_alone(pairs):
    check(pairs["residential-mini"], {"sigma2": {"voxel_filter": sigma2_filter, "remove_moving": True}})


def test_variants_apart_from_step_0_share_the_keyframe_and_equal_their_solves_alone(pairs):
    pair = pairs["residential-mini"]
    variants = {
        "tol": {"tol": 1e-4, "voxel_filter": sigma2_filter},
        "condition": {"condition_threshold": 1e-3},
        "min_points": {"min_points": 8, "voxel_filter": sigma2_filter},
        "kernel 10 cm": {"robust_kernel": "geman-mcclure", "kernel_scale_m": 0.1, "voxel_filter": sigma2_filter},
        "default": {"voxel_filter": sigma2_filter},
    }
    check(pair, variants, points_per_voxel=20)
    kf = keyframe_voxels(pair.points_ref, pair.voxelization)
    check(pair, {k: v for k, v in variants.items() if k != "min_points"}, keyframe=kf)


def test_each_filter_runs_once_per_variant_and_sees_no_other_filters_effects(pairs):
    pair = pairs["residential-mini"]
    calls, seen = [], []

    def counting(voxels, prelim, tag):
        calls.append(tag)
        return np.ones(len(voxels), dtype=bool)

    def vandal(voxels, prelim):  # changes everything it is given, in place
        for a in (voxels.mean_new, voxels.batch.points_new, voxels.batch.d2d_full, prelim.covariance, prelim.kept):
            a[...] = 0
        return sigma2_filter(voxels, prelim)

    def recorder(voxels, prelim):
        seen.append(
            [voxels.mean_new.copy(), voxels.batch.points_new.copy(), prelim.covariance.copy(), prelim.kept.copy()]
        )
        return sigma2_filter(voxels, prelim)

    a, b = functools.partial(counting, tag="a"), functools.partial(counting, tag="b")
    variants = {
        "a": {"voxel_filter": a},
        "a again": {"voxel_filter": a},
        "vandal": {"voxel_filter": vandal},
        "b at 3": {"voxel_filter": b, "filter_iteration": 3},
        "recorder": {"voxel_filter": recorder},
        "none": {},
    }
    check(pair, variants)  # then each variant once alone
    assert sorted(calls) == ["a", "a", "a", "a", "b", "b"]
    assert len(seen) == 2
    for x, y in zip(*seen):
        assert np.array_equal(x, y, equal_nan=True)


def test_own_generators_and_strided_batches_equal_their_solves_alone(pairs):
    pair = pairs["residential-mini"]
    dnn = combine_filters(sigma2_filter, monitor_filter(lambda batch: batch.d2d_sampled, 0.05))
    variants = {
        "seed 1": {"voxel_filter": dnn, "rng": np.random.default_rng(1)},
        "seed 1 again": {"voxel_filter": dnn, "rng": np.random.default_rng(1)},
        "seed 2": {"voxel_filter": dnn, "rng": np.random.default_rng(2)},
        "strided": {"voxel_filter": dnn},
        "strided 30": {"voxel_filter": dnn, "points_per_voxel": 30},
    }
    res = solve_scan_variants(*args(pair), variants, frame=3)
    for name, v in variants.items():
        seed = {"seed 1": 1, "seed 1 again": 1, "seed 2": 2}.get(name)
        own = {**v, "rng": None if seed is None else np.random.default_rng(seed)}
        assert_same(res[name].solution, solve_scan_points(*args(pair), **own, frame=3), name)


def test_bad_options_raise_before_any_filter_runs(pairs):
    pair = pairs["residential-mini"]
    calls = []

    def counting(voxels, prelim):
        calls.append(1)
        return np.ones(len(voxels), dtype=bool)

    ok = {"voxel_filter": counting}
    with pytest.raises(TypeError, match="unknown option 'moving'"):
        solve_scan_variants(*args(pair), {"ok": ok, "bad": {"moving": True}})
    with pytest.raises(ValueError, match="filter_iteration must be in"):
        solve_scan_variants(*args(pair), {"ok": ok, "bad": {"voxel_filter": counting, "filter_iteration": 30}})
    with pytest.raises(ValueError, match="rng_factory is given"):
        solve_scan_variants(*args(pair), {"ok": ok}, rng=frame_rng(), rng_factory=frame_rng)
    with pytest.raises(ValueError, match="one rng serves two variants"):
        solve_scan_variants(*args(pair), {"ok": ok, "again": {}}, rng=frame_rng())
    assert calls == []
    assert solve_scan_variants(*args(pair), {}) == {}


def test_a_rebinner_copy_fills_its_margin_apart():
    rng = np.random.default_rng(0)
    from voxbench.voxels import CartesianGrid

    points = rng.uniform(-5, 5, (4000, 3))
    vox = CartesianGrid(edge_m=1.0, min_points=2).fit(points)
    kf = keyframe_voxels(points, vox)
    rebin = _Rebinner(kf, points, np.eye(4))
    rebin.at(np.eye(3), np.zeros(3))
    twin = rebin.copy()
    twin.at(np.eye(3), np.array([0.001, 0.0, 0.0]))  # a small move: the margin is computed, the re-bin partial
    assert twin.ref["margin"] is not None and rebin.ref["margin"] is None
    assert twin.full_rebins == rebin.full_rebins == 1


def test_the_shared_steps_are_taken_once(pairs, monkeypatch):
    pair = pairs["residential-mini"]
    placements = []
    at = _Rebinner.at

    def counted(self, R, t):
        placements.append(1)
        return at(self, R, t)

    monkeypatch.setattr(_Rebinner, "at", counted)
    solve_scan_variants(*args(pair), table_rows(pair), rng_factory=frame_rng)
    shared = len(placements)
    placements.clear()
    for v in table_rows(pair).values():
        solve_scan_points(*args(pair), **v, rng=frame_rng())
    assert shared <= 0.7 * len(placements)
