"""The settings of ICET's re-binning solver: :class:`SolverSettings` (what a run of
:func:`~voxbench.scan.icet.solve_scan_points` is, apart from what it runs on) and :data:`SOLVE_OPTIONS` (the options a
variant of :func:`~voxbench.scan.icet.solve_scan_variants` may set), with the solver's defaults."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from voxbench.scan.solver import DEFAULT_CONDITION_THRESHOLD

DEFAULT_FILTER_ITERATION = 7  # ICET's start_filter_iter: the voxel filter runs after 7 Gauss-Newton steps
DEFAULT_REBIN_MAX_ITERATIONS = 30
DEFAULT_REBIN_TOL_M = 1e-6  # a point crossing a voxel bound moves a mean by ~1e-4 m: 1e-7 would never settle
DEFAULT_MOVING_THRESHOLD_M = 0.3  # ICET's RM_thresh, m
DEFAULT_MOVING_START_ITERATION = 4  # ICET's start_RM_iter
ROBUST_KERNELS = ("geman-mcclure",)
CYCLE_STEPS = 4  # a pose that comes back within tol of one of the last 4 steps' ends the solve (a limit cycle)


@dataclass(frozen=True)
class SolverSettings:
    """The settings of one :func:`~voxbench.scan.icet.solve_scan_points` run (each field as documented there).

    filter_iteration: the steps before the voxel filter runs (ICET's 7); max_iterations: steps in all; min_points:
    the fewest points a voxel needs in either scan (None: the grid's); tol: convergence on the step, m;
    condition_threshold: the eigenvalue ratio below which a direction is dropped; remove_moving,
    moving_threshold_m, moving_start_iteration: ICET's moving-object test; robust_kernel, kernel_scale_m,
    kernel_start_m: the robust kernel and its scale, m; information_cap: the cap on a voxel's information, a
    multiple of the median's; points_per_voxel: points per voxel of the filter's batch (None: the dataset default).
    The values are checked when a run starts, as :func:`~voxbench.scan.icet.solve_scan_points` checks them.
    """

    filter_iteration: int = DEFAULT_FILTER_ITERATION
    max_iterations: int = DEFAULT_REBIN_MAX_ITERATIONS
    min_points: int | None = None
    tol: float = DEFAULT_REBIN_TOL_M
    condition_threshold: float = DEFAULT_CONDITION_THRESHOLD
    remove_moving: bool = False
    moving_threshold_m: float = DEFAULT_MOVING_THRESHOLD_M
    moving_start_iteration: int = DEFAULT_MOVING_START_ITERATION
    robust_kernel: str | None = None
    kernel_scale_m: float | None = None
    kernel_start_m: float | None = None
    information_cap: float | None = None
    points_per_voxel: int | None = None

    def replaced(self, **options) -> "SolverSettings":
        """These settings with ``options`` (fields of :class:`SolverSettings`) in place of their values; TypeError for
        a name that is not a field."""
        unknown = sorted(set(options) - set(self.options()))
        if unknown:
            raise TypeError(f"solve_scan_points: unknown option {unknown[0]!r}")
        return dataclasses.replace(self, **options) if options else self

    def options(self) -> dict:
        """The settings as ``{field: value}``, in field order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


#: The keyword options of :func:`~voxbench.scan.icet.solve_scan_points` a variant of
#: :func:`~voxbench.scan.icet.solve_scan_variants` may set, with their defaults: the filters, the batch's ``rng`` and
#: every field of :class:`SolverSettings`.
SOLVE_OPTIONS = {"voxel_filter": None, "pre_filter": None, "rng": None, **SolverSettings().options()}


def _default_points_per_voxel() -> int:
    from voxbench.data.schema import DEFAULT_POINTS_PER_VOXEL

    return DEFAULT_POINTS_PER_VOXEL
