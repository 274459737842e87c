"""What each ``voxbench`` subcommand does: one ``_cmd_<command>(args)`` each, returning the exit status, and the
helpers they share (the resume command line, a scene's motion compensation, the leaderboard's options).
"""

from __future__ import annotations

import argparse
import os
import json
import sys
from pathlib import Path


def _cmd_generate(args: argparse.Namespace) -> int:
    from voxbench.generate import GenerationInterrupted, MissingExtra, WorkerDied, generate

    from voxbench.checkout import recipe_path

    try:
        summary = generate(
            recipe_path(args.recipe),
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

    if args.scan_frames is not None and not args.scan_table:
        raise ValueError("--scan-frames: give --scan-table too (it caps Table II's scan pairs)")
    _call_timeout(args)
    try:
        record = evaluate_submission(
            args.estimator,
            args.data,
            split=args.split,
            out=args.out,
            allow_untrained=args.allow_untrained,
            overwrite=args.overwrite,
            scan_table=args.scan_table,
            scan_frames=args.scan_frames,
            workers=args.workers,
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


def _cmd_check(args: argparse.Namespace) -> int:
    import numpy as np

    from voxbench.data import open_dataset
    from voxbench.estimators import check_estimator, estimator_context, load

    if args.data is None:
        est = load(args.spec)
        lines = check_estimator(est)
        where = "synthetic tasks"
    else:
        with open_dataset(args.data) as ds:
            if args.split not in ds.splits:
                raise ValueError(f"--split {args.split!r}: {args.data} has the splits {', '.join(ds.splits)}")
            est = load(args.spec, dataset=ds, allow_untrained=True)
            split = ds[args.split]
            rows = np.arange(min(args.tasks, len(split)))
            if estimator_context(est) == "scan":  # it predicts whole frames: the first two
                frame = split.arrays(["frame"])["frame"]
                rows = np.flatnonzero(np.isin(frame, np.unique(frame)[:2]))
            tasks = split.arrays(index=rows)
            lines = check_estimator(est, tasks=tasks)
            where = f"the first {len(rows)} tasks of {ds.metadata['dataset_id']} {args.split}"
    for line in lines:
        print(f"  ok  {line}")
    print(f"voxbench check: {est.name} keeps the estimator contract ({len(lines)} checks, on {where})")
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
        "ablations": args.ablations,
        "executor": args.executor,
        "scheduler": args.scheduler,
    }


def _call_timeout(args: argparse.Namespace) -> None:
    """``--call-timeout``: the limit every worker pool of this run reads (:func:`voxbench.pool.run_calls`)."""
    if args.call_timeout is not None:
        os.environ["VOXBENCH_CALL_TIMEOUT_S"] = repr(args.call_timeout)


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from voxbench.leaderboard import run_leaderboard

    _call_timeout(args)
    path = run_leaderboard(**leaderboard_options(args))
    print(f"wrote {path}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from voxbench.data.locks import folder_lock
    from voxbench.leaderboard import default_out

    out = Path(args.out) if args.out else default_out(args.quick) / "sweeps"
    with folder_lock(out, "the sweep folder"):  # a second sweep into it stops at once, naming this one
        return _sweep_locked(args, out)


def _sweep_locked(args: argparse.Namespace, out: Path) -> int:
    """``voxbench sweep`` holding its folder's lock: its files staged and renamed into ``out`` once all are written
    (a kill leaves each whole, the old or the new)."""
    from voxbench.data.locks import staged_folder
    from voxbench.leaderboard import default_generators, default_out, ensure_dataset
    from voxbench.leaderboard.sweeps import sweep_dnn
    from voxbench.scan.sweeps import DEFAULT_METHODS, SWEEPS, run_sweep, write_sweep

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
    with staged_folder(out) as tmp:
        written = write_sweep(df, tmp, spec, quick=args.quick)
    for path in written.values():
        print(f"wrote {out / path.relative_to(tmp)}")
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
