"""Dataset generation throughput against its targets (the TARGETS below), each beside its baseline in the same run.

Figures:
- ``modelnet40-lidar`` object tasks/s on 2 workers from cold (a full ``generate`` run, writing and
  the content hash included), beside the ray-bound limit measured in the same run (2 / the seconds
  one thread spends in Embree per task) and the per-task path this release replaced, in the same
  process: the scans of the same tasks with every laser of the facing columns cast (the recipe with
  ``noise_draws = "per-return"``, as version 1 of the dataset) against the recipe's windowed scans
  (per-beam draws: only the beams facing the object's box are cast);
- ``forest`` scan pairs/s on 2 workers from cold over the full recipe's train split (two 194-pair
  sequences, 10-pair shards; each worker keeps its sequence), beside the same run through one pool
  fed in plan order (the executor before, where both workers build both scenes) with ``--forest-baseline``;
- the share of the steady-state time (one thread, cProfile) spent in ray casting: Embree alone
  (``RayCaster.run``) and with the ray set-up around it (``trace_columns``, ``cast``);
- the time a 100k-training-task ``modelnet40-lidar`` generation (109k tasks with val and test) takes
  at the measured 2-worker rate.

The before-and-after table (``--objects-only`` runs just this part): the same ``modelnet40-lidar`` figures for
this tree and for the tree of ``--baseline`` (a git revision, by default the release before the
object-task work), each in fresh processes of the same run, beside each other: object tasks/s on 2
workers from cold over 10,000 tasks and over 1,000, the one-thread steady-state time a task and its
Embree time, and the ray-bound limit (2 / Embree seconds a task) with the 10,000-task rate's share of it.

Each target gets a ``met`` / ``not met`` line. The machine may be shared: compare the ratios.

    python benchmarks/bench_generate.py [--lidar-tasks 10000] [--forest-pairs 388] [--forest-baseline] [--compressions lzf none]
    python benchmarks/bench_generate.py --objects-only [--baseline fa079d1] [--rounds 1]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import json
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from voxbench.generate import build_shard, generate
from voxbench.recipes import parse_recipe

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"lidar_tasks_per_s": 400.0, "forest_pairs_per_s": 12.0, "ray_share": 0.60}
# object tasks without per-task overhead
OBJECT_TARGETS = {"tasks_per_s_10k": 600.0, "ray_bound_share": 0.45, "tasks_per_s_1k": 270.0}
BASELINE = "fa079d1"  # the release before the object tasks lost their per-task overhead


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
    """Forget the scenes and scans this process has cached, so a run builds its own (in this tree's layout, or in
    that of a ``--baseline`` from before the tasks package, where the caches were module globals of tasks.py)."""
    import voxbench.tasks as tasks

    if hasattr(tasks, "_SCENE_CACHE"):
        owners = (tasks, tasks, tasks)
    else:
        from voxbench.tasks import objects, scenes

        owners = (scenes, scenes, objects)
    for owner, cache in zip(owners, ("_SCENE_CACHE", "_SCAN_CACHE", "_GROUND_CASTERS")):
        getattr(owner, cache).clear()


def raycast_share(recipe, units: range) -> tuple[float, float, float]:
    """(seconds per unit, share in Embree, share in ray casting with its set-up) in steady state: one
    thread (cProfile sees only the calling thread), after a first unit that builds the scene."""
    os.environ["VOXBENCH_RAY_THREADS"] = "1"
    _cold()
    build_shard(recipe, "train", range(units.start, units.start + 1))
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    build_shard(recipe, "train", range(units.start + 1, units.stop))
    prof.disable()
    total = time.perf_counter() - t
    del os.environ["VOXBENCH_RAY_THREADS"]
    stats = pstats.Stats(prof).stats
    raycast = os.path.join("sim", "raycast.py")
    embree = sum(v[2] for k, v in stats.items() if k[0].endswith(raycast) and k[2] == "run")
    # the tracing entry points of the ray caster (Embree and the ray set-up around it)
    cast = sum(v[3] for k, v in stats.items() if k[0].endswith(raycast) and k[2] in ("cast", "trace_columns"))
    return total / (len(units) - 1), embree / total, cast / total


def object_paths(recipe, n: int, repeats: int = 3) -> tuple[float, float]:
    """(seconds per task of the recipe's scans, of the same tasks with every laser of the facing columns cast),
    one thread, steady state, best of ``repeats`` interleaved: the scans of ``n`` tasks each.

    The baseline is the recipe with ``noise_draws = "per-return"`` (the version-1 datasets' draws), under which a
    beam's noise depends on the beams before it, so every laser of a facing column has to be cast.
    """
    from voxbench import tasks

    per_return = parse_recipe(
        recipe.text.replace('noise_draws = "per-beam"', 'noise_draws = "per-return"'), path="per-return (benchmark)"
    )
    assert tasks.recipe_sensor(per_return).noise_draws == "per-return" != tasks.recipe_sensor(recipe).noise_draws
    os.environ["VOXBENCH_RAY_THREADS"] = "1"
    best = {True: float("inf"), False: float("inf")}
    try:
        for _ in range(repeats):
            for windowed in (True, False):
                r = recipe if windowed else per_return
                t = time.perf_counter()
                for i in range(n):
                    tasks.scan_object_pair(r, "train", i, only_object=True)
                best[windowed] = min(best[windowed], (time.perf_counter() - t) / n)
    finally:
        del os.environ["VOXBENCH_RAY_THREADS"]
    return best[True], best[False]


def throughput(recipe, workers: int, compression: str = "gzip"):
    """(units per second, GenerateSummary) of a full `generate` run from cold (scene builds and writing included)."""
    _cold()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        summary = generate(recipe, Path(tmp) / "bench.h5", workers=workers, progress=False, compression=compression)
        return recipe.splits.train / (time.perf_counter() - t), summary


def throughput_plan_order(recipe, workers: int) -> float:
    """Units per second of the executor before: one pool of ``workers`` fed every shard in plan order."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from voxbench.data import DatasetWriter
    from voxbench.generate import dataset_metadata, shard_plan
    from voxbench.generate.executors import _worker_build, _worker_init

    _cold()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        writer = DatasetWriter(Path(tmp) / "bench.h5", dataset_metadata(recipe))
        with ProcessPoolExecutor(
            workers, mp_context=mp.get_context("spawn"), initializer=_worker_init, initargs=(os.getpid(),)
        ) as pool:
            futures = [pool.submit(_worker_build, recipe.text, recipe.path, s, i, u) for s, i, u in shard_plan(recipe)]
            for fut in as_completed(futures):
                split, shard, unit = fut.result()
                writer.write_shard(split, shard, unit.tasks, unit.frames, dropped=unit.dropped)
        writer.finalize()
        return recipe.splits.train / (time.perf_counter() - t)


def object_figures(large: int, small: int, steady_units: int) -> dict:
    """The ``modelnet40-lidar`` object-task figures for the ``voxbench`` this process imported."""
    sec, embree, _ = raycast_share(
        _recipe("modelnet40-lidar", 4 * steady_units, 4 * steady_units), range(4 * steady_units)
    )
    out = {"sec_per_task": sec, "embree_per_task": sec * embree}
    for key, n in (("rate_large", large), ("rate_small", small)):
        out[key] = throughput(_recipe("modelnet40-lidar", n, min(500, max(1, n // 4))), 2)[0]
    return out


def object_figures_of(tree: Path, large: int, small: int, steady_units: int) -> dict:
    """:func:`object_figures` in a fresh process that imports ``voxbench`` from ``tree`` (its compiled
    kernels cached by small runs first, so that the timed processes load them instead of compiling)."""
    code = (
        f"import json, sys; sys.path[:0] = [{str(tree)!r}, {str(Path(__file__).parent)!r}]; import bench_generate as b; "
        f"b.build_shard(b._recipe('modelnet40-lidar', 40, 40), 'train', range(40)); "
        f"b.throughput(b._recipe('modelnet40-lidar', 40, 10), 2); "
        f"print(json.dumps(b.object_figures({large}, {small}, {steady_units})))"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"measuring {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare_objects(baseline: str, large: int, small: int, steady_units: int, rounds: int) -> None:
    """The object-task figures of this tree beside those of ``baseline`` (a git revision), best of ``rounds``
    interleaved rounds, and a met / not met line per target."""
    best: dict = {"baseline": {}, "now": {}}
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "baseline"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", baseline], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
        for _ in range(rounds):
            for name, tree in (("baseline", old), ("now", ROOT)):
                got = object_figures_of(tree, large, small, steady_units)
                for k, v in got.items():
                    keep = max if k.startswith("rate") else min
                    best[name][k] = keep(best[name].get(k, v), v)
    b, n = best["baseline"], best["now"]
    limit = {k: 2 / v["embree_per_task"] for k, v in best.items()}
    share = {k: v["rate_large"] / limit[k] for k, v in best.items()}
    print(f"\nmodelnet40-lidar object tasks: baseline {baseline} -> this tree, same run, best of {rounds}")
    for label, key in (
        (f"2 workers from cold, {large} tasks", "rate_large"),
        (f"2 workers from cold, {small} tasks", "rate_small"),
    ):
        print(f"  {label}: {b[key]:.1f} -> {n[key]:.1f} tasks/s ({n[key] / b[key]:.2f}x)")
    print(
        f"  steady state, 1 thread: {1e3 * b['sec_per_task']:.2f} -> {1e3 * n['sec_per_task']:.2f} ms a task "
        f"({b['sec_per_task'] / n['sec_per_task']:.2f}x), Embree {1e3 * b['embree_per_task']:.2f} -> "
        f"{1e3 * n['embree_per_task']:.2f} ms of it"
    )
    print(
        f"  ray-bound limit (2 / Embree time a task): {limit['baseline']:.0f} -> {limit['now']:.0f} tasks/s; "
        f"the {large}-task rate at {share['baseline']:.0%} -> {share['now']:.0%} of it"
    )
    print("\nobject-task targets")
    rows = (
        (
            f"object tasks/s, 2 workers, {large} tasks >= {OBJECT_TARGETS['tasks_per_s_10k']:.0f}",
            "rate_large",
            "tasks_per_s_10k",
        ),
        (
            f"object tasks/s, 2 workers, {small} tasks >= {OBJECT_TARGETS['tasks_per_s_1k']:.0f}",
            "rate_small",
            "tasks_per_s_1k",
        ),
    )
    for label, key, target in rows:
        print(f"  {label}: {b[key]:.1f} -> {n[key]:.1f} -> {verdict(n[key], OBJECT_TARGETS[target])}")
    print(
        f"  {large}-task rate >= {OBJECT_TARGETS['ray_bound_share']:.0%} of the ray-bound limit: "
        f"{share['baseline']:.0%} -> {share['now']:.0%} -> {verdict(share['now'], OBJECT_TARGETS['ray_bound_share'])}"
    )


def verdict(value: float, target: float) -> str:
    return "met" if value >= target else "not met"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lidar-tasks", type=int, default=10000, help="object tasks of the 2-worker run (500-task shards)")
    p.add_argument(
        "--forest-pairs", type=int, default=388, help="forest train pairs (194 per sequence; 10-pair shards)"
    )
    p.add_argument("--forest-baseline", action="store_true", help="also run the forest through the plan-order executor")
    p.add_argument(
        "--compressions",
        nargs="*",
        choices=["lzf", "none"],
        default=[],
        help="also time the 2-worker runs with these final-file compressions (the default is gzip)",
    )
    p.add_argument("--steady-units", type=int, default=41, help="units of the one-thread steady-state profile")
    p.add_argument(
        "--objects-only", action="store_true", help="only the object-task comparison with the baseline revision"
    )
    p.add_argument("--baseline", default=BASELINE, help="git revision the object-task figures are compared with")
    p.add_argument("--small-tasks", type=int, default=1000, help="object tasks of the smaller 2-worker run")
    p.add_argument("--rounds", type=int, default=1, help="interleaved rounds of the object-task comparison")
    args = p.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    compare_objects(args.baseline, args.lidar_tasks, args.small_tasks, args.steady_units, args.rounds)
    if args.objects_only:
        return
    lidar = _recipe("modelnet40-lidar", args.lidar_tasks, min(500, max(1, args.lidar_tasks // 4)))
    forest = _recipe("forest", args.forest_pairs, 10)

    only, full = object_paths(lidar, 40)
    l_sec, l_embree, l_cast = raycast_share(lidar, range(0, 4 * args.steady_units))
    runs = {("modelnet40-lidar", "gzip"): throughput(lidar, 2)}
    f_sec, f_embree, f_cast = raycast_share(forest, range(0, min(args.steady_units, args.forest_pairs)))
    runs["forest", "gzip"] = throughput(forest, 2)
    f_plan = throughput_plan_order(forest, 2) if args.forest_baseline else None
    for c in args.compressions:
        runs["modelnet40-lidar", c] = throughput(lidar, 2, c)
        runs["forest", c] = throughput(forest, 2, c)
    l_two, f_two = runs["modelnet40-lidar", "gzip"][0], runs["forest", "gzip"][0]
    others = {c: (runs["modelnet40-lidar", c][0], runs["forest", c][0]) for c in args.compressions}
    ray_bound = 2 / (l_sec * l_embree)

    print("\nmodelnet40-lidar object tasks")
    print(
        f"  scans of one task, 1 thread: {1e3 * full:.1f} ms with every laser of the facing columns cast "
        f"(per-return draws, v1) -> {1e3 * only:.1f} ms with the beams facing the object (per-beam draws, v2): "
        f"{full / only:.2f}x"
    )
    print(
        f"  steady state, 1 thread: {1 / l_sec:.1f} tasks/s; Embree {100 * l_embree:.0f}% of the time, ray casting "
        f"with its set-up {100 * l_cast:.0f}%"
    )
    print(
        f"  2 workers from cold: {l_two:.1f} tasks/s; ray-bound limit here (2 / Embree time per task): "
        f"{ray_bound:.0f} tasks/s ({l_two / ray_bound:.0%} of it)"
    )
    for c, (rate, _) in others.items():
        print(f"  2 workers from cold, --compression {c}: {rate:.1f} tasks/s ({rate / l_two:.2f}x gzip)")
    total = 109_000
    print(
        f"  a 100k-training-task generation (109k tasks): {total / l_two / 60:.1f} min at this rate "
        f"({total / ray_bound / 60:.1f} min ray-bound)"
    )
    print("\nforest scan pairs")
    print(
        f"  steady state, 1 thread: {1 / f_sec:.2f} pairs/s; Embree {100 * f_embree:.0f}% of the time, ray casting "
        f"with its set-up {100 * f_cast:.0f}%"
    )
    base = f"; plan-order executor (before) {f_plan:.2f} pairs/s: {f_two / f_plan:.2f}x" if f_plan else ""
    print(
        f"  2 workers from cold, {args.forest_pairs} pairs in {-(-args.forest_pairs // 194)} sequences: "
        f"{f_two:.2f} pairs/s{base}"
    )
    for c, (_, rate) in others.items():
        print(f"  2 workers from cold, --compression {c}: {rate:.2f} pairs/s ({rate / f_two:.2f}x gzip)")
    print("\nwhere each 2-worker run's seconds went (from its start)")
    for (name, compression), (_, sm) in runs.items():
        label = f"{name}, 2 workers, {compression}"
        print(
            f"  {label:38s} first shard staged {sm.first_shard_s:5.1f} s, last {sm.last_shard_s:5.1f} s, "
            f"finalise {sm.finalize_seconds:5.1f} s, whole run {sm.seconds:5.1f} s"
        )
    print("\ntargets")
    print(
        f"  object tasks/s, 2 workers, cold >= {TARGETS['lidar_tasks_per_s']:.0f}: {l_two:.1f} -> "
        f"{verdict(l_two, TARGETS['lidar_tasks_per_s'])}"
    )
    print(
        f"  forest pairs/s, 2 workers, full recipe >= {TARGETS['forest_pairs_per_s']:.0f}: {f_two:.2f} -> "
        f"{verdict(f_two, TARGETS['forest_pairs_per_s'])}"
    )
    for name, share in (("modelnet40-lidar", l_cast), ("forest", f_cast)):
        print(
            f"  share of generation time in ray casting >= {100 * TARGETS['ray_share']:.0f}% ({name}): "
            f"{100 * share:.0f}% -> {verdict(share, TARGETS['ray_share'])}"
        )
    print(
        f"  100k-task modelnet40-lidar generation < 10 min: {total / l_two / 60:.1f} min -> "
        f"{'met' if total / l_two < 600 else 'not met'}"
    )


if __name__ == "__main__":
    main()
