"""A scene recipe's (or dataset's) split exported in the KITTI odometry layout (``voxbench export-kitti``).

:func:`export_kitti` regenerates the split's scans with :mod:`voxbench.tasks` and writes them in the layout of
:mod:`voxbench.data.kitti` (the file format: readers, writers, label spaces), with per-point firing times,
labels and a ``voxbench.json``; the ``kitti`` recipe family (:func:`voxbench.tasks.kitti_pair`) cuts tasks from
any folder in the layout. The format's names are re-exported here (``from voxbench.kitti import read_scan``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from voxbench.data.kitti import *  # noqa: F401,F403 - the format's public names, re-exported
from voxbench.data.kitti import VOXBENCH_JSON, calib_text, pose_text, sequence_id, write_scan

IMPORT_RECIPE = "voxbench-import.toml"
#: What an export writes at the top of its folder; ``--overwrite`` replaces a folder holding nothing else.
EXPORT_ENTRIES = frozenset({"sequences", "poses", VOXBENCH_JSON, IMPORT_RECIPE})
EXPORT_FORMAT = "KITTI odometry (voxbench export)"
# Every file an export writes below its top level (the scans, their times and labels, calib, poses).
_EXPORT_FILE = re.compile(
    r"sequences/\d{2}/(velodyne/\d{6}\.bin|timestamps/\d{6}\.npy|labels/\d{6}\.label|calib\.txt|times\.txt)"
    r"|poses/\d{2}\.txt"
)


@dataclass
class ExportSummary:
    """What :func:`export_kitti` wrote: the folder, per sequence id its scans, the voxbench.json record."""

    path: Path
    sequences: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)

    def format(self) -> str:
        """A short human-readable report (what ``voxbench export-kitti`` prints)."""
        lines = [
            f"{self.record.get('dataset_id')} split {self.record.get('split')} "
            f"({self.record.get('compensation')}) -> {self.path}"
        ]
        for seq, info in self.sequences.items():
            lines.append(f"  sequence {seq}: {info['scans']} scans, {info['pairs']} pairs")
        checked = self.record.get("regeneration_checked")
        lines.append(
            f"  content hash {self.record.get('content_hash')} "
            f"[{'regenerated scans checked against it' if checked else 'not checked: no stored dataset'}]"
        )
        return "\n".join(lines)


def _resolve_source(source, split: str):
    """(recipe, stored split or None, content hash or None, dataset path or None) of a recipe or dataset."""
    from voxbench.recipes import Recipe, load_recipe, parse_recipe

    if isinstance(source, Recipe) or str(source).endswith(".toml"):
        from voxbench.generate import default_output

        recipe = source if isinstance(source, Recipe) else load_recipe(source)
        dataset = default_output(recipe)
        if not dataset.exists():
            return recipe, None, None, None
    else:
        from voxbench.data import open_dataset, resolve

        dataset = resolve(source)
        with open_dataset(dataset) as ds:
            meta = ds.metadata
        recipe = parse_recipe(meta["recipe"], path=f"{dataset} (its recipe)")
    from voxbench.data import open_dataset
    from voxbench.regeneration import StoredSplit

    with open_dataset(dataset) as ds:
        content_hash = ds.content_hash
    return recipe, StoredSplit.load(dataset, split), content_hash, dataset


def import_recipe_text(recipe, pairs: dict, name: str) -> str:
    """A ``kitti``-family recipe that cuts an exported folder (``path = "."``) as ``recipe`` cuts its scans.

    The same seed (hence the same perturbations), grid, points per voxel, bias threshold, stride and
    pairs per sequence; pairs: sequence id -> pairs exported.
    """
    import tomllib

    raw = tomllib.loads(recipe.text)
    d, sc = recipe.dataset, recipe.scene
    seqs = list(pairs)
    lines = [
        f"# Tasks cut from this KITTI-layout export of {recipe.dataset_id} by the kitti family",
        "[dataset]",
        f'name = "{name}"',
        f"version = {d.version}",
        'family = "kitti"',
        f"seed = {d.seed}",
        f"points_per_voxel = {d.points_per_voxel}",
        f"bias_threshold_m = {d.bias_threshold_m!r}",
        "",
        "[splits]",
        f"test = {sum(pairs.values())}",
        "",
        "[source]",
        'path = "."',
        "sequences = [" + ", ".join(f'"{s}"' for s in seqs) + "]",
        f"frames_per_sequence = {sc.frames_per_sequence}",
        f"frame_stride = {sc.frame_stride}",
        "",
    ]
    for section in ("perturbation", "grid"):
        lines.append(f"[{section}]")
        for key, value in raw.get(section, {}).items():
            lines.append(f"{key} = {json.dumps(value)}")
        lines.append("")
    return "\n".join(lines)


def export_kitti(
    source,
    out,
    *,
    split: str = "test",
    compensation: str | None = None,
    overwrite: bool = False,
    max_frames: int | None = None,
    progress: bool = False,
) -> ExportSummary:
    """Write a scene recipe's (or dataset's) split in the KITTI odometry layout at ``out``.

    source: a scene-family recipe (path or :class:`~voxbench.recipes.Recipe`) or a dataset (path or id,
    its recipe read from its metadata). The scans are regenerated (:func:`voxbench.tasks.sequence_scan`,
    deterministic from the recipe); when the dataset exists (a recipe's default output, or the one
    named) every pair is first checked against it (:func:`voxbench.regeneration.check_pair`) and its
    content hash recorded. Each voxbench sequence ``s`` of the split becomes ``sequences/{s:02d}``:
    scans 0 .. (last pair + stride), so the pair of unit ``s * frames_per_sequence + k`` is scans
    ``k`` and ``k + frame_stride``.

    compensation: ``none`` (the raw sweep), ``ego`` (deskewed by the true motion) or
    ``constant-velocity``; default the recipe's ``[scene] compensation``. Per scan ``k``: the points
    in the sensor frame at the sweep start (its reference time ``t0``, in ``times.txt``), float32, with
    intensity = cos(incidence angle) as a stand-in (the simulator has no reflectivity); its firing
    times ``timestamps/%06d.npy`` (float64 s since ``t0``, row for row); ``labels/%06d.label``
    (voxbench classes in the low 16 bits, moving actor + 1 in the high, 0 static); its pose
    ``T_world_sensor`` at ``t0`` in ``poses/NN.txt`` (world = scan 0's sensor frame, KITTI's
    convention; identity ``Tr``). ``voxbench.json`` records the recipe, dataset id, content hash,
    sensor and mode; ``voxbench-import.toml`` is the kitti-family recipe that cuts the same tasks.
    max_frames: only the split's first ``max_frames`` pairs (units), hence only the sequences they
    are in (``voxbench-import.toml`` cuts just those).
    The same call gives byte-identical files. Written into a temporary folder beside ``out`` and
    renamed: nothing half-written is ever under ``out``. Raises FileExistsError when ``out`` exists
    (unless ``overwrite``; even then, before any work, unless it is an earlier export's folder holding
    only what an export writes: nothing else is ever deleted), ValueError for a recipe of another family or an unknown split.
    """
    recipe, stored, content_hash, _ = _resolve_source(source, split)
    mode, n_units, pairs = _export_plan(recipe, split, compensation, max_frames)
    out = Path(out)
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise FileExistsError(f"{out} exists; pass overwrite=True (--overwrite) to replace it")
        _check_replaceable_export(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    os.chmod(tmp, 0o755)
    summary = ExportSummary(out)
    try:
        for s, n_pairs in pairs.items():
            summary.sequences[sequence_id(s)] = _write_sequence(tmp, recipe, split, s, n_pairs, mode, stored, progress)
        summary.record = _export_record(recipe, split, mode, n_units, content_hash, stored, summary.sequences)
        (tmp / VOXBENCH_JSON).write_text(json.dumps(summary.record, indent=2, sort_keys=True) + "\n")
        (tmp / IMPORT_RECIPE).write_text(
            import_recipe_text(recipe, {sequence_id(s): n for s, n in pairs.items()}, f"{recipe.dataset.name}-kitti")
        )
        if out.exists() or out.is_symlink():
            _check_replaceable_export(out)  # again: the folder may have changed while the scans were written
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary


def _export_plan(recipe, split: str, compensation: str | None, max_frames: int | None) -> tuple[str, int, dict]:
    """What an export writes, checked before any work: (the compensation mode, the pairs (units) exported,
    voxbench sequence -> its pairs exported); ValueError for another family, an unknown or empty split, an
    unknown mode or ``max_frames`` below 1."""
    from voxbench.recipes import COMPENSATIONS
    from voxbench.tasks import SPLIT_KEYS

    if recipe.dataset.family != "scene":
        raise ValueError(
            f"{recipe.path}: export-kitti needs a scene-family recipe, got family {recipe.dataset.family!r}"
        )
    if split not in SPLIT_KEYS or getattr(recipe.splits, split) == 0:
        raise ValueError(f"{recipe.path}: split {split!r} is empty or unknown; splits: {recipe.split_sizes}")
    sc = recipe.scene
    mode = sc.compensation if compensation is None else compensation
    if mode not in COMPENSATIONS:
        raise ValueError(f"compensation must be one of {', '.join(COMPENSATIONS)}, got {mode!r}")
    n_units = getattr(recipe.splits, split)
    if max_frames is not None:
        if max_frames < 1:
            raise ValueError(f"export_kitti: max_frames must be >= 1, got {max_frames}")
        n_units = min(n_units, int(max_frames))
    pairs: dict[int, int] = {}
    for index in range(n_units):
        pairs[index // sc.frames_per_sequence] = pairs.get(index // sc.frames_per_sequence, 0) + 1
    return mode, n_units, pairs


def _write_sequence(tmp: Path, recipe, split: str, s: int, n_pairs: int, mode: str, stored, progress: bool) -> dict:
    """Write voxbench sequence ``s`` (its first ``n_pairs`` pairs' scans) as ``sequences/{s:02d}`` and its
    poses under ``tmp``, each pair first checked against the stored split when there is one -> its summary entry."""
    from voxbench.regeneration import check_pair
    from voxbench.tasks import compensated_points, scan_pair, scene_and_trajectory, sequence_scan

    sc = recipe.scene
    interval = 1.0 / sc.scan_rate_hz
    seq = sequence_id(s)
    folder = tmp / "sequences" / seq
    for sub in ("velodyne", "timestamps", "labels"):
        (folder / sub).mkdir(parents=True)
    _, trajectory = scene_and_trajectory(recipe, split, s)
    n_scans = n_pairs + sc.frame_stride
    poses, times = np.zeros((n_scans, 4, 4)), np.zeros(n_scans)
    for k in range(n_scans):
        if stored is not None and k < n_pairs:  # the pair regenerated = the stored frame
            check_pair(
                scan_pair(recipe, split, s * sc.frames_per_sequence + k),
                stored,
                min_points=recipe.grid.min_points,
            )
        scan = sequence_scan(recipe, split, s, k)
        points = compensated_points(scan, trajectory, mode, interval)
        _write_scan_files(folder, k, scan, points)
        poses[k], times[k] = scan.pose, scan.t0
        if progress:
            print(f"sequence {seq} scan {k}: {len(points)} points", flush=True)
    (folder / "calib.txt").write_text(calib_text())
    (folder / "times.txt").write_text("".join(f"{t:.9e}\n" for t in times))
    (tmp / "poses").mkdir(exist_ok=True)
    relative = np.linalg.inv(poses[0]) @ poses
    relative[0] = np.eye(4)  # exactly, as KITTI's first pose
    (tmp / "poses" / f"{seq}.txt").write_text(pose_text(relative))
    return {
        "voxbench_sequence": s,
        "scans": n_scans,
        "pairs": n_pairs,
        "first_unit": s * sc.frames_per_sequence,
        "t0_s": float(times[0]),
    }


def _write_scan_files(folder: Path, k: int, scan, points: np.ndarray) -> None:
    """Scan ``k``'s files in a sequence folder: the points (intensity = cos(incidence)), the firing times and the labels."""
    write_scan(folder / "velodyne" / f"{k:06d}.bin", points, np.cos(scan.incidence_rad))
    np.save(folder / "timestamps" / f"{k:06d}.npy", (scan.time_s - scan.t0).astype(np.float64))
    label = scan.semantic.astype(np.uint32) | ((scan.actor.astype(np.int64) + 1).astype(np.uint32) << 16)
    label.astype("<u4").tofile(folder / "labels" / f"{k:06d}.label")


def _export_record(recipe, split: str, mode: str, n_units: int, content_hash, stored, sequences: dict) -> dict:
    """The export's ``voxbench.json`` record: what was exported from where, and what its files hold."""
    import voxbench

    sc = recipe.scene
    return {
        "format": EXPORT_FORMAT,
        "voxbench_version": voxbench.__version__,
        "dataset_id": recipe.dataset_id,
        "content_hash": content_hash,
        "regeneration_checked": stored is not None,
        "recipe": recipe.text,
        "split": split,
        "pairs": n_units,
        "compensation": mode,
        "sensor": recipe_sensor_record(recipe),
        "scan_rate_hz": sc.scan_rate_hz,
        "frames_per_sequence": sc.frames_per_sequence,
        "frame_stride": sc.frame_stride,
        "sequences": sequences,
        "frames": {
            "points": "sensor frame at the scan's reference time, the start of its sweep (times.txt, s); "
            f"motion compensation {mode!r}",
            "poses": "poses/NN.txt: T_world_sensor at each scan's reference time, row-major 3x4; world = "
            "scan 0's sensor frame; with the identity Tr of calib.txt KITTI's camera-0 poses and "
            "the velodyne poses coincide",
            "calib": "Tr = identity, P0..P3 = [I | 0] placeholders (no camera)",
            "intensity": "cos(incidence angle), a stand-in: the simulator has no reflectivity",
            "timestamps": "timestamps/%06d.npy: float64 firing time of each point, s since the sweep start",
        },
        "labels": {
            "space": "voxbench",
            "class_names": list(_semantic_classes()),
            "encoding": "uint32: voxbench semantic class (low 16 bits) | (moving actor + 1) << 16, 0 static",
        },
    }


def _semantic_classes() -> tuple:
    from voxbench.scenes.base import SEMANTIC_CLASSES

    return SEMANTIC_CLASSES


def _check_replaceable_export(out: Path) -> None:
    """Raise FileExistsError naming what is at ``out`` unless it is an earlier :func:`export_kitti` folder: a real
    folder (not a link) whose ``voxbench.json`` says it is an export and that holds nothing the export does not write."""
    if out.is_symlink() or not out.is_dir():
        what = "a symbolic link" if out.is_symlink() else "a file"
        raise FileExistsError(f"{out} is {what}, not an earlier export-kitti folder: refusing to replace it")
    try:
        record = json.loads((out / VOXBENCH_JSON).read_text())
    except (OSError, ValueError):
        record = None
    if not isinstance(record, dict) or record.get("format") != EXPORT_FORMAT:
        raise FileExistsError(
            f"{out} is not an earlier export-kitti folder (no {VOXBENCH_JSON} of an export in it): refusing to "
            "replace it; name a new folder or remove it yourself"
        )
    others = sorted(p.name for p in out.iterdir() if p.name not in EXPORT_ENTRIES)
    others += sorted(
        str(p.relative_to(out))
        for p in out.rglob("*")
        if p.parent != out
        and not (p.is_dir() and not p.is_symlink())
        and not _EXPORT_FILE.fullmatch(p.relative_to(out).as_posix())
    )
    if others:
        raise FileExistsError(
            f"{out} is an earlier export but also holds {', '.join(others[:5])}"
            + (f" and {len(others) - 5} more" if len(others) > 5 else "")
            + ": refusing to replace it and lose them"
        )


def recipe_sensor_record(recipe) -> dict:
    """The sensor of a recipe as voxbench.json records it: preset, overrides and the model's timing."""
    from voxbench.tasks import recipe_sensor

    s = recipe_sensor(recipe)
    return {
        "preset": recipe.sensor.preset,
        "overrides": dict(recipe.sensor.overrides),
        "n_lasers": int(s.n_lasers),
        "rotation_hz": float(s.rotation_hz),
        "columns_per_turn": int(s.columns_per_turn),
        "global_shutter": bool(s.global_shutter),
        "mount_height_m": float(s.mount_height_m),
    }
