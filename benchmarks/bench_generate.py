"""Dataset generation throughput: modelnet40-lidar tasks/s and forest scan pairs/s, 1 and 2 workers.

Also the share of the time spent in ray casting (Embree), measured with cProfile in a
single-process run: ray casting should dominate; where voxel or task code costs more
than the rays, that code is the thing to make faster.

    python benchmarks/bench_generate.py [--lidar-tasks 200] [--forest-pairs 8]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import tempfile
import time
from pathlib import Path

from voxbench.generate import build_shard, generate
from voxbench.recipes import parse_recipe

ROOT = Path(__file__).resolve().parents[1]


def _recipe(name: str, train: int, shard: int, frames_per_sequence: int | None = None):
    text = (ROOT / "generators" / f"{name}.toml").read_text()
    lines = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        if key == "train":
            line = f"train = {train}"
        elif key in ("val", "test"):
            line = f"{key} = 0"
        elif key == "shard_size":
            line = f"shard_size = {shard}"
        elif key == "frames_per_sequence" and frames_per_sequence:
            line = f"frames_per_sequence = {frames_per_sequence}"
        lines.append(line)
    return parse_recipe("\n".join(lines) + "\n", path=f"{name} (benchmark)")


def _cold() -> None:
    """Forget the scenes and scans this process has cached, so a run builds its own."""
    from voxbench import tasks

    tasks._SCENE_CACHE.clear()
    tasks._SCAN_CACHE.clear()


def raycast_share(recipe) -> tuple[float, float]:
    """(seconds per unit, share of them in ray casting) in steady state: one thread (cProfile
    sees only the calling thread), after a first unit that builds the scene."""
    os.environ["VOXBENCH_RAY_THREADS"] = "1"
    _cold()
    build_shard(recipe, "train", range(1))
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    build_shard(recipe, "train", range(1, recipe.splits.train))
    prof.disable()
    total = time.perf_counter() - t
    del os.environ["VOXBENCH_RAY_THREADS"]
    stats = pstats.Stats(prof)
    # the tracing entry points of the ray caster (Embree and the ray set-up around it)
    cast = sum(v[3] for k, v in stats.stats.items()
               if k[0].endswith(os.path.join("sim", "raycast.py")) and k[2] in ("cast", "trace_columns"))
    return total / (recipe.splits.train - 1), cast / total


def throughput(recipe, workers: int) -> float:
    """Units per second of a full `generate` run from cold (scene builds and writing included)."""
    _cold()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate(recipe, Path(tmp) / "bench.h5", workers=workers, progress=False)
        return recipe.splits.train / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lidar-tasks", type=int, default=200)
    p.add_argument("--forest-pairs", type=int, default=8)
    args = p.parse_args()
    lidar = _recipe("modelnet40-lidar", args.lidar_tasks, max(1, args.lidar_tasks // 4))
    # one sequence split into 2 shards, so that 2 workers share it
    forest = _recipe("forest", args.forest_pairs, max(1, args.forest_pairs // 2), frames_per_sequence=args.forest_pairs)
    rows = []
    for name, recipe, unit in (("modelnet40-lidar", lidar, "tasks"), ("forest", forest, "scan pairs")):
        seconds, share = raycast_share(recipe)
        one = throughput(recipe, 1)
        two = throughput(recipe, 2)
        rows.append((name, unit, 1 / seconds, one, two, two / one, share))
    print(f"{'dataset':<18} {'unit':<11} {'warm 1 thread/s':>16} {'1 worker/s':>11} {'2 workers/s':>12} {'speed-up':>9} "
          f"{'ray casting (warm)':>19}")
    for name, unit, warm, one, two, ratio, share in rows:
        print(f"{name:<18} {unit:<11} {warm:>16.2f} {one:>11.2f} {two:>12.2f} {ratio:>8.2f}x {100 * share:>18.0f}%")


if __name__ == "__main__":
    main()
