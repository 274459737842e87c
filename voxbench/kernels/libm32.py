"""The float32 elementary functions of a sweep, equal bit for bit to the C library's, in vectorised loops.

A sweep's per-return fields need ``acos`` (the incidence), ``tan`` (the range noise) and ``log`` / ``cos`` /
``sin`` (Box-Muller), each as ``float32(libm(float64(x)))`` (:mod:`voxbench.exact`'s rule). glibc's scalar
calls cost 10-25 ns each and cannot be vectorised. Here each function is a polynomial in float64 whose error
is far below a float32's rounding step, evaluated in a loop LLVM vectorises, and rounded once:

- the float64 value ``v`` is within ``_REL * |v| + _ABS`` of the true value (the series and their remainders
  below), and glibc's within one float64 ulp of it;
- where ``v`` minus and plus that margin round to the same float32, every value between them does, glibc's
  among them: that float32 is the result;
- anywhere else (one call in millions: the true value within 1e-13 of a float32 rounding boundary) and outside
  the polynomials' domains (NaN, negative arguments), the C library is called, as before.

So the results are the C library's, on any CPU; the tests compare them over every float32 of the arguments'
domains (``tests/test_libm32.py``). ``out`` must not share memory with ``x`` (the C library's calls read ``x``
after the vectorised pass has written ``out``). No ``fastmath``: the error bounds assume IEEE rounding of each operation; ``error_model="numpy"`` (a division by
zero gives IEEE's inf, not Python's exception) keeps the loops free of branches, so LLVM vectorises them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["acos_f32", "tan_f32", "log_f32", "trig_f32"]

# |v - f(x)| <= _REL |v| + _ABS: about 100 times the polynomials' own error bound (a few float64 ulps)
_REL = 1e-13
_ABS = 1e-24

# asin(a) = a sum_n c_n a^(2n) for a <= 1/2: the remainder after n = 25 is below 3e-18 a
_ASIN = tuple(math.factorial(2 * n) / (4**n * math.factorial(n) ** 2 * (2 * n + 1)) for n in range(26))
# log(f) = 2 s sum_k s^(2k) / (2k + 1), s = (f - 1) / (f + 1), |s| <= 0.1716: remainder after k = 10 below 1e-18
_ATANH = tuple(1.0 / (2 * k + 1) for k in range(11))
# sin(r) = r sum_k (-1)^k r^(2k) / (2k + 1)!, cos(r) = sum_k (-1)^k r^(2k) / (2k)!, |r| <= pi / 4 (+ rounding)
_SIN = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(10))
_COS = tuple((-1) ** k / math.factorial(2 * k) for k in range(10))
_PIO2 = math.pi / 2
_TWO_OVER_PI = 2 / math.pi
_PIO2_HI = 1.57079632673412561417e00  # fdlibm's pi/2 in 33 bits: k * _PIO2_HI is exact for small k
_PIO2_LO = 6.07710050650619224932e-11  # pi/2 - _PIO2_HI
_LN2_HI = 6.93147180369123816490e-01  # fdlibm's ln 2 split: e * _LN2_HI is exact for |e| < 2^10
_LN2_LO = 1.90821492927058770002e-10
_SQRT2 = math.sqrt(2.0)
_MAX_REDUCED = 8.0  # |x| below this is reduced to [-pi/4, pi/4] by one or two subtractions


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _asin_series(a):
    """asin(a) for 0 <= a <= 1/2 (Estrin's scheme: every term is positive, so any order keeps the error small)."""
    c = _ASIN
    z = a * a
    z2 = z * z
    z4 = z2 * z2
    z8 = z4 * z4
    r0 = (c[0] + c[1] * z) + (c[2] + c[3] * z) * z2
    r1 = (c[4] + c[5] * z) + (c[6] + c[7] * z) * z2
    r2 = (c[8] + c[9] * z) + (c[10] + c[11] * z) * z2
    r3 = (c[12] + c[13] * z) + (c[14] + c[15] * z) * z2
    r4 = (c[16] + c[17] * z) + (c[18] + c[19] * z) * z2
    r5 = (c[20] + c[21] * z) + (c[22] + c[23] * z) * z2
    t0 = (r0 + r1 * z4) + (r2 + r3 * z4) * z8
    t1 = (r4 + r5 * z4) + (c[24] + c[25] * z) * z8
    return a * (t0 + t1 * (z8 * z8))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _poly10(z, c):
    """c[0] + c[1] z + ... + c[9] z^9 (Estrin's scheme, written out so that LLVM vectorises it)."""
    z2 = z * z
    z4 = z2 * z2
    lo = (c[0] + c[1] * z) + (c[2] + c[3] * z) * z2
    hi = (c[4] + c[5] * z) + (c[6] + c[7] * z) * z2
    return (lo + hi * z4) + (c[8] + c[9] * z) * (z4 * z4)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _log_series(z):
    z4 = (z * z) * (z * z)
    return _poly10(z, _ATANH) + _ATANH[10] * (z4 * z4) * (z * z)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _reduce(x):
    """(q, r): ``x = k pi/2 + r`` with |r| <= pi/4 (to rounding), r to within 1e-25 absolute, for |x| < 8, and
    q = k mod 4 (as a float: the loops stay in float64 lanes)."""
    k = np.floor(x * _TWO_OVER_PI + 0.5)
    r = (x - k * _PIO2_HI) - k * _PIO2_LO
    return k - 4.0 * np.floor(k * 0.25), r


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _round_once(v, out, i, bad):
    """out[i] = float32(v) where every value within the margin of v rounds to it; else mark i for the C library."""
    d = _REL * abs(v) + _ABS
    out[i] = np.float32(v)
    bad[i] = np.float32(v - d) != np.float32(v + d)


_ACOS, _TAN, _LOG, _COS_FN = 0, 1, 2, 3  # the C library's function for _c_library


@njit(cache=True, nogil=True, error_model="numpy")
def _c_library(x, out, bad, fn, use_sin):
    """out[i] = float32(fn(float64(x[i]))) by the C library where ``bad[i]`` (sin where ``use_sin[i]``)."""
    for i in range(x.shape[0]):
        if bad[i]:
            t = np.float64(x[i])
            if fn == _ACOS:
                v = math.acos(t)
            elif fn == _TAN:
                v = math.tan(t)
            elif fn == _LOG:
                v = math.log(t)
            else:
                v = math.sin(t) if use_sin.shape[0] > 0 and use_sin[i] else math.cos(t)
            out[i] = np.float32(v)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _acos(c):
    """acos(c) in float64 for 0 <= c <= 1 (NaN elsewhere)."""
    small = c <= 0.5
    a = c if small else math.sqrt((1.0 - c) * 0.5)  # acos(c) = 2 asin(sqrt((1 - c) / 2))
    p = _asin_series(a)
    v = _PIO2 - p if small else 2.0 * p
    return v if c >= 0.0 and c <= 1.0 else math.nan


@njit(cache=True, nogil=True, error_model="numpy")
def acos_f32(x, out):
    """out[i] = float32(acos(float64(x[i]))) for float32 arrays ``x`` and ``out`` of one length."""
    _map_f32(x, out, _ACOS)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _reduced(t):
    """(inside, q, sin r, cos r) of ``t = k pi/2 + r``, q = k mod 4; inside: |t| < 8 (else t is taken as 0)."""
    inside = abs(t) < _MAX_REDUCED
    q, r = _reduce(t if inside else 0.0)
    z = r * r
    return inside, q, r * _poly10(z, _SIN), _poly10(z, _COS)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _tan(t):
    """tan(t) in float64 for |t| < 8 (NaN elsewhere)."""
    inside, q, s, c = _reduced(t)
    v = s / c if q == 0.0 or q == 2.0 else -c / s
    return v if inside else math.nan


@njit(cache=True, nogil=True, error_model="numpy")
def tan_f32(x, out):
    """out[i] = float32(tan(float64(x[i]))) for float32 arrays ``x`` and ``out`` of one length."""
    _map_f32(x, out, _TAN)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _cos_or_sin(t, sine):
    """The float64 cos(t), or sin(t) where ``sine``, for |t| < 8 (NaN elsewhere)."""
    inside, q, s, c = _reduced(t)
    if sine:
        q = q - 1.0 if q > 0.0 else 3.0  # sin(x) = cos(x - pi/2): the quadrant before
    v = c if q == 0.0 else (-s if q == 1.0 else (-c if q == 2.0 else s))
    return v if inside else math.nan


@njit(cache=True, nogil=True, error_model="numpy")
def trig_f32(x, use_sin, out):
    """out[i] = float32(cos(float64(x[i]))), or sin where ``use_sin[i]`` (``use_sin`` empty: cos everywhere)."""
    bad = np.empty(x.shape[0], np.bool_)
    if use_sin.shape[0] > 0:  # two loops: a load from use_sin under a condition would keep LLVM from vectorising
        for i in range(x.shape[0]):
            _round_once(_cos_or_sin(np.float64(x[i]), use_sin[i]), out, i, bad)
    else:
        for i in range(x.shape[0]):
            _round_once(_cos_or_sin(np.float64(x[i]), False), out, i, bad)
    _c_library(x, out, bad, _COS_FN, use_sin)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _log(b):
    """log(x) in float64 of the float32 x whose bits are ``b`` (int32), for positive normal x (NaN elsewhere)."""
    e = np.float64((b >> np.int32(23)) - np.int32(127))
    f = 1.0 + np.float64(b & np.int32(0x7FFFFF)) * 2.0**-23  # x = f 2^e, 1 <= f < 2
    if f > _SQRT2:
        f *= 0.5
        e += 1.0
    s = (f - 1.0) / (f + 1.0)
    v = e * _LN2_HI + (e * _LN2_LO + 2.0 * s * _log_series(s * s))
    return v if b >= np.int32(0x00800000) and b < np.int32(0x7F800000) else math.nan


@njit(cache=True, nogil=True, error_model="numpy")
def log_f32(x, out):
    """out[i] = float32(log(float64(x[i]))) for float32 arrays ``x`` and ``out`` of one length."""
    _map_f32(x, out, _LOG)


@njit(cache=True, nogil=True, error_model="numpy")
def _map_f32(x, out, fn):
    """out[i] = float32(fn(float64(x[i]))) for fn one of acos, tan, log: its polynomial in one vectorised loop
    (one loop each: a branch inside the loop would keep LLVM from vectorising it), the C library where it cannot tell."""
    bad = np.empty(x.shape[0], np.bool_)
    if fn == _ACOS:
        for i in range(x.shape[0]):
            _round_once(_acos(np.float64(x[i])), out, i, bad)
    elif fn == _TAN:
        for i in range(x.shape[0]):
            _round_once(_tan(np.float64(x[i])), out, i, bad)
    else:
        bits = x.view(np.int32)  # the exponent and the mantissa, read as integers
        for i in range(x.shape[0]):
            _round_once(_log(bits[i]), out, i, bad)
    _c_library(x, out, bad, fn, bad[:0])
