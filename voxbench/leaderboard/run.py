"""``voxbench leaderboard``: the run, a short sequence of the package's steps — datasets, checkpoints, scoring,
Table II, KITTI, submissions, tables, plots, README."""

from __future__ import annotations

import contextlib
import functools
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from voxbench.data.locks import folder_lock, staged_folder
from voxbench.leaderboard.readme import _plot, roc_curves_path, write_readme
from voxbench.leaderboard.scoring import check_checkpoints, score_dataset
from voxbench.leaderboard.scan_submissions import rescore_scan_submissions
from voxbench.leaderboard.submissions import add_submission_detectors, rejected_frame, rescore_submissions
from voxbench.leaderboard.suite import (
    CONTROL,
    FULL_SCAN_FRAMES,
    QUICK_SCAN_FRAMES,
    SUITE,
    current_dataset,
    default_baselines,
    default_generators,
    ensure_dataset,
)
from voxbench.leaderboard.table_ii import kitti_recipe, run_kitti, run_scan_tables
from voxbench.leaderboard.tables import results_frame
from voxbench.pool import run_calls


def _datasets(
    datasets: tuple[str, ...], suffix: str, recipe_dir: Path, workers: int, progress: bool, also: tuple[str, ...] = ()
) -> dict[str, Path]:
    """{dataset name: file} of the suite's recipes ``<recipe_dir>/<base><suffix>.toml``, generated or reused.

    With several workers, the datasets to generate (those of ``also`` too: Table II's control) are made side by
    side, one process each (a ``-mini`` dataset takes seconds: one process each beats spawning workers for each);
    a single one gets all the workers. The files are the same either way."""
    recipes = [recipe_dir / f"{base}{suffix}.toml" for base in (*datasets, *also)]
    todo = [r for r in dict.fromkeys(recipes) if r.exists() and current_dataset(r) is None]
    if workers > 1 and len(todo) > 1:
        quiet = functools.partial(ensure_dataset, workers=1, progress=False)  # each prints its summary
        calls = [(r, quiet, (r,)) for r in todo]
        run_calls(calls, min(workers, len(todo)), lambda key, path: None)
    return {
        base + suffix: ensure_dataset(recipe_dir / f"{base}{suffix}.toml", workers=workers, progress=progress)
        for base in datasets
    }


def _staged(write):
    """``write(out, ...)`` into a staging folder of ``out``, each file renamed into place once all are written
    (:func:`voxbench.data.locks.staged_folder`): a kill leaves each file whole, the old one or the new."""

    @functools.wraps(write)
    def staged(out: Path, *args, **kwargs):
        with staged_folder(out) as tmp:
            (tmp / "plots").mkdir()
            made = write(tmp, *args, **kwargs)
        return made and {title: out / path.relative_to(tmp) for title, path in made.items()}

    return staged


def _one_run_per_out(run):
    """``run`` holding ``<out>/.voxbench.lock``: a second run into the same ``out`` stops at once (LockBusy naming
    the first's pid and command), before any work."""

    @functools.wraps(run)
    def locked(**kwargs):
        out = _writable(Path(kwargs.get("out", "leaderboard")))
        with folder_lock(out, "the leaderboard folder"):
            return run(**kwargs)

    return locked


@_staged
def _write_csvs(out: Path, results, submissions, rejected, scan_results, scan_submissions=()) -> None:
    """results.csv, rejected_submissions.csv, by_group.csv and (with Table II) scan_table.csv (the submissions' rows
    last) and moving_detection.csv under ``out``."""
    if scan_results:
        frames = [sr.frames for sr in scan_results] + [s["frames"] for s in scan_submissions]
        pd.concat(frames, ignore_index=True).to_csv(out / "scan_table.csv", index=False)
        detection = [
            sr.moving_detection.assign(scene=sr.name) for sr in scan_results if sr.moving_detection is not None
        ]
        if detection:
            pd.concat(detection, ignore_index=True).to_csv(out / "moving_detection.csv", index=False)
    results_frame(results, submissions, scan_results).to_csv(out / "results.csv", index=False)
    rejected_frame(rejected).to_csv(out / "rejected_submissions.csv", index=False)
    groups = [r.by_cause.assign(dataset=r.name) for r in results if r.by_cause is not None]
    if groups:
        pd.concat(groups, ignore_index=True).to_csv(out / "by_group.csv", index=False)


def _flagged_frame(result):
    """The test frame of ``result`` with the most voxels, solved (fixed correspondences) and filtered by 2-sigma and by
    the hybrid DNN filter at the preliminary solution: what :func:`voxbench.plots.leaderboard.flagged_voxels` draws."""
    from voxbench.plots.leaderboard import FlaggedFrame
    from voxbench.scan.filters import sigma2_filter
    from voxbench.scan.solver import solve_scan
    from voxbench.scan.voxels import ScanVoxels

    truth = result.arrays["truth"]
    frame = truth["frame"]
    ids, counts = np.unique(frame, return_counts=True)
    f = ids[np.argmax(counts)]
    idx = np.flatnonzero(frame == f)
    batch = result.arrays["test_batch"].take(idx)
    voxels = ScanVoxels.from_batch(batch)
    preliminary = solve_scan(voxels)
    keep_sigma = sigma2_filter(voxels, preliminary)
    keep_dnn = result.arrays["hybrid"].as_voxel_filter()(voxels, preliminary)
    return FlaggedFrame(result.name, f, batch, keep_sigma, keep_dnn, truth["bias_label"][idx])


@_staged
def _write_plots(out: Path, results, scan_results) -> dict[str, Path]:
    """The README's plots under ``out/plots/``: {title: PNG path}."""
    from voxbench.plots.leaderboard import error_histograms, flagged_voxels, monitor_vs_error
    from voxbench.plots.tables import plot_summary

    plots = {
        "ROC curves of the bias detectors": roc_curves_path(results, out),
        "Monitor statistic against the true D2D error (paper Fig. 5)": _plot(
            out, "monitor-vs-error.png", monitor_vs_error, results
        ),
        "Per-voxel compact error histograms": _plot(out, "error-histograms.png", error_histograms, results),
    }
    for r in results:
        if "test_batch" in r.arrays:
            plots[f"{r.name}: voxels flagged by 2-sigma and by the DNN (paper Fig. 7)"] = _plot(
                out, f"flagged-{r.name}.png", flagged_voxels, _flagged_frame(r)
            )
    if scan_results:
        plots["Table II analog: RMS forward error per method, with 95% intervals over frames"] = plot_summary(
            pd.concat([sr.summary for sr in scan_results], ignore_index=True), out / "plots" / "scan-table.png"
        )
    return plots


@_one_run_per_out
def run_leaderboard(
    *,
    quick: bool = False,
    out: str | Path = "leaderboard",
    workers: int = 1,
    datasets: tuple[str, ...] = SUITE,
    recipe_dir: str | Path | None = None,
    progress: bool = True,
    train_missing: bool | None = None,
    allow_untrained: bool = False,
    scan_recipes: tuple[str, ...] | None = None,
    scan_frames: int | None = None,
    kitti: str | Path | None = None,
    kitti_sequences: tuple[str, ...] | None = None,
    baselines: str | Path | None = None,
    ablations: bool = False,
    executor: str = "processes",
    scheduler: str | None = None,
) -> Path:
    """Generate or reuse the suite's datasets, score every baseline, write ``out/README.md``.

    quick: the ``-mini`` recipes (minutes on 2 cores). recipe_dir: where the recipes are
    (``<name>.toml``, ``<name>-mini.toml``; default ``generators/`` of the checkout,
    :func:`~voxbench.leaderboard.suite.default_generators`); baselines: the baseline folders (default
    ``baselines/`` of the checkout). The PointNet of each dataset is the checkpoint whose card
    names it (``load("baselines/pointnet", dataset=ds)``); when none does, ``train_missing`` (default:
    ``quick``, whose ``-mini`` datasets have no committed checkpoints) trains one here and keeps it in
    ``out/checkpoints/pointnet/<dataset name>/`` for the next run, ``allow_untrained`` scores the
    untrained network, and otherwise the run stops with the ``voxbench train`` command that makes
    it. Table II (:func:`~voxbench.leaderboard.table_ii.score_scan_table`) runs on the test scan pairs of
    ``scan_recipes`` (default: the scenes of ``datasets`` and the :data:`~voxbench.leaderboard.suite.CONTROL`),
    at most ``scan_frames`` each (default :data:`~voxbench.leaderboard.suite.QUICK_SCAN_FRAMES` for ``quick``,
    else :data:`~voxbench.leaderboard.suite.FULL_SCAN_FRAMES`; 0: every pair); the DNN filter of each is the hybrid filter of its dataset's PointNet (the control's:
    :data:`~voxbench.leaderboard.suite.CONTROL_NETWORK`'s). kitti: a folder in the KITTI odometry layout;
    when given, :func:`~voxbench.leaderboard.table_ii.run_kitti` adds its dataset (``generators/kitti.toml``, or
    ``kitti-mini.toml`` with ``quick``, test sequences ``kitti_sequences`` if given) to Table I and its
    test pairs to Table II. ablations: Table II's ``@ iteration k`` and ``(defaults)`` rows too (they cost most and
    add least; the rows of a run without them are read back from the rows cache). executor: ``processes`` (``workers``
    local processes) or ``dask``: Table II's pairs, tuning candidates and odometry runs on the dask.distributed cluster
    at ``scheduler`` (an address; default a LocalCluster of ``workers`` processes), the same rows. Returns the README's
    path.
    """
    start = time.perf_counter()
    out = _writable(Path(out))
    recipe_dir = Path(recipe_dir) if recipe_dir is not None else default_generators()
    baselines = Path(baselines) if baselines is not None else default_baselines()
    if kitti is not None:  # the folder, and each sequence of its recipe with its poses, read before any work
        _check_kitti(kitti, out, quick=quick, sequences=kitti_sequences, recipe_dir=recipe_dir)
    suffix = "-mini" if quick else ""
    max_frames = (QUICK_SCAN_FRAMES if quick else FULL_SCAN_FRAMES) if scan_frames is None else scan_frames or None
    train_missing = quick if train_missing is None else train_missing
    checkpoints = out / "checkpoints" / "pointnet"
    found = {"checkpoints": checkpoints, "train_missing": train_missing, "allow_untrained": allow_untrained}
    stage = _Stages(progress)
    # datasets, then every missing checkpoint at once (before any scoring)
    control = (CONTROL,) if scan_recipes is None or CONTROL in scan_recipes else ()
    paths = _datasets(datasets, suffix, recipe_dir, workers, progress, also=control)
    if not train_missing and not allow_untrained:
        check_checkpoints(paths, checkpoints, baselines=baselines)
    stage("datasets")
    # Table I: every baseline on every dataset
    results = _score_datasets(paths, quick=quick, progress=progress, baselines=baselines, found=found)
    stage("Table I")
    # Table II: the scene recipes' and the control's test scan pairs
    with _executor(executor, scheduler, workers) as client:
        scan_results = _table_ii(
            results,
            datasets,
            scan_recipes,
            suffix,
            recipe_dir,
            paths,
            workers,
            progress,
            max_frames,
            out,
            ablations,
            client,
        )
    stage("Table II")
    if kitti is not None:  # KITTI: a column of Table I and a scene of Table II
        kitti_result, kitti_scans = run_kitti(
            kitti,
            out,
            quick=quick,
            sequences=kitti_sequences,
            recipe_dir=recipe_dir,
            workers=workers,
            progress=progress,
            max_frames=max_frames,
            baselines=baselines,
            **found,
        )
        results.append(kitti_result)
        scan_results.append(kitti_scans)
        paths[kitti_result.name] = kitti_scans.dataset_path
        stage("KITTI")
    # submissions re-scored, then the tables, plots and README
    submissions, rejected = rescore_submissions(out / "submissions", paths)
    add_submission_detectors(results, submissions)  # their bias scores in the Detection table and roc.png
    scan_submissions, scan_rejected = rescore_scan_submissions(out / "submissions", submissions, scan_results)
    rejected += scan_rejected
    _write_csvs(out, results, submissions, rejected, scan_results, scan_submissions)
    plots = _write_plots(out, results, scan_results)
    stage("submissions, tables and plots")
    return write_readme(
        out,
        results,
        submissions,
        rejected,
        plots,
        quick=quick,
        seconds=time.perf_counter() - start,
        scan_results=scan_results,
        scan_frames=scan_frames,
        stages=stage.seconds,
        workers=workers,
        scan_submissions=scan_submissions,
        options=(" --ablations" if ablations else "") + (" --executor dask" if executor == "dask" else ""),
    )


def _table_ii(
    results, datasets, scan_recipes, suffix, recipe_dir, paths, workers, progress, max_frames, out, ablations, client
):
    """Table II of the run (:func:`~voxbench.leaderboard.table_ii.run_scan_tables`), tuned into ``out/tuning``."""
    return run_scan_tables(
        results,
        datasets if scan_recipes is None else None,
        scan_recipes,
        suffix=suffix,
        recipe_dir=recipe_dir,
        paths=paths,
        workers=workers,
        progress=progress,
        max_frames=max_frames,
        tuning_dir=out / "tuning",
        ablations=ablations,
        client=client,
    )


@contextlib.contextmanager
def _executor(executor: str, scheduler: str | None, workers: int):
    """None for local processes, or a dask Client (:func:`voxbench.generate.executors.dask_client`)."""
    if executor == "processes":
        if scheduler is not None:
            raise ValueError("--scheduler: give --executor dask too")
        yield None
    elif executor == "dask":
        from voxbench.generate.executors import dask_client

        with dask_client(scheduler, workers) as client:
            yield client
    else:
        raise ValueError(f"executor {executor!r}: expected 'processes' or 'dask'")


def _writable(out: Path) -> Path:
    """``out`` and its ``plots/`` made, and checked writable before any work (the tables are written at the end)."""
    (out / "plots").mkdir(parents=True, exist_ok=True)
    for folder in (out, out / "plots"):  # checked before any work: the tables are written at the end
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ValueError(f"out={str(out)!r} (--out): cannot write in {folder}, where the leaderboard's files go")
    return out


def _check_kitti(kitti, out: Path, *, quick: bool, sequences, recipe_dir: Path) -> None:
    """The KITTI folder, and each sequence of its recipe with its poses, read before any work."""
    from voxbench import tasks
    from voxbench.kitti import open_sequence
    from voxbench.recipes import load_recipe

    recipe = load_recipe(kitti_recipe(kitti, out, quick=quick, sequences=sequences, recipe_dir=recipe_dir))
    for split in recipe.split_sizes:
        for seq in tasks.kitti_sequences(recipe, split):
            open_sequence(tasks.kitti_root(recipe), seq).need_poses()


def _score_datasets(paths: dict, *, quick: bool, progress: bool, baselines: Path, found: dict) -> list:
    """Table I: every baseline scored on every dataset of ``paths`` (``found``: where the checkpoints are and what to do
    when one is missing)."""
    results = []
    for name, path in paths.items():
        if progress:
            print(f"scoring {name} ...", flush=True)
        results.append(score_dataset(name, path, quick=quick, progress=progress, baselines=baselines, **found))
    return results


class _Stages:
    """The minutes of each stage of a run, said in the README: ``stage(name)`` adds the time since the last call to
    ``seconds[name]`` (and prints it with ``progress``)."""

    def __init__(self, progress: bool):
        self.progress, self.seconds, self.lap = progress, {}, time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - self.lap
        self.lap = now
        if self.progress:
            print(f"voxbench leaderboard: {name} took {self.seconds[name] / 60:.1f} min", flush=True)
