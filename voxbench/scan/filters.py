"""The voxel filters, one owner: 2-sigma, the DNN monitor, their AND, ICET's moving-object test, the oracle, and
Table II's rows of them (:func:`standard_filters`, picklable factories for the table's workers)."""

from __future__ import annotations

import copy
import dataclasses
from typing import Callable, Iterable, Mapping

import numpy as np

from voxbench.d2d import monitor_statistic  # |L U^T (x_dnn - d2d_full)|, the one definition

from voxbench.d2d import DEFAULT_BIAS_THRESHOLD_M, bias_label
from voxbench.scan.moving import DEFAULT_CONSENSUS_THRESHOLD_M
from voxbench.scan.settings import DEFAULT_FILTER_ITERATION
from voxbench.scan.voxels import ScanSolution, ScanVoxels, VoxelFilter
from voxbench.scan import names
from voxbench.scan.settings import DEFAULT_MOVING_THRESHOLD_M
from voxbench.scan.solver import _check_mask, voxel_residuals

DEFAULT_SIGMA2_K = 2.0


def moving_voxels(voxels: ScanVoxels, T: np.ndarray, threshold_m: float = DEFAULT_MOVING_THRESHOLD_M) -> np.ndarray:
    """ICET's moving-object test (``remove_moving``): voxels whose compact residual exceeds ``threshold_m`` on any axis.

    voxels: the frame's voxels; T: (4, 4) correction at which the residuals are taken
    (:func:`voxel_residuals`: ``|L U^T (mean_ref - (R mean_new + t))|``, m). Returns (V,) bool, True = moving.
    ICET also compares a yaw angle of the two voxel covariances (``R2Euler`` of ``sigma``, cutoff 0.1 rad);
    its code applies that to a transposed (3, 3, n) array, so it tests only the first three voxels'
    entries; it is left out here.
    """
    return (np.abs(voxel_residuals(voxels, T)) > threshold_m).any(axis=1)


# --------------------------------------------------------------------------------------
# voxel filters
# --------------------------------------------------------------------------------------


def sigma2_scores(voxels: ScanVoxels, solution: ScanSolution) -> np.ndarray:
    """Normalised residual score of every voxel at a (preliminary) solution: ``(|y_j| - mean) / std``.

    ``|y_j|`` is the compact residual norm of :func:`voxel_residuals` at ``solution.T`` (m); the
    mean and standard deviation are over the voxels the solution used that have a compact
    axis. Returns (V,) float64, dimensionless (0 everywhere when the residuals do not spread).
    Higher = more likely biased.
    """
    res = np.linalg.norm(voxel_residuals(voxels, solution.T), axis=1)
    pool = res[np.asarray(solution.kept) & voxels.L.any(axis=1)]
    if len(pool) == 0:
        return np.zeros(len(voxels))
    std = pool.std()
    return (res - pool.mean()) / std if std > 0 else np.zeros(len(voxels))


def sigma2_filter(voxels: ScanVoxels, solution: ScanSolution, k: float = DEFAULT_SIGMA2_K) -> np.ndarray:
    """Magnusson's rejection: keep the voxels whose residual is at most ``k`` standard deviations above the mean.

    Returns keep (V,) bool (``sigma2_scores <= k``). Use ``functools.partial(sigma2_filter, k=3)``
    for another k.
    """
    return sigma2_scores(voxels, solution) <= k


def combine_filters(*filters: VoxelFilter) -> VoxelFilter:
    """A filter that keeps a voxel only when every one of ``filters`` keeps it (logical AND)."""
    if not filters:
        raise ValueError("combine_filters: give at least one filter")

    def combined(voxels: ScanVoxels, solution: ScanSolution) -> np.ndarray:
        keep = np.ones(len(voxels), dtype=bool)
        for f in filters:
            keep &= _check_mask(f(voxels, solution), len(voxels), f"combine_filters: filter {f!r}")
        return keep

    combined.filters = filters  # type: ignore[attr-defined]
    return combined


def place_new_scan(batch, T: np.ndarray):
    """A copy of a TaskBatch-like ``batch`` with its new scan moved by the correction ``T`` (4, 4).

    Moves ``points_new`` ((B, N, 3) float32, voxel-local frame: keyframe frame minus mean_ref),
    ``mean_new`` and ``cov_new``, and recomputes ``d2d_full = mean_ref - mean_new`` and
    ``d2d_sampled`` (means of the sampled points); the keyframe fields, ``U``, ``L`` and bounds
    stay. Works on dataclasses (``dataclasses.replace``) and on plain attribute objects.
    """
    R, t = T[:3, :3], T[:3, 3]
    mean_ref = np.asarray(batch.mean_ref, dtype=np.float64)
    pts = np.asarray(batch.points_new, dtype=np.float64) + mean_ref[:, None, :]
    pts = pts @ R.T + t - mean_ref[:, None, :]
    mean_new = np.asarray(batch.mean_new, dtype=np.float64) @ R.T + t
    changes = {
        "points_new": pts.astype(np.asarray(batch.points_new).dtype),
        "mean_new": mean_new,
        "cov_new": R @ np.asarray(batch.cov_new, dtype=np.float64) @ R.T,
        "d2d_full": mean_ref - mean_new,
        "d2d_sampled": np.asarray(batch.points_ref, dtype=np.float64).mean(axis=1) - pts.mean(axis=1),
    }
    if dataclasses.is_dataclass(batch):
        return dataclasses.replace(batch, **changes)
    out = copy.copy(batch)
    for k, v in changes.items():
        setattr(out, k, v)
    return out


def monitor_filter(estimator, threshold_m: float) -> VoxelFilter:
    """A voxel filter that rejects voxels where a translation estimator disagrees with D2D (the DNN filter).

    estimator: an object with ``predict(batch)`` returning a Prediction (``.translation``
    (V, 3)), or a callable ``batch -> (V, 3)`` array; threshold_m: the alert limit T, m.
    The statistic is :func:`voxbench.d2d.monitor_statistic`.
    The filter moves ``voxels.batch``'s new scan to the preliminary solution
    (:func:`place_new_scan`, as the paper feeds the DNN after a preliminary D2D convergence),
    predicts, and keeps voxels whose :func:`monitor_statistic` is ``<= threshold_m``.
    """
    predict = estimator.predict if hasattr(estimator, "predict") else estimator
    if not callable(predict):
        raise ValueError(f"monitor_filter: {estimator!r} has no predict method and is not callable")

    def dnn_filter(voxels: ScanVoxels, solution: ScanSolution) -> np.ndarray:
        if voxels.batch is None:
            raise ValueError("monitor_filter: ScanVoxels.batch is None; build the voxels with ScanVoxels.from_batch")
        batch = place_new_scan(voxels.batch, solution.T)
        out = predict(batch)
        translation = getattr(out, "translation", out)
        if translation is None:
            raise ValueError(f"monitor_filter: {estimator!r} predicted no translation")
        translation = np.asarray(translation, dtype=np.float64)
        if translation.shape != (len(voxels), 3):
            raise ValueError(
                f"monitor_filter: {estimator!r} predicted shape {translation.shape}, expected ({len(voxels)}, 3)"
            )
        if not np.isfinite(translation).all():
            bad = int((~np.isfinite(translation)).any(axis=1).sum())
            raise ValueError(f"monitor_filter: {estimator!r} predicted a non-finite translation for {bad} voxels")
        return monitor_statistic(translation, batch.d2d_full, batch.U, batch.L) <= threshold_m

    return dnn_filter


# --------------------------------------------------------------------------------------
# voxel filters
# --------------------------------------------------------------------------------------


def oracle_filter(T_key_new, threshold_m: float = DEFAULT_BIAS_THRESHOLD_M) -> VoxelFilter:
    """The truth as a voxel filter: rejects the voxels whose D2D estimate is biased where the filter runs.

    T_key_new: (4, 4) true pose of the new sensor in the keyframe frame. At the filter iteration
    :func:`~voxbench.scan.icet.solve_scan_points` hands the filter the voxels placed by the
    current pose ``P = preliminary.T_placement`` (keyframe frame). The correction that would align
    them is ``C = T_key_new @ inv(P)``; each voxel's true translation is the displacement ``C``
    gives its new-scan mean, ``t_true = R_C mean_new + t_C - mean_new`` (as the dataset's
    ``t_true``); a voxel is biased when ``|L U^T (d2d_full - t_true)| > threshold_m``
    (:func:`voxbench.d2d.bias_label`, ``d2d_full = mean_ref - mean_new``: the dataset's label,
    computed at the filter's own placement instead of the tasks'). Biased voxels are rejected;
    so what is left is what no filter can remove (the sampling of the surfaces by the scan
    pattern, the voxel means' noise). Returns ``f(voxels, preliminary) -> keep (V,) bool``.
    """
    T_true = np.asarray(T_key_new, dtype=np.float64)
    if T_true.shape != (4, 4):
        raise ValueError(f"oracle_filter: T_key_new has shape {T_true.shape}, expected (4, 4)")

    def oracle(voxels: ScanVoxels, preliminary: ScanSolution) -> np.ndarray:
        if preliminary.T_placement is None:
            raise ValueError(
                "oracle_filter: the preliminary solution has no T_placement; the oracle runs inside "
                "solve_scan_points (re-binned voxels placed by the current pose)"
            )
        C = T_true @ np.linalg.inv(preliminary.T_placement)
        t_true = voxels.mean_new @ C[:3, :3].T + C[:3, 3] - voxels.mean_new
        return ~bias_label(voxels.mean_ref - voxels.mean_new, t_true, voxels.U, voxels.L, threshold_m)

    return oracle


def _dnn_filter(dnn, monitor_threshold_m: float | None) -> VoxelFilter:
    """The DNN filter of ``dnn``: a hybrid filter (``as_voxel_filter()``, its own threshold) or a translation
    estimator (e.g. a PointNet) wrapped by :func:`~voxbench.scan.filters.monitor_filter`."""
    if hasattr(dnn, "as_voxel_filter"):
        return dnn.as_voxel_filter(monitor_threshold_m)
    if hasattr(dnn, "predict") or callable(dnn):
        return monitor_filter(dnn, DEFAULT_BIAS_THRESHOLD_M if monitor_threshold_m is None else monitor_threshold_m)
    raise ValueError(f"standard_filters: dnn {dnn!r} has neither as_voxel_filter() nor predict()")


FilterFactory = Callable[[object], "VoxelFilter | None"]


class _Fixed:
    """A factory giving the same voxel filter for every pair (picklable, for the table's workers)."""

    def __init__(self, voxel_filter: VoxelFilter):
        self.voxel_filter = voxel_filter

    def cache_token(self) -> str:
        from voxbench.scan.row_cache import token

        return token(self.voxel_filter)

    def __call__(self, pair) -> VoxelFilter:
        return self.voxel_filter


class _Sigma2AndDNN:
    """2-sigma AND the DNN filter of ``dnn`` (:func:`_dnn_filter`), built once per process (the filter itself is a
    closure; ``dnn``, a hybrid filter or an estimator, is what crosses to a worker)."""

    def __init__(self, dnn, monitor_threshold_m: float | None):
        self.dnn, self.monitor_threshold_m, self._both = dnn, monitor_threshold_m, None
        _dnn_filter(dnn, monitor_threshold_m)  # a dnn that is neither is refused here, before any pair

    def cache_token(self) -> str:
        from voxbench.scan.row_cache import estimator_digest

        return f"{estimator_digest(self.dnn)} {self.monitor_threshold_m!r}"

    def __call__(self, pair) -> VoxelFilter:
        if self._both is None:
            self._both = combine_filters(sigma2_filter, _dnn_filter(self.dnn, self.monitor_threshold_m))
        return self._both

    def __getstate__(self):
        return {**self.__dict__, "_both": None}


class _OracleOf:
    """The :func:`oracle_filter` of each pair's truth, at ``threshold_m``."""

    def __init__(self, threshold_m: float):
        self.threshold_m = threshold_m

    def cache_token(self) -> str:
        return repr(float(self.threshold_m))

    def __call__(self, pair) -> VoxelFilter:
        return oracle_filter(pair.T_key_new, self.threshold_m)


def standard_filters(
    dnn=None,
    *,
    bias_threshold_m: float = DEFAULT_BIAS_THRESHOLD_M,
    monitor_threshold_m: float | None = None,
    early_iterations: Iterable[int] = names.EARLY_FILTER_ITERATIONS,
    options: Mapping[str, Mapping] | None = None,
) -> dict[str, FilterFactory | None]:
    """The D2D rows of Table II: ``{name: factory(pair) -> voxel filter, or None for no rejection}``.

    ``D2D no rejection`` (None); ``D2D 2-sigma`` (:func:`~voxbench.scan.filters.sigma2_filter`);
    ``D2D 2-sigma + DNN`` (2-sigma AND the DNN filter), only when ``dnn`` is given: the hybrid
    filter around the dataset's PointNet (an object with ``as_voxel_filter(threshold)``, e.g.
    ``baselines/hybrid_filter``'s with its threshold picked on val; ``monitor_threshold_m``
    overrides it) or a translation estimator whose monitor statistic is thresholded at
    ``monitor_threshold_m`` (default 0.05 m); ``D2D ICET moving + 2-sigma`` (ICET's own
    moving-object rejection, ``remove_moving=True`` from its start iteration, then 2-sigma);
    :data:`D2D_KERNEL` (no filter; every step re-weighted by a Geman-McClure kernel on the voxels'
    compact residuals, :data:`KERNEL_OPTIONS`);
    ``D2D oracle`` (:func:`oracle_filter` with the pair's truth and ``bias_threshold_m``, the
    recipe's ``dataset.bias_threshold_m``). The 2-sigma and 2-sigma + DNN rows run at ICET's iteration 7; for each
    of ``early_iterations`` (default :data:`EARLY_FILTER_ITERATIONS`) they run there too, as rows
    :func:`at_iteration` names (the DNN sees the voxels where the residual is still large). A value may also be ``(factory, solver options)``:
    options of :func:`~voxbench.scan.icet.solve_scan_points` for that row only. The factories
    pickle (with ``dnn``), so :func:`run_scan_table` can send them to its workers.

    The :data:`CONSENSUS_ROWS` run the consensus test at ``T_init`` first (:class:`voxbench.scan.moving.ConsensusFilter`
    as the solver's ``pre_filter``, threshold :data:`CONSENSUS_OPTION`): :data:`D2D_CONSENSUS` alone, then before
    2-sigma, before 2-sigma + DNN (with ``dnn``) and with the kernel; each combination takes its parts' settings
    (the consensus row's threshold, the 2-sigma / DNN row's iteration, the kernel row's scale).

    options: {row: solver options} for :data:`D2D_SIGMA2`, :data:`D2D_DNN`, :data:`D2D_KERNEL` and
    :data:`D2D_CONSENSUS`, the settings chosen on the validation split (:meth:`voxbench.scan.tuning.Tuning.d2d_options`):
    a row whose ``filter_iteration`` is chosen runs there, and its :func:`at_iteration` rows then cover the others of
    ``early_iterations`` and 7.
    """
    options = {row: dict(o) for row, o in (options or {}).items()}
    unknown = sorted(set(options) - set(names.TUNABLE_ROWS))
    if unknown:
        raise ValueError(f"standard_filters: options for {unknown[0]!r}; tunable rows: {', '.join(names.TUNABLE_ROWS)}")
    early_iterations = tuple(early_iterations)

    def row(name: str, factory):
        own = options.get(name, {})
        spec = (factory, own) if own else factory
        at = own.get("filter_iteration", DEFAULT_FILTER_ITERATION)
        others = dict.fromkeys((*early_iterations, DEFAULT_FILTER_ITERATION)) if early_iterations else {}
        extra = {names.at_iteration(name, k): (factory, {**own, "filter_iteration": k}) for k in others if k != at}
        return {name: spec, **extra}

    sigma2 = _Fixed(sigma2_filter)
    both = _Sigma2AndDNN(dnn, monitor_threshold_m) if dnn is not None else None
    filters: dict = {names.D2D_NONE: None, **row(names.D2D_SIGMA2, sigma2)}
    if both is not None:
        filters.update(row(names.D2D_DNN, both))
    filters[names.D2D_MOVING] = (sigma2, {"remove_moving": True})
    kernel = {**names.KERNEL_OPTIONS, **options.get(names.D2D_KERNEL, {})}
    filters[names.D2D_KERNEL] = (None, kernel)
    consensus = {names.CONSENSUS_OPTION: DEFAULT_CONSENSUS_THRESHOLD_M, **options.get(names.D2D_CONSENSUS, {})}
    iteration = {
        row: {"filter_iteration": options.get(row, {}).get("filter_iteration", DEFAULT_FILTER_ITERATION)}
        for row in (names.D2D_SIGMA2, names.D2D_DNN)
    }
    filters[names.D2D_CONSENSUS] = (None, consensus)
    filters[names.D2D_CONSENSUS_SIGMA2] = (sigma2, {**consensus, **iteration[names.D2D_SIGMA2]})
    if both is not None:
        filters[names.D2D_CONSENSUS_DNN] = (both, {**consensus, **iteration[names.D2D_DNN]})
    filters[names.D2D_CONSENSUS_KERNEL] = (None, {**consensus, **kernel})
    filters[names.D2D_ORACLE] = _OracleOf(bias_threshold_m)
    return filters
