"""The ``voxbench`` command: generate datasets, inspect them, render scans, train, evaluate, rank."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def _cmd_generate(args: argparse.Namespace) -> int:
    from voxbench.generate import GenerationInterrupted, MissingExtra, WorkerDied, generate

    try:
        summary = generate(
            args.recipe,
            args.output,
            workers=args.workers,
            executor=args.executor,
            scheduler=args.scheduler,
            resume=not args.no_resume,
            overwrite=args.overwrite,
            progress=not args.quiet,
            compression=args.compression,
        )
    except GenerationInterrupted as exc:
        resume = f"; to resume, run: {resume_command(args, exc.output)}" if exc.staging.exists() else ""
        print(f"voxbench generate: {exc}{resume}", file=sys.stderr)
        return 128 + exc.signal_number
    except (MissingExtra, WorkerDied) as exc:
        print(f"voxbench generate: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before the first shard was under way (loading, starting a cluster)
        print("voxbench generate: interrupted before any shard was built", file=sys.stderr)
        return 130
    print(summary.format())
    return 0


def resume_command(args: argparse.Namespace, output: Path) -> str:
    """The ``voxbench generate`` command line that resumes an interrupted run of ``args`` into ``output``
    (the same recipe, output, executor and workers; never ``--no-resume``)."""
    import shlex

    cmd = ["voxbench", "generate", args.recipe, "-o", str(output), "--workers", str(args.workers)]
    if args.executor != "processes":
        cmd += ["--executor", args.executor]
    if args.scheduler:
        cmd += ["--scheduler", args.scheduler]
    if args.compression != "gzip":
        cmd += ["--compression", args.compression]
    if args.quiet:
        cmd.append("-q")
    return shlex.join(cmd)


def _cmd_info(args: argparse.Namespace) -> int:
    from voxbench.data import open_dataset

    with open_dataset(args.dataset, verify=args.verify) as ds:
        meta = dict(ds.metadata)
        print(f"{meta['dataset_id']}  ({ds.path})")
        print(
            f"  family {meta.get('family')}, voxbench {meta.get('voxbench_version')}, seed {meta.get('seed')}, "
            f"{meta.get('points_per_voxel')} points per voxel, bias threshold {meta.get('bias_threshold_m')} m"
        )
        if meta.get("sensor"):
            print(f"  sensor {meta['sensor']}")
        if meta.get("family") == "scene":
            print(f"  motion compensation {scene_compensation(meta)}")
        names = meta.get("class_names") or []
        for split in ds.splits:
            df = ds[split].to_dataframe()
            share = df["bias_label"].mean() if len(df) else 0.0
            print(f"  {split:<6} {len(df):>8} tasks, {100 * share:5.1f}% biased")
            if len(df) and "class_id" in df:
                top = df["class_id"].value_counts().head(8)
                parts = [f"{names[i] if i < len(names) else i}: {c}" for i, c in top.items()]
                print("         classes " + ", ".join(parts))
        if meta.get("dropped"):
            print(f"  dropped {meta['dropped']}")
        status = "verified" if args.verify else "not checked (use --verify)"
        print(f"  content hash {ds.content_hash} [{status}]")
        _print_identity(ds)
    return 0


def _print_identity(ds) -> None:
    """``voxbench info``'s lines on the dataset's identity (definition digest) and its fingerprint."""
    from voxbench.data.fingerprint import dataset_fingerprint, format_fingerprint

    meta = ds.metadata
    if meta.get("definition_digest"):
        print(f"  definition digest {meta['definition_digest']} (generator version {meta.get('generator_version')})")
    else:
        print("  definition digest not recorded (an older dataset: checkpoints match its content hash only)")
    stored = isinstance(meta.get("fingerprint"), dict)
    print("  fingerprint" + ("" if stored else " (not stored: computed from the arrays)"))
    print(format_fingerprint(dataset_fingerprint(ds), indent="    "))


def scene_compensation(metadata: dict) -> str:
    """A scene dataset's motion compensation (``[scene] compensation``: none, ego, constant-velocity) from its metadata.

    Read from ``recipe_resolved`` (the recipe's resolved fields, defaults included), else from the
    ``[scene]`` table of the ``recipe`` TOML text. A dataset that records neither was made before the
    option existed, when scene tasks used the raw sweep: ``"none (not recorded: made before [scene]
    compensation existed)"``.
    """
    import tomllib

    mode = ((metadata.get("recipe_resolved") or {}).get("scene") or {}).get("compensation")
    if mode is None:
        try:
            mode = (tomllib.loads(metadata.get("recipe") or "").get("scene") or {}).get("compensation")
        except tomllib.TOMLDecodeError:
            mode = None
    return str(mode) if mode is not None else "none (not recorded: made before [scene] compensation existed)"


def _cmd_ls(args: argparse.Namespace) -> int:
    from voxbench.data import dataset_dir, list_datasets

    rows = list_datasets()
    if not rows:
        print(f"no datasets in {dataset_dir()}")
    for row in rows:
        print(json.dumps(row) if args.json else "  ".join(str(v) for v in row.values()))
    return 0


def _scene_family(text: str) -> str:
    """A ``--scene`` value: a family of the scene registry (:data:`voxbench.scenes.SCENE_GENERATORS`)."""
    from voxbench.scenes import SCENE_GENERATORS

    if text not in SCENE_GENERATORS:
        raise argparse.ArgumentTypeError(f"unknown scene family {text!r}; known: {', '.join(SCENE_GENERATORS)}")
    return text


def _cmd_render_scan(args: argparse.Namespace) -> int:
    import numpy as np

    from voxbench.scenes import SCENE_GENERATORS, make_scene
    from voxbench.scenes.trajectories import drive_scene
    from voxbench.sim.lidar import simulate_scan
    from voxbench.sim.sensors import LidarModel
    from voxbench.plots.scenes import render_scan

    sensor = LidarModel.preset(args.sensor)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    for name in args.scene or list(SCENE_GENERATORS):
        scene = make_scene(name, args.seed)
        trajectory = drive_scene(
            scene,
            3.0,
            speed_profile_mps=args.speed,
            mount_height_m=sensor.mount_height_m,
            rng=np.random.default_rng(args.seed),
        )
        scan = simulate_scan(scene, sensor, trajectory, 1.0, np.random.default_rng(args.seed))
        path = out / f"scan-{name}.png"
        render_scan(
            scan,
            path,
            title=f"{name} (seed {args.seed}), {args.sensor}, {args.speed} m/s: "
            f"{len(scan.points)} returns, {len(scene.mesh.faces)} triangles",
        )
        print(f"wrote {path}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from voxbench.training import train

    options = {k: v for k, v in (("max_seconds", args.max_seconds), ("patience", args.patience)) if v is not None}
    config = {k: v for k, v in (("variant", args.variant), ("iterations", args.iterations)) if v is not None}
    card = train(
        args.baseline,
        args.data,
        seed=args.seed,
        epochs=args.epochs,
        out=args.out,
        config=config or None,
        max_train_tasks=args.max_train_tasks,
        **options,
    )
    print(json.dumps(card, indent=2, default=str))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from voxbench.estimators import CheckpointNotFound, UntrainedEstimator
    from voxbench.leaderboard import evaluate_submission

    try:
        record = evaluate_submission(
            args.estimator, args.data, split=args.split, out=args.out, allow_untrained=args.allow_untrained
        )
    except (CheckpointNotFound, UntrainedEstimator) as exc:
        raise type(exc)(f"{exc} (or --allow-untrained to score untrained weights)") from None
    if record.get("untrained"):
        print(
            f"voxbench evaluate: warning: {record['name']} scored with untrained (randomly initialised) weights "
            "(--allow-untrained)",
            file=sys.stderr,
        )
    print(json.dumps(record["metrics"], indent=2, default=str))
    return 0


def leaderboard_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of :func:`voxbench.leaderboard.run_leaderboard` for ``voxbench leaderboard`` ``args``."""
    from voxbench.leaderboard import default_out

    return {
        "quick": args.quick,
        "out": args.out or default_out(args.quick),
        "workers": args.workers,
        "train_missing": True if args.train_missing else None,
        "allow_untrained": args.allow_untrained,
        "scan_frames": args.scan_frames,
        "kitti": args.kitti,
        "kitti_sequences": tuple(args.kitti_sequences) if args.kitti_sequences else None,
    }


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from voxbench.leaderboard import run_leaderboard

    path = run_leaderboard(**leaderboard_options(args))
    print(f"wrote {path}")
    return 0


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


def _cmd_sweep(args: argparse.Namespace) -> int:
    from voxbench.leaderboard import default_generators, default_out, ensure_dataset
    from voxbench.scan.sweeps import DEFAULT_METHODS, SWEEPS, run_sweep, write_sweep
    from voxbench.leaderboard.sweeps import sweep_dnn

    spec = SWEEPS[args.sweep]
    generators = default_generators()
    paths = spec.recipe_paths(generators, quick=args.quick)
    datasets = [ensure_dataset(p, workers=args.workers, progress=not args.quiet) for p in paths]
    base = generators / f"{spec.base}{'-mini' if args.quick else ''}.toml"
    checkpoints = Path(args.checkpoints) if args.checkpoints else default_out(args.quick) / "checkpoints"
    dnn, note = sweep_dnn(base, checkpoints=checkpoints, generate=args.quick, progress=not args.quiet)
    print(f"voxbench sweep {spec.name}: {note}")
    methods = DEFAULT_METHODS if dnn is not None else tuple(m for m in DEFAULT_METHODS if m != "2sigma+dnn")
    df = run_sweep(
        paths,
        estimator=dnn,
        methods=methods,
        datasets=datasets,
        max_frames=args.max_frames,
        progress=not args.quiet,
        workers=args.workers,
    )
    df.attrs["notes"] = [note, *df.attrs.get("notes", [])]
    out = Path(args.out) if args.out else default_out(args.quick) / "sweeps"
    for kind, path in write_sweep(df, out, spec, quick=args.quick).items():
        print(f"wrote {path}")
    return 0


def _cmd_export_kitti(args: argparse.Namespace) -> int:
    from voxbench.kitti import export_kitti

    summary = export_kitti(
        args.source,
        args.out,
        split=args.split,
        compensation=args.compensation,
        overwrite=args.overwrite,
        max_frames=args.max_frames,
        progress=not args.quiet,
    )
    print(summary.format())
    return 0


def _cmd_publish(args: argparse.Namespace) -> int:
    from voxbench.data.release import MANIFEST_NAME, publish

    entry = publish(args.dataset, args.out, splits=args.splits)
    splits = ", ".join(f"{s} {n}" for s, n in entry["splits"].items())
    print(f"wrote {Path(args.out) / entry['name']} ({entry['size']} bytes; {splits} tasks)")
    print(f"  content hash {entry['content_hash']}, sha256 {entry['sha256']}")
    print(f"  listed in {Path(args.out) / MANIFEST_NAME}")
    return 0


def _cmd_fetch(args: argparse.Namespace) -> int:
    from voxbench.data.release import fetch

    for row in fetch(args.source, args.data_dir, progress=not args.quiet):
        what = "fetched and verified" if row["action"] == "fetched" else "already present, identical"
        print(f"{row['dataset_id']}: {what}: {row['path']}")
    return 0


def _add_generate(sub) -> None:
    """The ``voxbench generate`` subcommand."""
    g = sub.add_parser("generate", help="generate a dataset from a recipe (generators/*.toml)")
    g.add_argument("recipe", help="recipe file, e.g. generators/forest-mini.toml")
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
    t.add_argument("--epochs", type=int, default=None)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument(
        "--max-seconds", type=float, default=None, help="stop training after this wall time (the best epoch is kept)"
    )
    t.add_argument(
        "--patience", type=int, default=None, help="early stopping: epochs without a better validation error"
    )
    t.add_argument("--max-train-tasks", type=int, default=None, help="fit on the first N tasks of the train split only")
    t.add_argument("--out", default=None, help="where to write the checkpoint and card (default: the baseline folder)")
    t.add_argument(
        "--variant",
        default=None,
        help="the network variant, a [variants.<name>] table of the baseline's config.toml (pointnet: small, "
        "the default, or paper); the checkpoint is written as weights-<variant>.pt and card-<variant>.json",
    )
    t.add_argument(
        "--iterations",
        type=int,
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
        help="submission folder (default: leaderboard/submissions/<name>-<dataset name>, read by voxbench "
        "leaderboard; for a -mini dataset leaderboard/quick/submissions/..., read by voxbench leaderboard --quick)",
    )
    e.add_argument(
        "--allow-untrained",
        action="store_true",
        help="score an estimator that has no checkpoint for this dataset with untrained weights "
        "(refused otherwise, naming the voxbench train command)",
    )
    e.set_defaults(func=_cmd_evaluate)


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
        type=_positive_int,
        default=None,
        metavar="N",
        help="Table II: at most the first N test scan pairs of each scene recipe (default: all; leaderboard.QUICK_SCAN_FRAMES with --quick)",
    )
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
    sw.add_argument("--max-frames", type=int, default=None, help="at most this many frames per recipe")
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
    p = argparse.ArgumentParser(prog="voxbench", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    for add in (
        _add_generate,
        _add_info,
        _add_ls,
        _add_render_scan,
        _add_train,
        _add_evaluate,
        _add_leaderboard,
        _add_sweep,
        _add_export_kitti,
        _add_publish,
        _add_fetch,
    ):
        add(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``voxbench`` console script."""
    import os

    from voxbench.data.errors import DatasetError
    from voxbench.estimators import CheckFailed, EstimatorLoadError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (
        FileNotFoundError,
        FileExistsError,
        ValueError,
        KeyError,
        DatasetError,
        EstimatorLoadError,
        CheckFailed,
    ) as exc:
        if os.environ.get("VOXBENCH_DEBUG"):
            raise
        print(f"voxbench {args.command}: error: {exc} (VOXBENCH_DEBUG=1 for the traceback)", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the one top-level handler: bad input never prints a traceback
        if os.environ.get("VOXBENCH_DEBUG"):
            raise
        print(
            f"voxbench {args.command}: error: {unexpected_error_line(exc)} (VOXBENCH_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 2


def unexpected_error_line(exc: BaseException) -> str:
    """One line for an error no subcommand turned into a message: its type, its text and where it was raised.

    ``OSError`` keeps its file name and errno text (``disk full``, ``permission denied``);
    others read ``<Type>: <message> (in <module>.<function>)``: the innermost frame of voxbench
    or of a plug-in (not of numpy or the standard library), else the innermost frame.
    """
    import traceback

    where = ""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [
        f
        for f in frames
        if "site-packages" not in f.filename
        and not f.filename.startswith((sys.prefix, sys.base_prefix))
        and not (f.filename == __file__ and f.name == "main")
    ]
    frame = (ours or frames or [None])[-1]
    if frame is not None:
        where = f" (in {Path(frame.filename).with_suffix('').name}.{frame.name})"
    text = str(exc) or repr(exc)
    if isinstance(exc, OSError) and exc.filename is not None and str(exc.filename) not in text:
        text = f"{exc.filename}: {text}"
    return f"{type(exc).__name__}: {text}{where}"


if __name__ == "__main__":
    sys.exit(main())
