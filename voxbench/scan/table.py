"""The scan-level benchmark (Table II): D2D with voxel filters and the peer methods on the same scan pairs.

One row per (frame, method). Each frame is a scan pair of a scene recipe's split, regenerated
from the recipe (:func:`voxbench.tasks.scan_pair`: the same scans, motion compensated as the
recipe's ``[scene] compensation`` says) and checked against the stored dataset
(:func:`check_pair`: the frames table's poses, and the per-voxel means and counts of that
frame's tasks), then registered from the pair's ``T_init`` by

- ICET's D2D solver that re-bins the new scan at every step, once per voxel filter of ``filters``
  (:func:`standard_filters`: no rejection, 2-sigma, 2-sigma + DNN, the oracle), the filter run
  once at ICET's iteration 7 (or the row's ``filter_iteration``, e.g. one chosen on validation by
  :mod:`voxbench.scan.tuning`) on the voxels as re-binned there; the rows are solved together
  (:func:`voxbench.scan.icet.solve_scan_variants`: the steps they share are taken once, and
  each row is the solve, and the time, it would be alone);
- the peers of :mod:`voxbench.scan.peers` on the pair: small_gicp GICP and VGICP, KISS-ICP;
- KISS-ICP as an odometry over the sequence's scans (its own prediction, adaptive threshold and
  local map), scored on its relative pose over each pair (the first :data:`ODOMETRY_WARMUP_FRAMES`
  pairs of a run as a row of their own) and, over the whole run, by :func:`odometry_summary`;
- a peer may also be a :class:`PeerRow`: a row of its own name run with settings of its own;

and scored against the pair's true ``T_key_new``. :func:`summarize` gives per method the RMS
forward / translation / rotation error, the median time and the mean NEES, each with a 95 %
bootstrap interval over frames:

    filters = standard_filters(hybrid, bias_threshold_m=recipe.dataset.bias_threshold_m)
    df = run_scan_table("generators/forest-mini.toml", filters=filters, max_frames=6)
    summary = summarize(df)
"""

from __future__ import annotations

import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
import pandas as pd

from voxbench.evaluation import BOOTSTRAP_SEED
from voxbench.scan import peers as peer_methods
from voxbench import pool
from voxbench.regeneration import (
    StoredSplit,
    check_pair,
)
from voxbench.scan.filters import FilterFactory
from voxbench.scan import row_cache
from voxbench.scan.names import COLUMNS, INIT_ROW, ODOMETRY_METHODS, PEERS, POSE_KEY
from voxbench.scan.rows import PeerRow, _d2d_rows, _init_row, _odometry_rows, _peer_rows, one_thread, peer_row


def _resolve_recipe(recipe):
    from voxbench.recipes import Recipe, load_recipe

    return recipe if isinstance(recipe, Recipe) else load_recipe(recipe)


#: Frames of one call of a table's work (a worker's unit): small enough that the workers finish together.
FRAMES_PER_CALL = 8


@dataclass(frozen=True)
class _Table:
    """One scene table's settings, as each call of its work needs them (picklable: sent to the workers)."""

    recipe_text: str
    recipe_path: str
    split: str
    filters: Mapping
    pair_peers: tuple
    odometry_peers: tuple
    settings: object
    seed: int
    solver_options: dict
    dataset: str | None  # the stored dataset the pairs are checked against; None: not checked
    pipeline_frames: int | None  # KISS-ICP's own pipeline on the first that many pairs (None: all); see below
    pipeline: bool = False
    floor: bool = False  # the INIT_ROW floor of every pair
    dataset_hash: str = ""  # the content hash of ``dataset`` (the rows cache's key)


_RECIPES: dict = {}
_STORED: dict = {}


def _recipe_of(table: _Table):
    """The table's recipe, parsed once per process."""
    from voxbench.recipes import parse_recipe

    key = (table.recipe_text, table.recipe_path)
    if key not in _RECIPES:
        _RECIPES.clear()
        _RECIPES[key] = parse_recipe(table.recipe_text, path=table.recipe_path)
    return _RECIPES[key]


def _stored_of(table: _Table) -> StoredSplit | None:
    """The stored split the table's pairs are checked against, loaded once per process (the latest one kept)."""
    if table.dataset is None:
        return None
    key = (table.dataset, table.split)
    if key not in _STORED:
        _STORED.clear()
        _STORED[key] = StoredSplit.load(table.dataset, table.split)
    return _STORED[key]


def _table_token(table: _Table) -> tuple:
    """What every cached row of ``table`` depends on besides the code and the row (:mod:`voxbench.scan.row_cache`)."""
    return (table.recipe_text, table.split, table.dataset_hash, table.seed, table.solver_options, table.settings)


def _row_tokens(table: _Table) -> dict:
    """{row name: the token of what it runs} of one pair's rows: the floor, the D2D rows, the pair peers, and ``None``:
    the pair's odometry information. Made once per call (a DNN filter's token reads its weights), not per frame."""
    parts = {INIT_ROW: INIT_ROW} if table.floor else {}
    parts.update({name: (name, spec) for name, spec in table.filters.items()})
    parts.update({p.name: (p.name, p.method, p.settings) for p in table.pair_peers})
    if table.odometry_peers:
        parts[None] = "odometry information"
    return {name: row_cache.safe_token(part) for name, part in parts.items()}


def _row_keys(table_token: str | None, tokens: dict, frame: int) -> dict:
    """{row name: cache key, None for a row that cannot be keyed} of the rows of one pair (:func:`_row_tokens`)."""
    return {
        name: None if table_token is None or t is None else row_cache.entry_key(table_token, int(frame), t)
        for name, t in tokens.items()
    }


def _pairs_call(table: _Table, frames: list[int], scans: dict | None = None) -> tuple[list[dict], list[dict]]:
    """The D2D and pair-peer rows of ``frames`` (one sequence's, ascending) -> (rows, what the odometry needs of each
    pair). ``scans``: where to keep the pairs' scans for the odometry, when it runs in this process. Rows in the
    cache (:mod:`voxbench.scan.row_cache`) are read back, marked ``_reused``; a pair whose rows are all there is not
    regenerated."""
    from voxbench.tasks import scan_pair

    recipe = _recipe_of(table)
    rows, done = [], []
    table_token, tokens = row_cache.safe_token(_table_token(table)), _row_tokens(table)
    with one_thread():
        for frame in frames:
            keys = _row_keys(table_token, tokens, frame)
            cached = {name: row_cache.load(key) for name, key in keys.items()}
            cached = {name: value for name, value in cached.items() if value is not None}
            if len(cached) < len(keys):
                pair = scan_pair(recipe, table.split, frame)
                frame_rows, info = _computed_rows(table, recipe, pair, frame, cached, scans)
                del pair
                for name, key in keys.items():
                    if name not in cached:
                        row_cache.store(key, info if name is None else frame_rows[name])
            else:
                frame_rows, info = {n: {**r, "_reused": True} for n, r in cached.items() if n is not None}, None
            rows += [frame_rows[name] for name in keys if name is not None]
            if table.odometry_peers:
                done.append(info if info is not None else cached[None])
    return rows, done


def _computed_rows(table: _Table, recipe, pair, frame: int, cached: dict, scans: dict | None) -> tuple[dict, dict]:
    """The rows of one regenerated ``pair`` that are not in ``cached`` (those are kept, marked ``_reused``) ->
    ({row name: row}, the pair's odometry information); the pair is checked against the stored dataset first."""
    stored = _stored_of(table)
    if stored is not None:
        check_pair(pair, stored, min_points=recipe.grid.min_points)
    info = {
        "dataset": recipe.dataset.name,
        "compensation": recipe.scene.compensation,
        "split": table.split,
        "frame": frame,
        "sequence": pair.sequence,
        "speed_mps": pair.speed_mps,
        "regeneration_checked": stored is not None,
    }
    out = {n: {**r, "_reused": True} for n, r in cached.items() if n is not None}
    if table.floor and INIT_ROW not in cached:
        out[INIT_ROW] = _init_row(pair)
    filters = {n: f for n, f in table.filters.items() if n not in cached}
    if filters:
        start = time.perf_counter()
        pair.grid.fit(pair.points_ref)  # the keyframe's voxelisation, counted in every D2D row's time
        fit_ms = 1e3 * (time.perf_counter() - start)
        out.update({r["method"]: r for r in _d2d_rows(pair, filters, fit_ms, table.seed, table.solver_options)})
    peers = [p for p in table.pair_peers if p.name not in cached]
    out.update({r["method"]: r for r in _peer_rows(pair, peers, table.settings)})
    out = {n: {**info, **r} if n not in cached else r for n, r in out.items()}
    odometry = {
        "sequence": pair.sequence,
        "keyframe_scan": pair.keyframe_scan,
        "info": info,
        "T_key_new": pair.T_key_new,
        "T_perturbation": pair.T_perturbation,
    }
    if table.odometry_peers and scans is not None:  # keep the scans for the odometry (with times when KISS-ICP deskews)
        raw = recipe.scene.compensation == "none"
        for k, points, scan in (
            (pair.keyframe_scan, pair.points_ref, pair.key_scan),
            (pair.keyframe_scan + recipe.scene.frame_stride, pair.points_new, pair.new_scan),
        ):
            scans[(pair.sequence, k)] = (points, scan.time_s if raw else None, scan.pose)
    return out, odometry


def _odometry_call(table: _Table, peer: PeerRow, done: list[dict], scans: dict | None = None) -> tuple[list, list]:
    """The odometry rows of ``peer`` over one sequence's pairs ``done`` and its trajectory errors
    (:func:`_odometry_rows`; the scans not in ``scans`` regenerated), or both read back from the cache."""
    key = row_cache.entry_key(
        _table_token(table), "odometry", peer.name, peer.method, peer.settings, [int(d["info"]["frame"]) for d in done]
    )
    cached = row_cache.load(key)
    if cached is not None:
        rows, trajectories = cached
        return [{**r, "_reused": True} for r in rows], trajectories
    with one_thread():
        result = _odometry_rows(
            _recipe_of(table), table.split, peer, done, {} if scans is None else scans, table.settings
        )
    row_cache.store(key, list(result))
    return result


def _pipeline_call(table: _Table) -> list[dict]:
    """KISS-ICP's own pipeline rows of the table (:func:`scene_kiss_pipeline_rows`), or read back from the cache."""
    key = row_cache.entry_key(_table_token(table), "KISS-ICP pipeline", table.pipeline_frames)
    cached = row_cache.load(key)
    if cached is not None:
        return [{**r, "_reused": True} for r in cached]
    with one_thread():
        df = scene_kiss_pipeline_rows(
            _recipe_of(table),
            table.split,
            max_frames=table.pipeline_frames,
            dataset=table.dataset,
            settings=table.settings,
        )
    rows = df.to_dict("records")
    row_cache.store(key, rows)
    return rows


class Poses(dict):
    """``{(frame, method): T_est (4, 4)}`` of a table's D2D rows (``df.attrs["poses"]``), equal only to itself: pandas
    compares the frames' attrs when it concatenates them, and arrays do not compare to one truth value."""

    __eq__ = object.__eq__
    __hash__ = object.__hash__


@dataclass
class _Plan:
    """One table's work: its calls, and what comes back, in the order the rows go."""

    table: _Table
    sequences: dict  # sequence -> its frames (ascending), in sequence order
    missing: dict
    pair_rows: dict = field(default_factory=dict)  # first frame of a call -> rows
    done: dict = field(default_factory=dict)  # sequence -> [(first frame, pair infos)]
    odometry: dict = field(default_factory=dict)  # (sequence, method) -> rows
    trajectories: dict = field(default_factory=dict)  # (sequence, method) -> odometry_errors records
    pipeline_rows: list = field(default_factory=list)

    def frame(self) -> pd.DataFrame:
        rows = []
        for sequence in self.sequences:
            for first in sorted(f for f in self.pair_rows if f in self.sequences[sequence]):
                rows += self.pair_rows[first]
            for peer in self.table.odometry_peers:
                rows += self.odometry.get((sequence, peer.name), [])
        rows += self.pipeline_rows
        poses = Poses({(r["frame"], r["method"]): np.asarray(r[POSE_KEY]) for r in rows if POSE_KEY in r})
        reused = sum(bool(r.get("_reused")) for r in rows)
        df = pd.DataFrame(rows).reindex(columns=list(COLUMNS))
        df.attrs["poses"] = poses
        df.attrs["rows_reused"], df.attrs["rows_computed"] = reused, len(rows) - reused
        df.attrs["missing_peers"] = self.missing
        df.attrs["trajectories"] = [t for key in sorted(self.trajectories) for t in self.trajectories[key]]
        return df


def _plan_table(
    recipe,
    split: str,
    *,
    filters,
    peers,
    frames,
    max_frames,
    dataset,
    check_regeneration: bool,
    settings,
    seed: int,
    solver_options,
    kiss_pipeline: bool,
    floor: bool = False,
) -> _Plan:
    """Check a table's arguments (before any work) and cut it into calls."""
    recipe = _resolve_recipe(recipe)
    if recipe.dataset.family != "scene":
        raise ValueError(
            f"{recipe.path}: run_scan_table needs a scene-family recipe, got family {recipe.dataset.family!r}"
        )
    peers = tuple(peer_row(p) for p in peers)
    names = [p.name for p in peers]
    if len(set(names)) < len(names):
        raise ValueError(f"run_scan_table: two peer rows share a name: {names}")
    missing = {p.name: peer_methods.missing_message(ODOMETRY_METHODS.get(p.method, p.method)) for p in peers}
    if kiss_pipeline:
        missing[peer_methods.KISS_PIPELINE_ROW] = peer_methods.missing_message("kiss-icp")
    missing = {m: msg for m, msg in missing.items() if msg is not None}
    n_split = getattr(recipe.splits, split, None) if split in ("train", "val", "test") else None
    if n_split is None:
        raise ValueError(f"{recipe.path}: unknown split {split!r}; expected train, val or test")
    chosen = list(range(n_split)) if frames is None else sorted({int(f) for f in frames})
    if max_frames is not None:
        if max_frames < 1:
            raise ValueError(f"run_scan_table: max_frames must be >= 1, got {max_frames}")
        chosen = chosen[:max_frames]
    if check_regeneration:
        if dataset is None:
            from voxbench.generate import default_output

            dataset = default_output(recipe)
            if not Path(dataset).exists():
                raise FileNotFoundError(
                    f"{dataset}: no dataset of {recipe.path} to check the regenerated pairs against; "
                    f"voxbench generate {recipe.path} (or check_regeneration=False)"
                )
        from voxbench.data import open_dataset

        with open_dataset(dataset) as ds:  # the file and split named now, not in a worker
            dataset, dataset_hash = str(ds.path), ds.content_hash
            if split not in ds.splits:
                raise ValueError(
                    f"{ds.metadata.get('dataset_id', '?')} ({ds.path}): no split {split!r}; splits: {ds.splits}"
                )
    sequences: dict = {}
    for f in chosen:
        sequences.setdefault(f // recipe.scene.frames_per_sequence, []).append(f)
    table = _Table(
        recipe.text,
        str(recipe.path),
        split,
        dict(filters),
        tuple(p for p in peers if p.name not in missing and p.method not in ODOMETRY_METHODS),
        tuple(p for p in peers if p.name not in missing and p.method in ODOMETRY_METHODS),
        settings,
        seed,
        dict(solver_options or {}),
        dataset if check_regeneration else None,
        max_frames,
        kiss_pipeline and peer_methods.KISS_PIPELINE_ROW not in missing,
        bool(floor),
        dataset_hash if check_regeneration else "",
    )
    return _Plan(table, sequences, missing)


def _execute(plans: list[_Plan], workers: int, progress: bool, client=None) -> None:
    """Run every plan's calls over ``workers`` processes (one: here, in order), or on the dask cluster of ``client``,
    filling in what comes back."""
    from voxbench.estimators.loading import plugin_folders

    serial = workers <= 1 and client is None
    scans: dict = {}  # run here: the pairs' scans, kept for the sequence's odometry
    left = {}  # (plan, sequence) -> pair calls still out
    calls = []
    for i, plan in enumerate(plans):
        if plan.table.pipeline:  # the longest call of a table: first
            calls.append(((i, "pipeline", None), _pipeline_call, (plan.table,)))
    for i, plan in enumerate(plans):
        for sequence, frames in plan.sequences.items():
            chunks = [frames[j : j + FRAMES_PER_CALL] for j in range(0, len(frames), FRAMES_PER_CALL)]
            left[(i, sequence)] = len(chunks)
            for chunk in chunks:
                args = (plan.table, chunk, scans) if serial else (plan.table, chunk)
                calls.append(((i, "pairs", (sequence, chunk[0])), _pairs_call, args))
    if not serial:
        for plan in plans:  # refused here, naming the row, rather than as a worker's pickling error
            for name, spec in plan.table.filters.items():
                try:
                    pickle.dumps(spec)
                except Exception as err:
                    raise ValueError(
                        f"run_scan_table: the filter {name!r} cannot be sent to a worker process ({err}); "
                        "give picklable factories (module-level functions or classes) or workers=1"
                    ) from None

    def on_result(key, result):
        i, kind, sequence = key
        plan = plans[i]
        if kind == "pipeline":
            plan.pipeline_rows = result
            return None
        if kind == "odometry":
            plan.odometry[sequence], plan.trajectories[sequence] = result
            if serial and all((sequence[0], p.name) in plan.odometry for p in plan.table.odometry_peers):
                for k in [k for k in scans if k[0] == sequence[0]]:  # the sequence is done: its scans go
                    del scans[k]
            return None
        rows, done = result
        sequence, first = sequence
        plan.pair_rows[first] = rows
        plan.done.setdefault(sequence, []).extend(done)
        if progress:
            _print_frames(plan.table, rows)
        left[(i, sequence)] -= 1
        if left[(i, sequence)] or not plan.table.odometry_peers:
            return None
        done = sorted(plan.done.pop(sequence), key=lambda d: d["keyframe_scan"])
        return [
            (
                (i, "odometry", (sequence, p.name)),
                _odometry_call,
                (plan.table, p, done, scans) if serial else (plan.table, p, done),
            )
            for p in plan.table.odometry_peers
        ]

    if client is not None:
        from voxbench.dask_calls import run_calls_dask

        run_calls_dask(calls, client, on_result, folders=plugin_folders())
    else:
        pool.run_calls(calls, workers, on_result, folders=[] if serial else plugin_folders())


def _print_frames(table: _Table, rows: list[dict]) -> None:
    by_frame: dict = {}
    for r in rows:
        by_frame.setdefault(r["frame"], []).append(r)
    for frame, frame_rows in by_frame.items():
        print(
            f"{frame_rows[0]['dataset']} {table.split} frame {frame}: forward error (cm) "
            + ", ".join(f"{r['method']} {100 * r['forward_m']:+.2f}" for r in frame_rows),
            flush=True,
        )


def run_scan_table(
    recipe,
    split: str = "test",
    *,
    filters: Mapping[str, FilterFactory | None],
    peers: Iterable[str] = PEERS,
    frames: Iterable[int] | None = None,
    progress: bool = True,
    max_frames: int | None = None,
    dataset=None,
    check_regeneration: bool = True,
    settings=None,
    seed: int = BOOTSTRAP_SEED,
    solver_options: Mapping | None = None,
    kiss_pipeline: bool = False,
    floor: bool = False,
    workers: int = 1,
) -> pd.DataFrame:
    """Table II on the scan pairs of one scene recipe's split: one row per (frame, method).

    recipe: a :class:`~voxbench.recipes.Recipe` or the path of one (scene family).
    filters: ``{name: factory(pair) -> voxel filter, or None}``, one D2D row per entry, the filter
    run at ICET's iteration 7 (:func:`standard_filters` gives no rejection, 2-sigma, 2-sigma + DNN,
    oracle). peers: methods of :data:`PEERS` (``small_gicp-gicp``, ``small_gicp-vgicp``, ``kiss-icp``
    on the pair, ``kiss-icp-odometry`` over the sequence); one whose package is not installed is left
    out and its :func:`voxbench.scan.peers.missing_message` is kept in ``df.attrs["missing_peers"]``
    (:func:`summarize` reports it), not raised. kiss_pipeline: also KISS-ICP's own pipeline on the
    pairs exported in the KITTI layout (:func:`scene_kiss_pipeline_rows`, the last rows). floor: also the
    :data:`INIT_ROW` row of every pair (``T_init`` itself, kind ``floor``: what a method must beat). frames: the
    frame indices to run (default all of the split), in ascending order; max_frames: at most that
    many of them (the first ones).
    dataset: the stored dataset the pairs are checked against (a path or id; default the recipe's
    default output, ``$VOXBENCH_DATA_DIR/<id>.h5``): each regenerated pair must equal its frame
    (:func:`check_pair`, else :class:`RegenerationError` naming the dataset and frame);
    ``check_regeneration=False`` skips it (then no dataset is needed, and the rows say so).
    settings: the peers' settings (default ``voxbench/scan/peers.toml``); seed: the filter batches'
    sampling (per frame, :func:`_frame_rng`); solver_options: extra arguments of
    :func:`~voxbench.scan.icet.solve_scan_points` (e.g. ``remove_moving=True``).
    workers: processes the pairs are spread over, :data:`FRAMES_PER_CALL` at a time (a sequence's
    odometry once its pairs are done); the rows are those of ``workers=1`` in the same order, but
    for the times; the filters must then pickle (:func:`standard_filters`' do).

    Everything starts from the pair's ``T_init`` and each method runs on one thread
    (:func:`one_thread`; with workers, one per process). Returns a DataFrame with the columns of
    :data:`COLUMNS` (m, rad, ms).
    """
    return run_scan_tables(
        [
            dict(
                recipe=recipe,
                split=split,
                filters=filters,
                peers=peers,
                frames=frames,
                max_frames=max_frames,
                dataset=dataset,
                check_regeneration=check_regeneration,
                settings=settings,
                seed=seed,
                solver_options=solver_options,
                kiss_pipeline=kiss_pipeline,
                floor=floor,
            )
        ],
        workers=workers,
        progress=progress,
    )[0]


def run_scan_tables(
    tables: Iterable[Mapping], *, workers: int = 1, progress: bool = True, client=None
) -> list[pd.DataFrame]:
    """:func:`run_scan_table` of each of ``tables`` (mappings of its keyword arguments, ``recipe`` included, but
    ``workers`` and ``progress``), their calls spread together over ``workers`` processes, or over the dask cluster of
    ``client`` (a ``dask.distributed.Client``; the same rows): one table's rows each. Every table's arguments are
    checked before any work."""
    defaults = dict(
        split="test",
        peers=PEERS,
        frames=None,
        max_frames=None,
        dataset=None,
        check_regeneration=True,
        settings=None,
        seed=BOOTSTRAP_SEED,
        solver_options=None,
        kiss_pipeline=False,
        floor=False,
    )
    plans = []
    for t in tables:
        args = {**defaults, **t}
        recipe, split = args.pop("recipe"), args.pop("split")
        plans.append(_plan_table(recipe, split, **args))
    _execute(plans, workers, progress, client)
    return [plan.frame() for plan in plans]


def scene_kiss_pipeline_rows(
    recipe,
    split: str = "test",
    *,
    max_frames: int | None = None,
    dataset=None,
    settings=None,
    dataloader: str = "generic",
) -> pd.DataFrame:
    """The :data:`voxbench.scan.peers.KISS_PIPELINE_ROW` rows of a scene recipe's split: its first ``max_frames`` pairs
    exported in the KITTI layout (:func:`voxbench.kitti.export_kitti`, into a temporary folder; from ``dataset``,
    a path or id, when given, so its scans are checked against it) and KISS-ICP's own pipeline run on each
    sequence (:func:`voxbench.scan.peers.kiss_pipeline_rows`). ``frame`` is the pair's unit index, as in
    :func:`run_scan_table`'s rows, which these can be concatenated with. Raises
    :class:`voxbench.scan.peers.PeerNotInstalled` without kiss-icp.
    """
    import tempfile

    from voxbench.kitti import export_kitti

    recipe = _resolve_recipe(recipe)
    peer_methods._import("kiss-icp")
    rows = []
    with tempfile.TemporaryDirectory(prefix="voxbench-kitti-") as tmp:
        summary = export_kitti(
            dataset if dataset is not None else recipe, Path(tmp) / "export", split=split, max_frames=max_frames
        )
        for seq, info in summary.sequences.items():
            for r in peer_methods.kiss_pipeline_rows(
                summary.path, seq, settings, stride=recipe.scene.frame_stride, dataloader=dataloader
            ):
                rows.append(
                    {**r, "dataset": recipe.dataset.name, "sequence": info["voxbench_sequence"], "speed_mps": np.nan}
                )
    return pd.DataFrame(rows).reindex(columns=list(COLUMNS))
