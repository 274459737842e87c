"""Compiled kernels (numba): the per-voxel work of :mod:`voxbench.voxels` and the ray set-up of the ray caster.

Each kernel is one or two plain loops over the points that replace a chain of numpy calls, with the same
arithmetic in the same order, so that the results are bit-identical to the numpy code they replaced:

- only IEEE ``+ - * /``, comparisons, ``floor`` and integer work happen here; the transcendental functions
  (``hypot``, ``arctan2``, ``cos``, ``sin`` of the grid coordinates) stay in numpy, whose SIMD loops may round
  differently from the scalar libm calls numba makes;
- sums are accumulated point by point in index order, the order of ``np.bincount(..., weights=...)``;
- no ``fastmath`` (which would let LLVM reassociate sums or contract ``a * b + c`` into an FMA) and no
  ``parallel`` (generation already runs one process per core).

``cache=True`` keeps the compiled code in ``__pycache__`` (or ``NUMBA_CACHE_DIR``): a fresh process loads it
instead of compiling. The kernels take validated arrays (shapes, dtypes, bounds checked by the callers in
:mod:`voxbench.voxels`); they do no argument checking of their own.

The kernels by concern: :mod:`~voxbench.kernels.voxel_grid` (the spherical grid and the voxel moments),
:mod:`~voxbench.kernels.keyed` (the keyed draws), :mod:`~voxbench.kernels.rays` (the ray caster's set-up).
"""

from __future__ import annotations

from voxbench.kernels.voxel_grid import (
    first_nonfinite_row,
    spherical_assign,
    spherical_clusters,
    spherical_fit,
    spike_index,
    spike_sort,
    voxel_moments,
)
from voxbench.kernels.keyed import keyed_sample, keyed_uniform
from voxbench.kernels.rays import (
    actor_columns,
    column_bounds,
    column_means,
    column_rays,
    face_normals,
    mean_displacement,
    sensor_in_body,
)

__all__ = [
    "first_nonfinite_row",
    "spike_index",
    "spike_sort",
    "spherical_clusters",
    "spherical_fit",
    "spherical_assign",
    "voxel_moments",
    "keyed_uniform",
    "keyed_sample",
    "column_rays",
    "face_normals",
    "actor_columns",
    "sensor_in_body",
    "column_bounds",
    "column_means",
    "mean_displacement",
]
