"""The compiled per-return kernels (voxbench.sim.returns) give the numpy path's scan bit for bit."""

import numpy as np
import pytest

from voxbench import exact
from voxbench.sim import lidar, returns
from voxbench.sim.draws import _beam_normal, _beam_uniforms, _box_muller_polar
from voxbench.sim.lidar import _FIELDS, simulate_scan
from tests.sim.test_lidar_only_actors import box_scene, sensor
from tests.sim.test_lidar_per_beam import PATH

NO_DROPOUT = {"dropout_prob": 0.0, "dropout_range_coef": 0.0, "dropout_incidence_coef": 0.0}
NO_NOISE = {"range_noise_m": 0.0, "range_noise_per_m": 0.0, "range_noise_incidence_m": 0.0}
# lasers 0-3 biased by -40 m: their reported ranges are clamped at 0
CLAMPED = {"range_bias_m": np.r_[np.full(4, -40.0), np.linspace(-0.01, 0.01, 20)]}


def both_paths(monkeypatch, lidar_model, **kwargs):
    """The scan by the numpy code and by the kernels (which must be called), and each path's rng state after."""
    calls = []
    for name in ("select_chunk", "fill_block"):
        kernel = getattr(returns, name)
        monkeypatch.setattr(returns, name, lambda *a, _k=kernel, _n=name: (calls.append(_n), _k(*a))[1])
    scans, states = [], []
    for compiled in (False, True):
        monkeypatch.setattr(lidar, "COMPILED_RETURNS", compiled)
        rng = np.random.default_rng(5)
        scans.append(simulate_scan(box_scene(), lidar_model, PATH, 0.1, rng, **kwargs))
        states.append(rng.bit_generator.state)
        assert bool(calls) == compiled
    return scans, states


def assert_same_scan(numpy_scan, compiled_scan):
    for name in _FIELDS + ("no_return",):
        a, b = getattr(numpy_scan, name), getattr(compiled_scan, name)
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(b, a, err_msg=name)
        assert np.array_equal(np.signbit(b), np.signbit(a)), name  # -0.0 and +0.0 too


@pytest.mark.parametrize("draws", ["per-return", "per-beam"])
@pytest.mark.parametrize(
    "changes",
    [
        {},
        NO_DROPOUT,
        NO_NOISE,
        {**NO_NOISE, "range_bias_m": np.zeros(24)},
        {"range_noise_incidence_m": 0.0},
        {"min_range_m": 0.0},
        {"min_range_m": 3.0},
        CLAMPED,
        {**NO_NOISE, **CLAMPED},
        {"global_shutter": True},
    ],
    ids=[
        "default",
        "no-dropout",
        "no-noise",
        "no-noise-no-bias",
        "no-incidence-term",
        "no-min-range",
        "min-range-3",
        "clamped",
        "clamped-no-noise",
        "global-shutter",
    ],
)
def test_the_kernels_give_the_numpy_scan_bit_for_bit(monkeypatch, draws, changes):
    (numpy_scan, compiled_scan), (s0, s1) = both_paths(monkeypatch, sensor(noise_draws=draws, **changes))
    assert len(numpy_scan) > 3000 and (numpy_scan.actor >= 0).sum() > 100
    assert_same_scan(numpy_scan, compiled_scan)
    assert s0 == s1
    if changes is CLAMPED:
        assert (numpy_scan.range_m[numpy_scan.ring < 4] == 0).mean() > 0.9


@pytest.mark.parametrize("draws", ["per-return", "per-beam"])
@pytest.mark.parametrize("threads", [1, 2])
def test_many_blocks_and_chunks_on_threads_give_the_numpy_scan(monkeypatch, draws, threads):
    # 24 lasers x 720 columns in 30 blocks of 24 columns, each cast in 4 chunks on 2 threads
    monkeypatch.setattr(lidar, "BLOCK_BEAMS", 24 * 24)
    (numpy_scan, compiled_scan), _ = both_paths(monkeypatch, sensor(noise_draws=draws), threads=threads)
    assert_same_scan(numpy_scan, compiled_scan)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("dropout", [True, False])
def test_only_actors_gives_the_numpy_scan(monkeypatch, threads, dropout):
    for draws in ("per-return", "per-beam"):
        model = sensor(noise_draws=draws, **({} if dropout else NO_DROPOUT))
        (numpy_scan, compiled_scan), _ = both_paths(monkeypatch, model, threads=threads, only_actors=True)
        assert len(numpy_scan) > 100 and np.all(numpy_scan.actor == 0)
        assert_same_scan(numpy_scan, compiled_scan)


@pytest.mark.parametrize(
    "window",
    [{"columns": (200, 355)}, {"columns": (600, 100)}, {"columns": (200, 355), "lasers": [2, 3, 4, 9, 10, 17]}],
    ids=["columns", "across-the-seam", "columns-and-lasers"],
)
def test_windows_of_beams_give_the_numpy_scan(monkeypatch, window):
    monkeypatch.setattr(lidar, "BLOCK_BEAMS", 24 * 16)
    (numpy_scan, compiled_scan), _ = both_paths(monkeypatch, sensor(noise_draws="per-beam"), threads=2, **window)
    assert len(numpy_scan) > 300
    assert_same_scan(numpy_scan, compiled_scan)


def test_sub_rays_keep_the_numpy_path(monkeypatch):
    model = sensor(subrays=3, beam_divergence_rad=0.003)
    monkeypatch.setattr(returns, "fill_block", lambda *a: pytest.fail("sub-rays must not use the kernels"))
    monkeypatch.setattr(returns, "select_chunk", lambda *a: pytest.fail("sub-rays must not use the kernels"))
    assert len(simulate_scan(box_scene(), model, PATH, 0.1, np.random.default_rng(5))) > 5000


def test_beam_draws_equal_the_numpy_draws_including_the_extreme_uniforms():
    key, beams = 0x0123456789ABCDEF, np.r_[np.arange(2000), 2**40 + np.arange(50)]
    for stream in (0, 1, 2):
        u = _beam_uniforms(key, beams, stream)
        np.testing.assert_array_equal([returns._beam_uniform(np.uint64(key), b, stream) for b in beams], u)
    none_i, none_f = np.zeros(0, np.int64), np.zeros(0, np.float32)
    z = _beam_normal(key, beams)
    np.testing.assert_array_equal(returns._standard_normals(beams, none_i, True, np.uint64(key), none_f), z)
    # u = 0 (radius -0.0: sqrt(-2 log 1)), the largest uniform below 1, and the sine branch (per-return draws)
    edge = np.array([0.0, 2.0**-24, 0.5, 1.0 - 2.0**-24], np.float32)
    rad, theta = _box_muller_polar(edge.copy(), edge[::-1].copy())
    want = np.r_[exact.cos(theta) * rad, exact.sin(theta) * rad]
    at = np.arange(8, dtype=np.int64)
    got = returns._standard_normals(at, at, False, np.uint64(0), np.r_[edge, edge[::-1]])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
