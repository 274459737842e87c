"""``voxbench generate``: build a dataset from a recipe, in shards, over worker processes.

Shards are contiguous blocks of units. Each shard is built independently (from the
recipe's seed and its own index) and written as it finishes; the writer orders them by
index, so the dataset and its content hash do not depend on the number of workers. An
interrupted run resumes from its last finished shard.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

import voxbench
from voxbench.recipes import Recipe, load_recipe
from voxbench.tasks import FRAME_FAMILIES, Unit, build_unit, concatenate_units, object_classes


@dataclass
class GenerateSummary:
    """What a generation run produced."""

    path: Path
    dataset_id: str
    content_hash: str
    tasks: dict = field(default_factory=dict)  # split -> tasks
    biased: dict = field(default_factory=dict)  # split -> share of biased tasks
    dropped: dict = field(default_factory=dict)  # reason -> count
    shards_built: int = 0
    shards_resumed: int = 0
    seconds: float = 0.0

    def format(self) -> str:
        """A short human-readable report."""
        lines = [f"{self.dataset_id} -> {self.path}"]
        for split, n in self.tasks.items():
            lines.append(f"  {split:<6} {n:>8} tasks, {100 * self.biased.get(split, 0.0):5.1f}% biased")
        if self.dropped:
            lines.append("  dropped: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in sorted(self.dropped.items())))
        lines.append(f"  shards: {self.shards_built} built, {self.shards_resumed} resumed; {self.seconds:.1f} s")
        lines.append(f"  content hash: {self.content_hash}")
        return "\n".join(lines)


def shard_plan(recipe: Recipe) -> list[tuple[str, int, range]]:
    """Every shard of the dataset: (split, shard index, unit indices)."""
    plan = []
    size = recipe.splits.shard_size
    for split, n_units in recipe.split_sizes.items():
        for shard, start in enumerate(range(0, n_units, size)):
            plan.append((split, shard, range(start, min(start + size, n_units))))
    return plan


def build_shard(recipe: Recipe, split: str, units: range) -> Unit:
    """Build and concatenate the units of one shard."""
    built = [build_unit(recipe, split, i) for i in units]
    return concatenate_units(built, recipe.dataset.points_per_voxel, recipe.dataset.family in FRAME_FAMILIES)


def _worker_build(recipe_text: str, recipe_path: str, split: str, shard: int, units: range):
    # Workers use one thread each for ray casting: the processes already fill the cores.
    os.environ.setdefault("VOXBENCH_RAY_THREADS", "1")
    from voxbench.recipes import parse_recipe

    recipe = parse_recipe(recipe_text, path=recipe_path)
    return split, shard, build_shard(recipe, split, units)


def dataset_metadata(recipe: Recipe) -> dict:
    """The metadata record written beside the arrays (Minari-style)."""
    meta = {
        "dataset_id": recipe.dataset_id,
        "family": recipe.dataset.family,
        "recipe": recipe.text,
        "recipe_resolved": recipe.as_dict(used_only=True),
        "voxbench_version": voxbench.__version__,
        "seed": recipe.dataset.seed,
        "points_per_voxel": recipe.dataset.points_per_voxel,
        "bias_threshold_m": recipe.dataset.bias_threshold_m,
        "grid": recipe.as_dict()["grid"] if recipe.dataset.family == "scene" else {"kind": "object-box"},
        "sensor": {"preset": recipe.sensor.preset, "overrides": recipe.sensor.overrides}
        if recipe.dataset.family != "modelnet-uniform" else None,
        "class_names": list(object_classes(recipe)) if recipe.dataset.family != "scene" else None,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "description": recipe.dataset.description,
    }
    if recipe.dataset.family == "scene":
        from voxbench.scenes.base import SEMANTIC_CLASSES

        meta["class_names"] = list(SEMANTIC_CLASSES)
    if recipe.dataset.family == "kitti":
        meta.update(kitti_metadata(recipe))
    return meta


def kitti_metadata(recipe: Recipe) -> dict:
    """The metadata fields of a kitti-family dataset: its grid, the label space's class names, no simulated sensor,
    the causes it cannot compute, and the source folder's own record (an export's voxbench.json) when it has one."""
    import json

    from voxbench.kitti import VOXBENCH_JSON, label_space
    from voxbench.tasks import kitti_root

    root = kitti_root(recipe)
    record = json.loads((root / VOXBENCH_JSON).read_text()) if (root / VOXBENCH_JSON).is_file() else None
    return {"grid": recipe.as_dict()["grid"], "sensor": None, "class_names": list(label_space(root).names),
            "unavailable_causes": ["overlap", "sweep_smear_m"],
            "kitti_source": {"voxbench_export": None if record is None else
                             {k: record.get(k) for k in ("dataset_id", "content_hash", "split", "compensation", "sensor")}},
            "provenance": {"kitti_folder": str(root)}}  # the folder's path is not part of the content hash


def default_output(recipe: Recipe) -> Path:
    """Where a dataset goes when no output is given: ``$VOXBENCH_DATA_DIR/<id>.h5``."""
    from voxbench.data import dataset_path

    return dataset_path(recipe.dataset_id)


def generate(recipe: Recipe | str | Path, output: str | Path | None = None, *, workers: int = 1,
             resume: bool = True, overwrite: bool = False, progress: bool = True) -> GenerateSummary:
    """Generate the dataset of ``recipe`` into ``output`` (default: the dataset directory).

    workers: processes building shards (1: in this process). The result is identical for
    any number of workers. resume: continue an interrupted run from its finished shards.
    """
    from voxbench.data import DatasetWriter

    if not isinstance(recipe, Recipe):
        recipe = load_recipe(recipe)
    output = Path(output) if output is not None else default_output(recipe)
    if output.exists() and not overwrite:
        raise FileExistsError(f"{output} exists; pass overwrite=True (--overwrite) to replace it")
    output.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    writer = DatasetWriter(output, dataset_metadata(recipe), resume=resume, overwrite=overwrite)
    plan = shard_plan(recipe)
    todo = [(s, i, u) for s, i, u in plan if i not in writer.done_shards(s)]
    summary = GenerateSummary(output, recipe.dataset_id, "", shards_resumed=len(plan) - len(todo))
    bar = tqdm(total=sum(len(u) for _, _, u in todo), unit="unit", desc=recipe.dataset.name, disable=not progress)

    def record(split: str, shard: int, unit: Unit) -> None:
        writer.write_shard(split, shard, unit.tasks, unit.frames, dropped=unit.dropped)
        summary.shards_built += 1

    try:
        if workers <= 1:
            for split, shard, units in todo:
                record(split, shard, build_shard(recipe, split, units))
                bar.update(len(units))
        else:
            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                pending = {pool.submit(_worker_build, recipe.text, recipe.path, s, i, u): len(u) for s, i, u in todo}
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        record(*fut.result())
                        bar.update(pending.pop(fut))
    finally:
        bar.close()
    summary.content_hash = writer.finalize(require_tasks=True)  # an empty split fails, naming why it was dropped
    summary.seconds = time.perf_counter() - start
    from voxbench.data import open_dataset

    with open_dataset(output) as ds:
        summary.dropped = dict(ds.metadata.get("dropped", {}))
        for split in ds.splits:
            labels = ds[split].arrays(["bias_label"])["bias_label"]
            summary.tasks[split] = int(len(labels))
            summary.biased[split] = float(np.mean(labels)) if len(labels) else 0.0
    return summary
