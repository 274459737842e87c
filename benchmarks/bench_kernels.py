"""Benchmark of voxbench.kernels (the spherical grid's per-voxel work) against the numpy code it replaced, same run.

The baseline is ``voxbench/voxels.py`` as it was before the kernels (``--base``, a git revision; by default the
parent of the commit that added ``voxbench/kernels.py``), loaded from git into its own module; its
``SphericalGrid.fit`` / ``_assign`` / ``_spikes`` and ``voxel_statistics`` are swapped in for the ``numpy`` runs.
For each scan pair of the recipe's split it measures, one thread (``VOXBENCH_RAY_THREADS=1``), best of
``--repeats`` interleaved runs (the order of the two alternates):

- ``pair``: ``voxbench.tasks.build_scene_unit`` (ray casting, voxels, sampling, causes: the whole unit);
- ``voxels``: the voxel work of the pair alone: ``grid.fit`` of the keyframe, ``assign`` of the placed new scan
  and ``voxel_statistics`` of both scans;

and checks that both give the same unit, array for array, byte for byte. Then the cold start, each in a fresh
process: ``import voxbench.kernels`` (numba's import) and the first fit + assign + statistics of a pair with an
empty numba cache (compilation) and with the cache it left (loading).

    python benchmarks/bench_kernels.py                                   # generators/forest.toml, 10 train pairs
    python benchmarks/bench_kernels.py --recipe generators/city.toml --pairs 20 --repeats 5 --out bench.json
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("VOXBENCH_RAY_THREADS", "1")

import numpy as np  # noqa: E402

from voxbench import tasks, voxels  # noqa: E402
from voxbench.recipes import load_recipe  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SWAPPED = ("fit", "_assign", "_spikes", "_empty")


def base_revision() -> str:
    """The parent of the commit that added voxbench/kernels.py."""
    added = subprocess.run(
        ["git", "-C", str(ROOT), "log", "--diff-filter=A", "--format=%H", "--", "voxbench/kernels.py"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    if not added:
        raise SystemExit("bench_kernels: voxbench/kernels.py is not committed; pass --base")
    return added[-1] + "^"


def load_base(rev: str):
    """voxbench/voxels.py at ``rev`` as a module of its own."""
    src = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:voxbench/voxels.py"], check=True, capture_output=True, text=True
    ).stdout
    path = Path(tempfile.mkdtemp()) / "voxels_base.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("voxels_base", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["voxels_base"] = mod
    spec.loader.exec_module(mod)
    return mod


@contextlib.contextmanager
def numpy_voxels(base):
    """voxbench.voxels with the baseline's spherical grid and voxel_statistics."""
    cls = voxels.SphericalGrid
    saved = {name: cls.__dict__.get(name) for name in SWAPPED}
    saved_stats = voxels.voxel_statistics
    try:
        for name in SWAPPED:
            setattr(cls, name, base.SphericalGrid.__dict__[name])
        voxels.voxel_statistics = base.voxel_statistics
        yield
    finally:
        for name, fn in saved.items():
            if fn is None:
                delattr(cls, name)
            else:
                setattr(cls, name, fn)
        voxels.voxel_statistics = saved_stats


def run(mode: str, base, fn):
    ctx = numpy_voxels(base) if mode == "numpy" else contextlib.nullcontext()
    with ctx:
        t = time.perf_counter()
        out = fn()
        return time.perf_counter() - t, out


def voxel_work(grid, pair):
    """fit + assign + both statistics of one pair (what cut_voxels and scan_pair spend in voxbench.voxels)."""
    x_new = pair.points_new @ pair.T_converged[:3, :3].T + pair.T_converged[:3, 3]
    vox = grid.fit(pair.points_ref)
    v_new = vox.assign(x_new)
    s_ref = voxels.voxel_statistics(pair.points_ref, vox.voxel_of, vox.n_voxels)
    s_new = voxels.voxel_statistics(x_new, v_new, vox.n_voxels)
    return vox, v_new, s_ref, s_new


def same_arrays(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes() for k in a)


def same_unit(a, b) -> bool:
    return a.dropped == b.dropped and same_arrays(a.tasks, b.tasks) and same_arrays(a.frames, b.frames)


COLD = """
import os, sys, time, json
t0 = time.perf_counter()
import numba  # noqa
t1 = time.perf_counter()
from voxbench import kernels, voxels  # noqa
t2 = time.perf_counter()
import numpy as np
d = np.load(sys.argv[1])
grid = voxels.SphericalGrid(fid=50, elevation_span_rad=(np.deg2rad(-25.0), np.deg2rad(3.0)), min_range_m=3.0)
t3 = time.perf_counter()
vox = grid.fit(d["ref"]); v = vox.assign(d["new"])
voxels.voxel_statistics(d["ref"], vox.voxel_of, vox.n_voxels); voxels.voxel_statistics(d["new"], v, vox.n_voxels)
t4 = time.perf_counter()
vox = grid.fit(d["ref"]); v = vox.assign(d["new"])
voxels.voxel_statistics(d["ref"], vox.voxel_of, vox.n_voxels); voxels.voxel_statistics(d["new"], v, vox.n_voxels)
t5 = time.perf_counter()
print(json.dumps({"import_numba_s": t1 - t0, "import_kernels_s": t2 - t1, "first_call_s": t4 - t3,
                  "second_call_s": t5 - t4}))
"""


def cold_start(pair) -> dict:
    """Fresh processes: the imports and the first voxel work with an empty numba cache, then with its cache."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "pair.npz"
        x_new = pair.points_new @ pair.T_converged[:3, :3].T + pair.T_converged[:3, 3]
        np.savez(data, ref=pair.points_ref, new=x_new)
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "cache"), "PYTHONPATH": str(ROOT)}
        for label in ("empty_cache", "cache_loaded"):
            res = subprocess.run(
                [sys.executable, "-c", COLD, str(data)], env=env, check=True, capture_output=True, text=True
            )
            out[label] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recipe", default="generators/forest.toml")
    ap.add_argument("--split", default="train")
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--first", type=int, default=2, help="first pair index (pairs 0, 1 warm up both sides)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--base", default=None, help="git revision of the numpy baseline's voxels.py")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start measure")
    ap.add_argument("--out", default=None, help="JSON file for the numbers")
    args = ap.parse_args(argv)

    rev = args.base or base_revision()
    base = load_base(rev)
    recipe = load_recipe(ROOT / args.recipe if not Path(args.recipe).is_absolute() else args.recipe)
    grid = tasks.make_grid(recipe)
    modes = ("numpy", "kernels")
    for i in range(2):  # warm-up: caches, numba's compiled code, the scene
        for mode in modes:
            run(mode, base, lambda: tasks.build_scene_unit(recipe, args.split, i))
    indices = range(args.first, args.first + args.pairs)
    best = {(m, k, i): np.inf for m in modes for k in ("pair", "voxels") for i in indices}
    identical = True
    for rep in range(args.repeats):
        for i in indices:
            order = modes if (rep + i) % 2 == 0 else modes[::-1]
            units = {}
            for mode in order:
                dt, units[mode] = run(mode, base, lambda: tasks.build_scene_unit(recipe, args.split, i))
                best[mode, "pair", i] = min(best[mode, "pair", i], dt)
            if rep == 0:
                identical &= same_unit(units["numpy"], units["kernels"])
            pair = tasks.scan_pair(recipe, args.split, i)
            for mode in order:
                dt, _ = run(mode, base, lambda: voxel_work(grid, pair))
                best[mode, "voxels", i] = min(best[mode, "voxels", i], dt)
    result = {
        "recipe": args.recipe,
        "split": args.split,
        "pairs": list(indices),
        "repeats": args.repeats,
        "base": rev,
        "identical_units": bool(identical),
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }
    print(f"{args.recipe} {args.split} pairs {indices.start}..{indices.stop - 1}, best of {args.repeats}, one thread")
    print(f"{'ms per pair':12s} {'numpy':>9s} {'kernels':>9s} {'ratio':>7s}")
    for k in ("pair", "voxels"):
        a = 1e3 * np.mean([best["numpy", k, i] for i in indices])
        b = 1e3 * np.mean([best["kernels", k, i] for i in indices])
        result[k] = {"numpy_ms": a, "kernels_ms": b, "ratio": a / b}
        print(f"{k:12s} {a:9.2f} {b:9.2f} {a / b:6.2f}x")
    print(f"units identical: {identical}")
    if not args.no_cold:
        result["cold_start"] = cold = cold_start(tasks.scan_pair(recipe, args.split, args.first))
        for label, c in cold.items():
            print(
                f"cold start, {label}: import numba {c['import_numba_s'] * 1e3:.0f} ms, voxbench.kernels "
                f"{c['import_kernels_s'] * 1e3:.0f} ms, first fit+assign+stats {c['first_call_s'] * 1e3:.0f} ms "
                f"(then {c['second_call_s'] * 1e3:.1f} ms)"
            )
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
