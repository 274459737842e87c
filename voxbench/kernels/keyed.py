"""Counter-based draws keyed by what they belong to: SplitMix64's mixer, a uniform of (key, item, counter), and
the keyed sample of each voxel's points (:mod:`voxbench.sampling`; the simulator's per-beam draws use the mixer).
"""

from __future__ import annotations

import numpy as np
from numba import njit


_WEYL = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, nogil=True, inline="always")
def _splitmix(x):
    x ^= x >> np.uint64(30)
    x *= _MIX1
    x ^= x >> np.uint64(27)
    x *= _MIX2
    x ^= x >> np.uint64(31)
    return x


@njit(cache=True, nogil=True)
def keyed_uniform(key, item, counter):
    """A float64 uniform in [0, 1) that depends only on ``(key, item, counter)`` (SplitMix64, 53 bits).

    ``item`` names what the draw belongs to (a voxel's cell), ``counter`` which of its draws it is.
    """
    state = _splitmix(np.uint64(key) + (np.uint64(item) + np.uint64(1)) * _WEYL)
    x = _splitmix(state + (np.uint64(counter) + np.uint64(1)) * _WEYL)
    return np.float64(x >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True)
def _keyed_order(u, n):
    """The first ``min(n, len(u))`` entries of ``np.argsort(u, kind="mergesort")`` (stable: ties by index).

    When ``u`` is much longer than ``n``, only the entries at or below its n-th smallest value are sorted:
    they hold the first n of the stable order, in the same relative order.
    """
    c = u.shape[0]
    if c <= 4 * n:
        return np.argsort(u, kind="mergesort")[: min(n, c)]
    threshold = np.partition(u, n - 1)[n - 1]
    m = 0
    for k in range(c):
        m += u[k] <= threshold
    cand = np.empty(m, dtype=np.int64)
    j = 0
    for k in range(c):
        if u[k] <= threshold:
            cand[j] = k
            j += 1
    return cand[np.argsort(u[cand], kind="mergesort")[:n]]


@njit(cache=True, nogil=True)
def keyed_sample(members, starts, counts, items, n, key):
    """(V, n) int64: ``n`` of each group's ``members`` in a random order keyed by ``(key, items[v])``.

    members: (M,) int64, the groups' members one group after the other, each in a fixed order;
    starts, counts: (V,) int64 of each group in ``members``; items: (V,) uint64 identity of each group.
    A group of at least ``n`` members gives ``n`` of them without replacement (a uniform random
    permutation's first ``n``: member k's rank is that of its draw ``(key, item, 2k)``); a smaller
    one gives all its members in that order, then draws with replacement (draws ``2k + 1``). A
    group's result depends on its own members, ``key`` and ``item`` only.
    """
    V = starts.shape[0]
    out = np.empty((V, n), dtype=np.int64)
    for v in range(V):
        c = counts[v]
        u = np.empty(c)
        for k in range(c):
            u[k] = keyed_uniform(key, items[v], 2 * k)
        order = _keyed_order(u, n)
        s = starts[v]
        for k in range(min(n, c)):
            out[v, k] = members[s + order[k]]
        for k in range(c, n):
            j = np.int64(keyed_uniform(key, items[v], 2 * k + 1) * c)
            out[v, k] = members[s + order[min(j, c - 1)]]
    return out
