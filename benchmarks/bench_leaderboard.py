"""Benchmark of ``voxbench leaderboard``: Table II's scan pairs against their one-row-at-a-time baseline, Table I's
PointNet predictions cold and cached, and (``--run``) the whole command against its target.

Table II (``--pairs`` test pairs of each scene recipe, all four tables together; the full recipes when their
datasets are in the data folder, else the ``-mini`` ones), all in this run, on the same pairs, the scenes built
before any timing:

- ``one row at a time``: the pair regenerated and checked, every D2D row solved alone (``register_scan_pair``) and
  every pair peer registered alone (``peers.register_pair``), in this process: what the leaderboard did before;
- ``run_scan_tables, 1 process``: the leaderboard's call (the D2D rows solved together, sharing their first steps;
  GICP and VGICP sharing their preprocessing);
- ``run_scan_tables, W processes``: the same over ``--workers`` processes (their start-up counted).

The KISS-ICP odometry and pipeline rows are left out (they run once per sequence). The ratios are the figures; with
the full table's pair count they give an estimate of Table II's minutes.

Table I: ``score_dataset`` of one scene dataset (``--table-i``, default forest) with an empty predictions cache,
then again with the cache it filled (the PointNet not run).

``--run quick``: ``voxbench leaderboard --quick`` in a fresh data folder and cache (as a clean clone), target
1 min; ``--run full``: ``voxbench leaderboard`` on the data folder's datasets into a temporary folder from an empty
rows and predictions cache, target 20 min; ``--run submission``: one submission's Table II rows (forest and
residential) added to that built leaderboard, target 5 min. Each target gets a ``met`` / ``not met`` line. The
machine may be shared: compare the ratios.

    python benchmarks/bench_leaderboard.py                       # Table II and Table I figures, 2 workers
    python benchmarks/bench_leaderboard.py --run quick           # and the quick leaderboard from nothing
    python benchmarks/bench_leaderboard.py --pairs 0 --table-i '' --run quick full submission --tuning leaderboard/tuning
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("forest", "city", "residential", "control-static")
TARGETS_S = {"quick": 60.0, "full": 20 * 60.0}


def recipe_path(base: str) -> tuple[Path, bool]:
    """(recipe, full): the full recipe when its dataset is in the data folder, else the ``-mini`` one."""
    from voxbench.generate import default_output
    from voxbench.recipes import load_recipe

    full = ROOT / "generators" / f"{base}.toml"
    if default_output(load_recipe(full)).exists():
        return full, True
    return ROOT / "generators" / f"{base}-mini.toml", False


def baseline_table(recipe, frames, filters, peers, dataset) -> float:
    """Seconds of the one-row-at-a-time Table II on ``frames`` (regeneration and check included)."""
    from voxbench.scan import peers as peer_methods
    from voxbench.scan.frames import register_scan_pair
    from voxbench.regeneration import StoredSplit, check_pair
    from voxbench.scan.rows import _frame_rng, one_thread
    from voxbench.tasks import scan_pair

    start = time.perf_counter()
    stored = StoredSplit.load(dataset, "test")
    with one_thread():
        for frame in frames:
            pair = scan_pair(recipe, "test", frame)
            check_pair(pair, stored, min_points=recipe.grid.min_points)
            pair.grid.fit(pair.points_ref)
            for spec in filters.values():
                factory, options = spec if isinstance(spec, tuple) else (spec, {})
                register_scan_pair(
                    pair,
                    voxel_filter=None if factory is None else factory(pair),
                    rng=_frame_rng(0, frame),
                    frame=frame,
                    **options,
                )
            for method in peers:
                peer_methods.register_pair(method, pair.points_ref, pair.points_new, pair.T_init)
    return time.perf_counter() - start


def table_ii(n_pairs: int, workers: int) -> None:
    """The four scene tables on their first ``n_pairs`` test pairs each: one row at a time, then
    ``run_scan_tables`` (the leaderboard's call) on one process and on ``workers``."""
    from voxbench.generate import default_output
    from voxbench.scan.peers import available
    from voxbench.recipes import load_recipe
    from voxbench.scan.names import PEERS
    from voxbench.scan.table import run_scan_tables
    from voxbench.scan.filters import standard_filters
    from voxbench.tasks import scene_and_trajectory

    peers = tuple(m for m in PEERS if m != "kiss-icp-odometry" and available(m))
    tables, total_frames, names = [], 0, []
    for base in SCENES:
        path, full = recipe_path(base)
        recipe = load_recipe(path)
        dataset = default_output(recipe)
        if not dataset.exists():
            print(f"{path.name}: no dataset at {dataset} (voxbench generate {path}); left out")
            continue
        frames = list(range(min(n_pairs, recipe.splits.test)))
        filters = standard_filters(bias_threshold_m=recipe.dataset.bias_threshold_m)
        tables.append(dict(recipe=recipe, filters=filters, peers=peers, frames=frames, dataset=dataset))
        total_frames += recipe.splits.test
        names.append(path.stem)
    n = sum(len(t["frames"]) for t in tables)
    print(f"Table II on {n} test pairs ({', '.join(names)}): D2D rows (no DNN), pair peers {', '.join(peers)}")
    t_base = 0.0
    for t in tables:
        scene_and_trajectory(t["recipe"], "test", 0)  # the scenes built before any timing (once per process)
        t_base += baseline_table(t["recipe"], t["frames"], t["filters"], peers, t["dataset"])
    times = {}
    for w in sorted({1, workers}):
        start = time.perf_counter()
        run_scan_tables(tables, workers=w, progress=False)
        times[w] = time.perf_counter() - start
    print(f"  one row at a time, 1 process: {t_base:7.1f} s  ({t_base / n:.2f} s a pair)")
    for w, t in times.items():
        print(f"  run_scan_tables, {w} process{'es' * (w > 1)}: {t:7.1f} s  ({t / n:.2f} s a pair, {t_base / t:.2f}x)")
    print(
        f"  the whole Table II ({total_frames} pairs, these rows) at these rates: {total_frames * t_base / n / 60:.1f} min "
        f"one row at a time, {total_frames * times[workers] / n / 60:.1f} min on {workers} processes "
        "(the odometry and KISS-ICP pipeline rows not counted)"
    )


def table_i(base: str) -> None:
    from voxbench.leaderboard import ensure_dataset, score_dataset

    path, full = recipe_path(base)
    dataset = ensure_dataset(path, progress=False)
    with tempfile.TemporaryDirectory(prefix="voxbench-bench-cache-") as cache:
        os.environ["VOXBENCH_CACHE_DIR"] = cache
        times = []
        for _ in range(2):
            start = time.perf_counter()
            score_dataset(
                path.stem,
                dataset,
                quick=not full,
                progress=False,
                checkpoints=Path(cache) / "ck",
                train_missing=not full,
            )
            times.append(time.perf_counter() - start)
    print(
        f"Table I on {path.stem}: {times[0]:.1f} s with an empty predictions cache, {times[1]:.1f} s from the "
        f"cache ({times[0] / times[1]:.1f}x)"
    )


def _timed(cmd: list[str], env: dict) -> tuple[float, list[str]]:
    """(seconds, the ``took`` lines) of one command, run from the repository; exits naming it when it fails."""
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode:
        sys.exit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    return seconds, [line for line in done.stdout.splitlines() if " took " in line]


def _report(what: str, seconds: float, target: float, stages=()) -> None:
    print(f"{what}: {seconds / 60:.1f} min")
    for line in stages:
        print("  " + line.split(": ", 1)[1])
    print(f"  target <= {target / 60:.0f} min: {'met' if seconds <= target else 'not met'}")


def run_commands(kinds: list[str], workers: int, tuning: Path | None) -> None:
    """Time ``voxbench leaderboard --quick`` from nothing (a clean clone: no datasets, no cache), the full
    ``voxbench leaderboard`` from an empty rows and predictions cache (the data folder's datasets, the committed
    checkpoints, and the validation choices of ``tuning`` when given: a folder of ``<scene>.json``), and one added
    submission's Table II rows on a built leaderboard (``voxbench evaluate --scan-table`` of the PointNet on forest
    and residential, then ``voxbench leaderboard`` again, everything else read back from the caches)."""
    import shutil

    with tempfile.TemporaryDirectory(prefix="voxbench-bench-lb-") as tmp:
        tmp = Path(tmp)
        w = ["--workers", str(workers)]
        if "quick" in kinds:
            env = dict(os.environ, VOXBENCH_DATA_DIR=str(tmp / "data"), VOXBENCH_CACHE_DIR=str(tmp / "cache-quick"))
            seconds, stages = _timed(["voxbench", "leaderboard", "--quick", "--out", str(tmp / "quick"), *w], env)
            _report("voxbench leaderboard --quick (no datasets, no cache)", seconds, TARGETS_S["quick"], stages)
        out, env = tmp / "full", dict(os.environ, VOXBENCH_CACHE_DIR=str(tmp / "cache-full"))
        if "full" in kinds or "submission" in kinds:
            if tuning is not None:
                shutil.copytree(tuning, out / "tuning")
            seconds, stages = _timed(["voxbench", "leaderboard", "--out", str(out), *w], env)
            if "full" in kinds:
                note = "committed validation choices" if tuning is not None else "tuned here"
                _report(f"voxbench leaderboard (empty rows and predictions cache; {note})", seconds, 20 * 60.0, stages)
        if "submission" in kinds:
            start = time.perf_counter()
            for scene in ("forest", "residential"):
                cmd = ["voxbench", "evaluate", "--estimator", "baselines/pointnet", "--data", f"voxbench/{scene}-v3"]
                cmd += ["--scan-table", "--out", str(out / "submissions" / f"pointnet-plugin-{scene}"), *w]
                _timed(cmd, env)
            _, stages = _timed(["voxbench", "leaderboard", "--out", str(out), *w], env)
            seconds = time.perf_counter() - start
            _report("one submission's Table II rows (forest, residential) added to a built leaderboard", seconds, 300.0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=16, help="Table II: test pairs per recipe (0: skip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--table-i", default="forest", help="the scene dataset of the Table I figure ('' to skip)")
    ap.add_argument(
        "--run",
        choices=["quick", "full", "submission"],
        nargs="*",
        default=[],
        help="also time the commands: the quick run from nothing, the full run from empty caches, one submission added",
    )
    ap.add_argument(
        "--tuning",
        type=Path,
        default=None,
        help="with --run full: the validation choices to start from (e.g. leaderboard/tuning; default: tuned in the run)",
    )
    args = ap.parse_args(argv)
    print(f"{os.cpu_count()} cores, numpy {np.__version__}, Python {sys.version.split()[0]}")
    if args.pairs:
        table_ii(args.pairs, args.workers)
    if args.table_i:
        table_i(args.table_i)
    if args.run:
        run_commands(args.run, args.workers, args.tuning)


if __name__ == "__main__":
    main()
