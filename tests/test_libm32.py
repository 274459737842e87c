"""voxbench.kernels.libm32: float32(libm(float64(x))) bit for bit, over the float32 arguments a sweep makes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from voxbench.kernels import libm32


@njit(cache=True)
def _libm(which, x, use_sin):
    out = np.empty(x.shape[0], np.float32)
    for i in range(x.shape[0]):
        t = np.float64(x[i])
        if which == 0:
            out[i] = math.acos(t)
        elif which == 1:
            out[i] = math.tan(t)
        elif which == 2:
            out[i] = math.log(t)
        else:
            out[i] = math.sin(t) if use_sin else math.cos(t)
    return out


def _floats(lo: float, hi: float, stride: int = 1) -> np.ndarray:
    """Every ``stride``-th float32 from lo to hi (both >= 0), as their bit patterns count them."""
    a, b = np.array([lo, hi], np.float32).view(np.uint32)
    return np.arange(a, b + 1, stride, dtype=np.uint32).view(np.float32)


def _same(got: np.ndarray, want: np.ndarray) -> None:
    differ = np.flatnonzero(got.view(np.uint32) != want.view(np.uint32))
    assert len(differ) == 0, f"{len(differ)} differ, first at {got[differ[:3]]} vs {want[differ[:3]]}"


def _run(fn, x, *extra):
    out = np.empty(len(x), np.float32)
    fn(x, *extra, out)
    return out


def test_box_muller_arguments_every_one():
    """log of every 1 - u and cos, sin of every 2 pi u, u the 2^24 uniforms of a draw."""
    u = np.arange(2**24, dtype=np.float32) * np.float32(2.0**-24)
    radius = np.float32(1.0) - u
    _same(_run(libm32.log_f32, radius), _libm(2, radius, False))
    theta = u * np.float32(2.0 * math.pi)
    none = np.zeros(0, np.bool_)
    _same(_run(libm32.trig_f32, theta, none), _libm(3, theta, False))
    _same(_run(libm32.trig_f32, theta, np.ones(len(theta), np.bool_)), _libm(3, theta, True))


@pytest.mark.parametrize("offset", [0, 17])
def test_incidence_arguments(offset):
    """acos over [0, 1] and tan over [0, 85 degrees]: every 61st float32 (another start per run)."""
    c = _floats(0.0, 1.0, 61)[offset:]
    _same(_run(libm32.acos_f32, c), _libm(0, c, False))
    t = _floats(0.0, math.radians(85.0), 61)[offset:]
    _same(_run(libm32.tan_f32, t), _libm(1, t, False))


def test_outside_the_polynomials_the_c_library_answers():
    x = np.array([np.nan, -0.5, 1.5, -0.0, 0.0, 1.0, 1e-40, np.inf, -np.inf, 9.0, -7.9, 3e38], np.float32)
    with np.errstate(invalid="ignore"):
        _same(_run(libm32.acos_f32, x), _libm(0, x, False))
        _same(_run(libm32.tan_f32, x), _libm(1, x, False))
        _same(_run(libm32.trig_f32, x, np.zeros(0, np.bool_)), _libm(3, x, False))
        _same(_run(libm32.trig_f32, x, np.ones(len(x), np.bool_)), _libm(3, x, True))
        _same(_run(libm32.log_f32, x), _libm(2, x, False))


def test_a_wrong_result_would_be_seen():
    c = _floats(0.25, 0.75, 9973)
    got = _run(libm32.acos_f32, c)
    got[len(got) // 2] = np.nextafter(got[len(got) // 2], np.float32(2))
    with pytest.raises(AssertionError):
        _same(got, _libm(0, c, False))
