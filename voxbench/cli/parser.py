"""The ``voxbench`` command line: :func:`build_parser` with one ``_add_<command>(sub)`` per subcommand, and the
argument types they share.
"""

from __future__ import annotations

import argparse
import os

from voxbench.cli.commands import (
    _cmd_check,
    _cmd_evaluate,
    _cmd_export_kitti,
    _cmd_fetch,
    _cmd_generate,
    _cmd_info,
    _cmd_leaderboard,
    _cmd_ls,
    _cmd_publish,
    _cmd_render_scan,
    _cmd_sweep,
    _cmd_train,
)


#: The command's description in ``voxbench --help``.
DESCRIPTION = "The ``voxbench`` command: generate datasets, inspect them, render scans, train, evaluate, rank."


def _scene_family(text: str) -> str:
    """A ``--scene`` value: a family of the scene registry (:data:`voxbench.scenes.SCENE_GENERATORS`)."""
    from voxbench.scenes import SCENE_GENERATORS

    if text not in SCENE_GENERATORS:
        raise argparse.ArgumentTypeError(f"unknown scene family {text!r}; known: {', '.join(SCENE_GENERATORS)}")
    return text


def _cores() -> int:
    """The cores this process may run on (its CPU affinity), the default of ``--workers`` where results do not
    depend on it."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be at least 0, got {value}")
    return value


def _add_call_timeout(p) -> None:
    """``--call-timeout``, of the commands that run Table II in worker processes."""
    p.add_argument(
        "--call-timeout",
        type=_positive_seconds,
        default=None,
        metavar="SECONDS",
        help="Table II: the most seconds one unit of work (a few scan pairs, an odometry run) may take before the run "
        "stops with an error naming it and ends its workers (default: $VOXBENCH_CALL_TIMEOUT_S, else no limit)",
    )


def _frames_or_all(text: str) -> int:
    """``all`` (0: every pair) or a positive number of scan pairs."""
    return 0 if text.strip().lower() == "all" else _positive_int(text)


def _positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0 (``nan``, ``inf``, 0 and negatives refused)."""
    import math

    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0 (omit it for no limit), got {text!r}")
    return value


def _add_generate(sub) -> None:
    """The ``voxbench generate`` subcommand."""
    g = sub.add_parser("generate", help="generate a dataset from a recipe (generators/*.toml)")
    g.add_argument("recipe", help="recipe file (generators/forest-mini.toml) or a shipped recipe's name (forest-mini)")
    g.add_argument("-o", "--output", help="output .h5 (default: $VOXBENCH_DATA_DIR/<dataset id>.h5)")
    g.add_argument(
        "--workers", type=_positive_int, default=1, help="worker processes (the dataset is the same for any number)"
    )
    g.add_argument(
        "--executor",
        choices=["processes", "dask"],
        default="processes",
        help="processes: local worker processes; dask: tasks on a dask.distributed cluster (extra 'dask')",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="with --executor dask: the scheduler's address (default: a LocalCluster of --workers processes)",
    )
    g.add_argument(
        "--compression",
        choices=["gzip", "lzf", "none"],
        default="gzip",
        help="of the final file: gzip (any HDF5 reader), lzf (h5py; finalizing ~3x faster, ~10%% larger) or "
        "none (the fastest, ~19%% larger); the content hash is the same",
    )
    g.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    g.add_argument("--no-resume", action="store_true", help="ignore the shards of an interrupted run")
    g.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=_cmd_generate)


def _add_info(sub) -> None:
    """The ``voxbench info`` subcommand."""
    i = sub.add_parser("info", help="show a dataset's metadata, counts, class balance and hash status")
    i.add_argument("dataset", help="a .h5 file or a dataset id (voxbench/<name>-v<N>)")
    i.add_argument("--verify", action="store_true", help="recompute the content hash")
    i.set_defaults(func=_cmd_info)


def _add_ls(sub) -> None:
    """The ``voxbench ls`` subcommand."""
    ls = sub.add_parser("ls", help="list the datasets in $VOXBENCH_DATA_DIR")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=_cmd_ls)


def _add_render_scan(sub) -> None:
    """The ``voxbench render-scan`` subcommand."""
    r = sub.add_parser("render-scan", help="simulate a scan of a scene and write a PNG (top-down and range image)")
    r.add_argument(
        "--scene",
        nargs="+",
        type=_scene_family,
        default=None,
        help="scene families of voxbench.scenes' registry (default: all of them)",
    )
    r.add_argument("--sensor", default="hdl64e")
    r.add_argument("--speed", type=float, default=10.0, help="vehicle speed, m/s")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("-o", "--output", default="out", help="output folder")
    r.set_defaults(func=_cmd_render_scan)


def _add_train(sub) -> None:
    """The ``voxbench train`` subcommand."""
    t = sub.add_parser("train", help="train a learned baseline, e.g. baselines/pointnet")
    t.add_argument("baseline", help="baseline folder")
    t.add_argument("--data", required=True, help="training dataset (.h5 or id)")
    t.add_argument("--epochs", type=_positive_int, default=None)
    t.add_argument("--seed", type=_non_negative_int, default=0)
    t.add_argument(
        "--max-seconds",
        type=_positive_seconds,
        default=None,
        help="stop training after this wall time (the best epoch is kept)",
    )
    t.add_argument(
        "--patience", type=_positive_int, default=None, help="early stopping: epochs without a better validation error"
    )
    t.add_argument(
        "--max-train-tasks", type=_positive_int, default=None, help="fit on the first N tasks of the train split only"
    )
    t.add_argument("--out", default=None, help="where to write the checkpoint and card (default: the baseline folder)")
    t.add_argument(
        "--variant",
        default=None,
        help="the network variant, a [variants.<name>] table of the baseline's config.toml (pointnet: small, "
        "the default, or paper); the checkpoint is written as weights-<variant>.pt and card-<variant>.json",
    )
    t.add_argument(
        "--iterations",
        type=_positive_int,
        default=None,
        help="passes of an iterative network, overriding its variant's (pointnet: 2; 1 trains a single pass, which "
        "stays stable on the 100k-task modelnet40-lidar split where two shared-weight passes diverge)",
    )
    t.set_defaults(func=_cmd_train)


def _add_evaluate(sub) -> None:
    """The ``voxbench evaluate`` subcommand."""
    e = sub.add_parser("evaluate", help="score an estimator on a dataset and write a submission record")
    e.add_argument("--estimator", required=True, help="baseline folder, module:attr, or entry-point name")
    e.add_argument("--data", required=True, help="dataset (.h5 or id)")
    e.add_argument("--split", default="test", help="the split predicted (default test; another needs --out)")
    e.add_argument(
        "--out",
        default=None,
        help="submission folder (default: leaderboard/submissions/<name>-<dataset name> in the current folder, read "
        "by voxbench leaderboard; for a -mini dataset leaderboard/quick/submissions/..., read by voxbench "
        "leaderboard --quick)",
    )
    e.add_argument(
        "--allow-untrained",
        action="store_true",
        help="score an estimator that has no checkpoint for this dataset with untrained weights "
        "(refused otherwise, naming the voxbench train command)",
    )
    e.add_argument("--overwrite", action="store_true", help="replace a submission already in the folder")
    e.add_argument(
        "--scan-table",
        action="store_true",
        help="also run it in Table II on the scene's test scan pairs: as the DNN filter of 2-sigma + DNN (a "
        "translation) or as a filter alone (a bias_score), with and without the consensus test first; the rows go "
        "into the submission folder and voxbench leaderboard shows them beside the baselines",
    )
    e.add_argument(
        "--scan-frames",
        type=_positive_int,
        default=None,
        metavar="N",
        help="with --scan-table: the first N test scan pairs only (default: all)",
    )
    e.add_argument(
        "--workers",
        type=_positive_int,
        default=_cores(),
        help="with --scan-table: processes the scan pairs are spread over (default: this machine's cores)",
    )
    _add_call_timeout(e)
    e.set_defaults(func=_cmd_evaluate)


def _add_check(sub) -> None:
    """The ``voxbench check`` subcommand."""
    c = sub.add_parser(
        "check",
        help="check that an estimator keeps the contract (voxbench.estimators.check_estimator) and say what passed",
    )
    c.add_argument(
        "spec", help="baseline folder, module:attr (a module in the current folder is found), or entry point"
    )
    c.add_argument(
        "--data",
        default=None,
        help="check it loaded for this dataset (.h5 or id: its checkpoint) on the first tasks of --split, "
        "instead of synthetic tasks",
    )
    c.add_argument("--split", default="val", help="with --data: the split whose first tasks are used (default val)")
    c.add_argument("--tasks", type=_positive_int, default=24, help="with --data: how many tasks (default 24)")
    c.set_defaults(func=_cmd_check)


def _add_leaderboard(sub) -> None:
    """The ``voxbench leaderboard`` subcommand."""
    lb = sub.add_parser("leaderboard", help="generate datasets, train/load baselines, evaluate all, write leaderboard/")
    lb.add_argument("--quick", action="store_true", help="the -mini recipes (minutes on 2 cores)")
    lb.add_argument(
        "--out", default=None, help="output folder (default: leaderboard/, or leaderboard/quick/ with --quick)"
    )
    lb.add_argument(
        "--workers",
        type=_positive_int,
        default=_cores(),
        help="worker processes for every stage: generation, Table II's scan pairs (default: this machine's cores; "
        "the same results for any number, each method timed on one thread)",
    )
    lb.add_argument(
        "--train-missing",
        action="store_true",
        help="train a PointNet here (at most 10 min) for a dataset no checkpoint names, kept in "
        "<out>/checkpoints/ (always on with --quick)",
    )
    lb.add_argument(
        "--allow-untrained",
        action="store_true",
        help="score an untrained PointNet for a dataset no checkpoint names (refused otherwise)",
    )
    lb.add_argument(
        "--scan-frames",
        type=_frames_or_all,
        default=None,
        metavar="N",
        help="Table II: at most the first N test scan pairs of each scene recipe, or 'all' (default: "
        "leaderboard.FULL_SCAN_FRAMES, 150; leaderboard.QUICK_SCAN_FRAMES, 6, with --quick)",
    )
    lb.add_argument(
        "--ablations",
        action="store_true",
        help="Table II's ablation rows too: each filter at the other filter iterations (@ iteration k) and each tuned "
        "peer with its defaults ((defaults)); the other rows are read back from the rows cache",
    )
    lb.add_argument(
        "--executor",
        choices=["processes", "dask"],
        default="processes",
        help="Table II's scan pairs, tuning candidates and odometry runs: on --workers local processes, or as tasks "
        "of a dask.distributed cluster (extra 'dask'; the same rows)",
    )
    lb.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="with --executor dask: the scheduler's address (default: a LocalCluster of --workers processes)",
    )
    _add_call_timeout(lb)
    lb.add_argument(
        "--kitti",
        default=None,
        metavar="DIR",
        help="a KITTI odometry folder (sequences/NN/velodyne, poses/NN.txt): adds Table I's KITTI row and "
        "Table II on its test sequences (generators/kitti.toml; kitti-mini.toml with --quick)",
    )
    lb.add_argument(
        "--kitti-sequences",
        nargs="+",
        default=None,
        metavar="NN",
        help="with --kitti: the test sequences (default: the recipe's, 09 10)",
    )
    lb.set_defaults(func=_cmd_leaderboard)


def _add_sweep(sub) -> None:
    """The ``voxbench sweep`` subcommand."""
    sw = sub.add_parser("sweep", help="findings (d)-(e): Table II's D2D rows along the forest's speed or foliage")
    sw.add_argument(
        "sweep",
        choices=["speed", "foliage"],
        help="speed: the forest at 5/10/20/30 m/s; foliage: its crown leaves 15/30/45/60 cm at 20 m/s",
    )
    sw.add_argument("--quick", action="store_true", help="the -mini recipes (2 frames each, a minute on 2 cores)")
    sw.add_argument(
        "--out",
        default=None,
        help="output folder (default: leaderboard/sweeps/, or leaderboard/quick/sweeps/ with --quick)",
    )
    sw.add_argument("--max-frames", type=_positive_int, default=None, help="at most this many frames per recipe")
    sw.add_argument(
        "--checkpoints",
        default=None,
        help="another folder to search for the forest PointNet's checkpoint (default: leaderboard/checkpoints, "
        "or leaderboard/quick/checkpoints with --quick); none found: no 2sigma+dnn row",
    )
    sw.add_argument(
        "--workers",
        type=_positive_int,
        default=_cores(),
        help="worker processes for the sweep datasets and their scan pairs (default: this machine's cores; "
        "the same results for any number)",
    )
    sw.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    sw.set_defaults(func=_cmd_sweep)


def _add_export_kitti(sub) -> None:
    """The ``voxbench export-kitti`` subcommand."""
    from voxbench.recipes import COMPENSATIONS  # the modes a recipe's [scene] compensation takes

    ek = sub.add_parser("export-kitti", help="write a scene recipe's (or dataset's) split in the KITTI odometry layout")
    ek.add_argument("source", help="a scene recipe (generators/forest-mini.toml) or a dataset (.h5 or id)")
    ek.add_argument("--out", required=True, help="output folder (sequences/NN/..., poses/NN.txt, voxbench.json)")
    ek.add_argument("--split", default="test", choices=["train", "val", "test"])
    ek.add_argument(
        "--compensation",
        default=None,
        choices=list(COMPENSATIONS),
        help="motion compensation of the written scans (default: the recipe's [scene] compensation)",
    )
    ek.add_argument(
        "--max-frames",
        type=_positive_int,
        default=None,
        metavar="N",
        help="only the split's first N scan pairs (and the sequences they are in)",
    )
    ek.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    ek.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    ek.set_defaults(func=_cmd_export_kitti)


def _add_publish(sub) -> None:
    """The ``voxbench publish`` subcommand."""
    pu = sub.add_parser("publish", help="write a canonical release of a dataset's evaluation splits (+ manifest.json)")
    pu.add_argument("dataset", help="a .h5 file or a dataset id (voxbench/<name>-v<N>)")
    pu.add_argument("--out", required=True, help="the release folder (manifest.json lists every file in it)")
    pu.add_argument("--splits", nargs="+", default=["test", "val"], metavar="SPLIT", help="default: test val")
    pu.set_defaults(func=_cmd_publish)


def _add_fetch(sub) -> None:
    """The ``voxbench fetch`` subcommand."""
    fe = sub.add_parser(
        "fetch", help="download a canonical release (URL or folder) into <data folder>/releases/, verified"
    )
    fe.add_argument("source", help="an http(s) URL of a release folder (<url>/manifest.json) or a local one")
    fe.add_argument(
        "--data-dir",
        default=None,
        help="the data folder; the files go to <DIR>/releases/, beside the datasets generated here (default: $VOXBENCH_DATA_DIR)",
    )
    fe.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    fe.set_defaults(func=_cmd_fetch)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``voxbench`` command."""
    p = argparse.ArgumentParser(prog="voxbench", description=DESCRIPTION)
    sub = p.add_subparsers(dest="command", required=True)
    for add in (
        _add_generate,
        _add_info,
        _add_ls,
        _add_render_scan,
        _add_train,
        _add_evaluate,
        _add_check,
        _add_leaderboard,
        _add_sweep,
        _add_export_kitti,
        _add_publish,
        _add_fetch,
    ):
        add(sub)
    return p
