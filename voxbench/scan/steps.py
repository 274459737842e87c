"""The step loop of ICET's re-binning solver: one run's checked options (:class:`_RunOptions`), its state between
passes (:class:`_SolveState`), the passes that take the steps of runs alike once, until a filter, the moving test or
the end parts them, and what a run gives (:class:`VariantResult`)."""

from __future__ import annotations

import copy
import numbers
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation
from voxbench.scan.filters import moving_voxels
from voxbench.scan.rebin import KeyframeVoxels, _Rebinner, _placed_voxels
from voxbench.scan.settings import CYCLE_STEPS, ROBUST_KERNELS, _default_points_per_voxel
from voxbench.scan.solver import _check_mask, _gauss_newton_step, _sandwich
from voxbench.scan.voxels import ScanSolution, ScanVoxels, VoxelFilter


@dataclass(frozen=True)
class VariantResult:
    """One variant of :func:`solve_scan_variants`.

    solution: its :class:`ScanSolution` (equal to :func:`solve_scan_points`'s alone); seconds: the wall
    time that solve would have taken alone, s: the keyframe's statistics, the steps it shares with other
    variants and its own steps (not the other variants' own steps).
    """

    solution: ScanSolution
    seconds: float


@dataclass(frozen=True, eq=False)
class _RunOptions:
    """The checked options of one :func:`solve_scan_points` run (kernel: its scale, m, or None; n_points: per voxel
    of the filter's batch)."""

    voxel_filter: VoxelFilter | None
    pre_filter: VoxelFilter | None
    filter_iteration: int
    max_iterations: int
    tol: float
    condition_threshold: float
    remove_moving: bool
    moving_threshold_m: float
    moving_start_iteration: int
    kernel: float | None
    kernel_start: float | None
    cap: float | None
    rng: Any
    n_points: int
    frame: int

    @classmethod
    def checked(
        cls,
        *,
        voxel_filter,
        pre_filter,
        filter_iteration,
        max_iterations,
        min_points,
        tol,
        condition_threshold,
        remove_moving,
        moving_threshold_m,
        moving_start_iteration,
        robust_kernel,
        kernel_scale_m,
        kernel_start_m,
        information_cap,
        rng,
        points_per_voxel,
        frame,
    ) -> "_RunOptions":
        """Check the options as :func:`solve_scan_points` does (``min_points`` went to the keyframe)."""
        if max_iterations < 1:
            raise ValueError(f"solve_scan_points: max_iterations must be >= 1, got {max_iterations}")
        _check_kernel(robust_kernel, kernel_scale_m, kernel_start_m)
        _check_cap(information_cap)
        _check_filters(voxel_filter, pre_filter, filter_iteration, max_iterations)
        return cls(
            voxel_filter,
            pre_filter,
            filter_iteration,
            max_iterations,
            tol,
            condition_threshold,
            remove_moving,
            moving_threshold_m,
            moving_start_iteration,
            kernel_scale_m if robust_kernel is not None else None,
            None if kernel_start_m is None else float(kernel_start_m),
            None if information_cap is None else float(information_cap),
            rng,
            _default_points_per_voxel() if points_per_voxel is None else int(points_per_voxel),
            frame,
        )

    @property
    def trajectory(self) -> tuple:
        """What changes the steps from the first on: runs alike in it step as one until a filter, the moving test
        or the end parts them."""
        return (
            self.tol,
            self.condition_threshold,
            self.kernel,
            self.kernel_start,
            self.cap,
            _filter_key(self.pre_filter),
        )

    def kernel_at(self, steps: int) -> float | None:
        """The kernel's scale (m) at step ``steps``: ``kernel_scale_m``, or from ``kernel_start_m`` halved at every
        step down to it (graduated: wide while the error is large, narrow once near)."""
        if self.kernel is None or self.kernel_start is None:
            return self.kernel
        return max(self.kernel, self.kernel_start * 0.5**steps)

    def fires(self, state: "_SolveState") -> bool:
        """Whether the filter runs in this pass (ICET's iteration reached, or converged before it)."""
        return (
            self.voxel_filter is not None
            and state.filter_at is None
            and (state.steps >= self.filter_iteration or state.converged)
        )

    def moving_threshold(self, state: "_SolveState") -> float | None:
        """The moving-object test's threshold (m) in this pass, or None (no test)."""
        return self.moving_threshold_m if self.remove_moving and state.steps >= self.moving_start_iteration else None

    def ends(self, state: "_SolveState") -> bool:
        """Whether the solve ends after this pass's step (converged, the filter done or none)."""
        return state.converged and (self.voxel_filter is None or state.filter_at is not None)


def _check_kernel(robust_kernel, kernel_scale_m, kernel_start_m) -> None:
    """The robust kernel's options, as :func:`~voxbench.scan.icet.solve_scan_points` checks them."""
    if robust_kernel is not None and robust_kernel not in ROBUST_KERNELS:
        raise ValueError(
            f"solve_scan_points: robust_kernel must be None or one of {ROBUST_KERNELS}, got {robust_kernel!r}"
        )
    if robust_kernel is not None and not (
        isinstance(kernel_scale_m, numbers.Real)
        and not isinstance(kernel_scale_m, (bool, np.bool_))
        and np.isfinite(kernel_scale_m)
        and kernel_scale_m > 0
    ):
        raise ValueError(
            f"solve_scan_points: kernel_scale_m must be a positive length in m (no default: it must exceed "
            f"the initial error and stay below the outliers' residuals), got {kernel_scale_m!r}"
        )
    if kernel_start_m is not None and (
        robust_kernel is None
        or not isinstance(kernel_start_m, numbers.Real)
        or isinstance(kernel_start_m, (bool, np.bool_))
        or not np.isfinite(kernel_start_m)
        or kernel_start_m < kernel_scale_m
    ):
        raise ValueError(
            f"solve_scan_points: kernel_start_m must be a length >= kernel_scale_m ({kernel_scale_m!r}), with a "
            f"robust_kernel, got {kernel_start_m!r}"
        )


def _check_cap(information_cap) -> None:
    """The information cap, as :func:`~voxbench.scan.icet.solve_scan_points` checks it."""
    if information_cap is not None and not (
        isinstance(information_cap, numbers.Real)
        and not isinstance(information_cap, (bool, np.bool_))
        and np.isfinite(information_cap)
        and information_cap >= 1
    ):
        raise ValueError(
            f"solve_scan_points: information_cap must be a multiple >= 1 of the median voxel's information, "
            f"got {information_cap!r}"
        )


def _check_filters(voxel_filter, pre_filter, filter_iteration: int, max_iterations: int) -> None:
    """The filter's iteration and the pre-filter, as :func:`~voxbench.scan.icet.solve_scan_points` checks them."""
    if voxel_filter is not None and not 0 <= filter_iteration < max_iterations:
        raise ValueError(
            f"solve_scan_points: filter_iteration must be in [0, max_iterations={max_iterations}), "
            f"got {filter_iteration}"
        )
    if pre_filter is not None and not callable(pre_filter):
        raise ValueError(
            f"solve_scan_points: pre_filter must be a voxel filter f(voxels, preliminary), got {pre_filter!r}"
        )


def _filter_key(voxel_filter) -> object:
    """What tells two pre-filters apart in :attr:`_RunOptions.trajectory`: the filter itself when it hashes (equal
    filters then share their steps), else its identity."""
    try:
        hash(voxel_filter)
    except TypeError:
        return ("id", id(voxel_filter))
    return voxel_filter


def _failed(kf: KeyframeVoxels, R, t, steps, why: str, **fields) -> ScanSolution:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    nan = np.full((6, 6), np.nan)
    fields.setdefault("preliminary_T", T.copy())
    return ScanSolution(
        T,
        nan,
        np.zeros(kf.n_voxels, dtype=bool),
        steps,
        np.eye(6),
        converged=False,
        covariance_sandwich=nan.copy(),
        failure=why,
        **fields,
    )


class _SolveState:
    """Where a :func:`solve_scan_points` run stands between its passes, to be resumed, or copied and resumed apart.

    R (3, 3), t (3,): the current pose of the new sensor, keyframe frame, m; steps: Gauss-Newton steps
    taken; step: the last one (:class:`_Step`, or None); history: the last :data:`CYCLE_STEPS` poses;
    converged; rejected (V,) bool the filter's, filter_at its step (None: not run), report the
    solution's filter fields; moving (V,) bool the last moving test's; kept (V,) bool, weights (V,) or
    None: the last step's voxels and kernel weights; failure: why the run failed, or None; rebin: the
    new scan's :class:`_Rebinner`; s_new, active: its statistics and the voxels shared by both scans at
    (R, t) in this pass (None between passes); seconds: wall time of everything the run has done, s.
    """

    def __init__(self, kf: KeyframeVoxels, points_new: np.ndarray, T0: np.ndarray, seconds: float = 0.0):
        V = kf.n_voxels
        self.kf, self.seconds = kf, seconds
        self.R, self.t = T0[:3, :3].copy(), T0[:3, 3].copy()
        self.rejected, self.moving = np.zeros(V, dtype=bool), np.zeros(V, dtype=bool)
        self.filter_at, self.step, self.steps, self.converged, self.failure = None, None, 0, False, None
        self.report, self.history, self.kept, self.weights = {}, [], None, None
        self.pre_done = False
        self.rebin = _Rebinner(kf, points_new, T0)
        self.s_new, self.active = None, None

    def copy(self) -> "_SolveState":
        """A state that goes on apart: what later passes change in place (masks, report, re-binner) is copied."""
        c = copy.copy(self)
        c.rejected, c.moving = self.rejected.copy(), self.moving.copy()
        c.history, c.rebin = list(self.history), self.rebin.copy()
        c.report = {**self.report, "rejected": c.rejected} if self.report else {}
        return c

    def place(self) -> None:
        """The pass's start: the new scan placed by (R, t) and re-assigned to the keyframe voxels."""
        start = time.perf_counter()
        self.s_new = self.rebin.at(self.R, self.t)
        self.active = self.kf.shared(self.s_new.count)
        self.seconds += time.perf_counter() - start

    def filter_voxels(self, o: _RunOptions) -> ScanVoxels:
        """The voxels a filter sees in this pass: placed by (R, t), keyframe frame, with their batch (``o.rng``'s draws)."""
        idx = np.flatnonzero(self.active)
        placed, voxel_new = self.rebin.placement(self.R, self.t)
        return _placed_voxels(
            self.kf,
            idx,
            self.s_new,
            self.R,
            self.t,
            placed,
            voxel_new,
            rng=o.rng,
            points_per_voxel=o.n_points,
            frame=o.frame,
        )

    def run_filter(self, o: _RunOptions, voxels: ScanVoxels | None = None, voxels_seconds: float = 0.0) -> None:
        """Run ``o.voxel_filter`` once, on ``voxels`` (built in ``voxels_seconds`` s; default :meth:`filter_voxels`)."""
        start = time.perf_counter()
        self.history = []
        idx = np.flatnonzero(self.active)
        fv = self.filter_voxels(o) if voxels is None else voxels
        pose, step = _pose(self.R, self.t), self.step
        prelim = ScanSolution(
            np.eye(4),
            np.full((6, 6), np.nan) if step is None else step.A_pinv.copy(),
            ~self.moving[idx],
            self.steps,
            np.eye(6) if step is None else step.dropped.copy(),
            np.eye(4),
            self.converged,
            T_placement=pose,
        )
        where = f"solve_scan_points: voxel_filter {o.voxel_filter!r}"
        keep = _check_mask(o.voxel_filter(fv, prelim), len(idx), where)
        self.rejected[idx[~keep]] = True
        self.filter_at, self.converged = self.steps, False
        self.report = {
            **self.report,
            "rejected": self.rejected,
            "filter_iteration": self.filter_at,
            "preliminary_T": pose,
        }
        self.seconds += time.perf_counter() - start + voxels_seconds

    def run_pre_filter(self, o: _RunOptions) -> None:
        """Run ``o.pre_filter`` once, before the first step, on the voxels placed by the initial pose (no batch)."""
        start = time.perf_counter()
        idx = np.flatnonzero(self.active)
        voxels = _placed_voxels(self.kf, idx, self.s_new, self.R, self.t)
        pose = _pose(self.R, self.t)
        prelim = ScanSolution(
            np.eye(4),
            np.full((6, 6), np.nan),
            np.ones(len(idx), dtype=bool),
            0,
            np.eye(6),
            np.eye(4),
            False,
            T_placement=pose,
        )
        keep = _check_mask(o.pre_filter(voxels, prelim), len(idx), f"solve_scan_points: pre_filter {o.pre_filter!r}")
        self.rejected[idx[~keep]] = True
        pre = np.zeros(self.kf.n_voxels, dtype=bool)
        pre[idx[~keep]] = True
        self.report = {**self.report, "rejected": self.rejected, "pre_rejected": pre}
        self.seconds += time.perf_counter() - start

    def take_step(self, o: _RunOptions) -> bool:
        """The pass's moving test (``o``'s) and Gauss-Newton step; False (``failure`` set) when no voxel is left."""
        start = time.perf_counter()
        kf, V = self.kf, self.kf.n_voxels
        active = self.active & ~self.rejected
        threshold = o.moving_threshold(self)
        if threshold is not None:
            self.moving[:] = False
            idx = np.flatnonzero(active)
            self.moving[idx] = moving_voxels(_placed_voxels(kf, idx, self.s_new, self.R, self.t), np.eye(4), threshold)
            active &= ~self.moving
        idx = np.flatnonzero(active & kf.L.any(axis=1))
        if len(idx) == 0:
            self.failure = (
                f"after {self.steps} steps no voxel with a compact axis has {kf.min_points} points in both scans"
                + (f"; the voxel filter rejected {int(self.rejected.sum())}" if self.rejected.any() else "")
                + (f"; {int(self.moving.sum())} moving" if self.moving.any() else "")
            )
            self.seconds += time.perf_counter() - start
            return False
        voxels = _placed_voxels(kf, idx, self.s_new, np.eye(3), np.zeros(3))  # new-sensor-frame statistics
        ones = np.ones(len(idx), dtype=bool)
        kernel = o.kernel_at(self.steps)
        step = _gauss_newton_step(voxels, ones, self.R, self.t, kf.scale_m, o.condition_threshold, kernel, o.cap)
        self.R, self.t, self.steps, self.step = step.R, step.t, self.steps + 1, step
        self.kept = np.zeros(V, dtype=bool)
        self.kept[idx] = True
        self.weights = None
        if o.kernel is not None or o.cap is not None:
            self.weights = np.zeros(V)
            self.weights[idx] = step.weights
        # converged: the step fell below tol, or the steps cycle (a point or two swapping voxels
        # back and forth brings the pose back exactly to where it was 2..CYCLE_STEPS steps ago)
        self.converged = step.length_m < o.tol or any(
            _distance(self.R, self.t, *old, kf.scale_m) < o.tol for old in self.history
        )
        self.history = (self.history + [(self.R, self.t)])[-CYCLE_STEPS:]
        self.s_new, self.active = None, None
        self.seconds += time.perf_counter() - start
        return True

    def solution(self, o: _RunOptions) -> ScanSolution:
        """The :class:`ScanSolution` of a run with options ``o`` ended here."""
        moving = self.moving if o.remove_moving else None
        if self.failure is not None:
            return _failed(self.kf, self.R, self.t, self.steps, self.failure, moving=moving, **self.report)
        step, T = self.step, _pose(self.R, self.t)
        return ScanSolution(
            T,
            step.A_pinv,
            self.kept,
            self.steps,
            step.dropped,
            converged=self.converged,
            covariance_sandwich=_sandwich(step),
            moving=moving,
            weights=self.weights,
            **{"preliminary_T": _pose(self.R, self.t), **self.report},
        )


def _advance(state: _SolveState, members: list, done: dict) -> list:
    """One pass of :func:`solve_scan_points`'s loop for the runs ``members`` ((key, :class:`_RunOptions`)) at ``state``.

    The runs that end are put in ``done`` (key -> :class:`VariantResult`). The others come back as
    ``(state, members)`` pairs, one per way they went: each run whose filter ran on a copy of its own,
    the rest grouped by their moving test (the last group on ``state`` itself). [] when none goes on.
    """
    going = [m for m in members if state.steps < m[1].max_iterations]
    if len(going) < len(members):
        _finish(state, [m for m in members if state.steps >= m[1].max_iterations], done, shared=bool(going))
    if not going:
        return []
    state.place()
    if not state.pre_done:  # the members share a trajectory, so one pre-filter (or none) for all of them
        state.pre_done = True
        if going[0][1].pre_filter is not None:
            state.run_pre_filter(going[0][1])
    firing = [m for m in going if m[1].fires(state)]
    branches, by_moving, stopping = [[m] for m in firing], {}, []
    for m in going:
        if not m[1].fires(state):
            (stopping if state.converged else by_moving.setdefault(m[1].moving_threshold(state), [])).append(m)
    branches += by_moving.values()
    _finish(state, stopping, done, shared=bool(branches))
    batches = _shared_filter_voxels(state, firing)
    states = [state.copy() for _ in branches[1:]] + [state][: len(branches)]  # copies before any branch moves on
    out = []
    for s, branch in zip(states, branches):
        o = branch[0][1]
        if o.fires(s):
            s.run_filter(o, *batches.get(branch[0][0], ()))
        ended = branch if not s.take_step(o) else [m for m in branch if m[1].ends(s)]
        rest = [m for m in branch if m not in ended]
        _finish(s, ended, done, shared=bool(rest))
        if rest:
            out.append((s, rest))
    return out


def _finish(state: _SolveState, members: list, done: dict, *, shared: bool) -> None:
    """Put the solutions of the runs ``members`` ended at ``state`` in ``done``; each a copy of its own when
    another run ends there too or ``shared`` (the state goes on)."""
    for i, (key, o) in enumerate(members):
        start = time.perf_counter()
        sol = state.solution(o)
        seconds = state.seconds + time.perf_counter() - start
        done[key] = VariantResult(copy.deepcopy(sol) if shared or i < len(members) - 1 else sol, seconds)


def _shared_filter_voxels(state: _SolveState, firing: list) -> dict:
    """The filter voxels of the runs ``firing`` (their filters run in this pass) that draw alike: key ->
    (voxels, seconds to build them), one build for each set of runs with the same ``n_points``, ``frame`` and
    ``rng`` state (each run its own copy); a run that draws as no other is left out (it builds its own)."""
    out, pending = {}, list(firing)
    while pending:
        (key, o), pending = pending[0], pending[1:]
        same = [
            m for m in pending if (m[1].n_points, m[1].frame) == (o.n_points, o.frame) and _same_draws(m[1].rng, o.rng)
        ]
        if not same:
            continue
        pending = [m for m in pending if m not in same]
        start = time.perf_counter()
        fv = state.filter_voxels(o)
        seconds = time.perf_counter() - start
        users = [key] + [k for k, _ in same]
        for i, k in enumerate(users):
            out[k] = (fv if i == len(users) - 1 else copy.deepcopy(fv), seconds)
    return out


def _same_draws(a, b) -> bool:
    """Whether two ``rng`` (None or numpy Generators) draw the same numbers: both None, or the same kind of bit
    generator in the same state."""
    if a is None or b is None:
        return a is None and b is None
    if not (isinstance(a, np.random.Generator) and isinstance(b, np.random.Generator)):
        return False
    return type(a.bit_generator) is type(b.bit_generator) and _same_state(a.bit_generator.state, b.bit_generator.state)


def _same_state(a, b) -> bool:
    if isinstance(a, dict) or isinstance(b, dict):
        return (
            isinstance(a, dict)
            and isinstance(b, dict)
            and a.keys() == b.keys()
            and all(_same_state(a[k], b[k]) for k in a)
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    return type(a) is type(b) and a == b


def _distance(R: np.ndarray, t: np.ndarray, R_b: np.ndarray, t_b: np.ndarray, scale_m: float) -> float:
    """Distance between two poses, m: translation and rotation angle times ``scale_m`` (as a step's length)."""
    angle = np.linalg.norm(Rotation.from_matrix(R @ R_b.T).as_rotvec())
    return float(np.sqrt(np.sum((t - t_b) ** 2) + (scale_m * angle) ** 2))


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T
