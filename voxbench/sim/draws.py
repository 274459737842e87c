"""The random draws of a sweep: float32 standard normals by the Box-Muller transform from a block's generator
(per-return draws), and each beam's own uniforms and normal from a counter-based generator keyed by the sweep
and the beam's index (per-beam draws: a beam's draws depend on nothing else). The compiled kernels of
:mod:`voxbench.sim.returns` draw the same bits.
"""

from __future__ import annotations

import math

import numpy as np

from voxbench import exact
from voxbench.kernels.keyed import _MIX1, _MIX2, _WEYL
from voxbench.sim.returns import _DRAW_STREAMS


def _standard_normal(rng: np.random.Generator, n: int, at: np.ndarray | None = None) -> np.ndarray:
    """(n,) float32 standard normal samples by the Box-Muller transform (3x faster than
    Generator.standard_normal in float32; |z| < 5.8 from float32 uniforms).

    at: (A,) int64 indices in [0, n): return only those samples, (A,) float32, equal bit for bit
    to ``_standard_normal(rng, n)[at]`` and drawing the same uniforms from ``rng``.
    """
    h = (n + 1) // 2
    u = rng.random(2 * h, dtype=np.float32)
    if at is not None:
        first = at < h  # z[i] = cos(theta[i]) rad[i] for i < h, sin(theta[i - h]) rad[i - h] above
        j = np.where(first, at, at - h)
        rad, theta = _box_muller_polar(u.take(j), u.take(j + h))
        z = np.where(first, exact.cos(theta), exact.sin(theta))
        z *= rad
        return z
    rad, theta = _box_muller_polar(u[:h], u[h:])
    z = np.empty(2 * h, np.float32)
    exact.cos(theta, out=z[:h])
    exact.sin(theta, out=z[h:])
    z[:h] *= rad
    z[h:] *= rad
    return z[:n]


def _box_muller_polar(u_radius: np.ndarray, u_angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Box-Muller's radius ``sqrt(-2 log(1 - u_radius))`` (a new array) and angle ``2 pi u_angle`` (``u_angle``
    itself, scaled in place) of float32 uniforms in [0, 1)."""
    rad = np.subtract(np.float32(1.0), u_radius)  # in (0, 1]
    exact.log(rad, out=rad)
    rad *= np.float32(-2.0)
    np.sqrt(rad, out=rad)
    u_angle *= np.float32(2.0 * math.pi)
    return rad, u_angle


def _beam_uniforms(key: int, beam: np.ndarray, stream: int) -> np.ndarray:
    """(n,) float32 uniforms in [0, 1) of draw ``stream`` of each beam: SplitMix64's output for the
    counter ``beam * 4 + stream`` from state ``key`` (a counter-based generator: a beam's draws
    depend on nothing else), with the 24 high bits as numpy's float32 ``random`` uses."""
    x = np.asarray(beam, dtype=np.uint64) * np.uint64(_DRAW_STREAMS)
    x += np.uint64(stream + 1)
    x *= _WEYL
    x += np.uint64(key)
    x ^= x >> np.uint64(30)
    x *= _MIX1
    x ^= x >> np.uint64(27)
    x *= _MIX2
    x ^= x >> np.uint64(31)
    x >>= np.uint64(40)
    u = x.astype(np.float32)
    u *= np.float32(2.0**-24)
    return u


def _beam_normal(key: int, beam: np.ndarray) -> np.ndarray:
    """(n,) float32 standard normal draw of each beam (Box-Muller on its streams 1 and 2)."""
    rad, theta = _box_muller_polar(_beam_uniforms(key, beam, 1), _beam_uniforms(key, beam, 2))
    exact.cos(theta, out=theta)
    theta *= rad
    return theta
