"""Benchmark: simulate_scan throughput against raw embreex first-hit casting of the same rays.

Run: ``python benchmarks/bench_raycast.py [--repeats N] [--synthetic]``.

Scene: ``voxbench.scenes.forest.make_forest(seed=0)`` (about 200k triangles) when that module
exists, else (or with ``--synthetic``) a stand-in of about 200k triangles (icosphere "trees"
over a ground plane). Sensor: a full ``hdl64e`` sweep (64 x 2048 = 131k rays) while driving along the scene's road
(``trajectories.drive_scene``; a straight line at 10 m/s in the synthetic scene). Every variant is timed in the same
run, interleaved, best of ``--repeats``, so the ratios
hold on a shared machine even when the absolute rates do not. Prints the scene build time per
100k triangles and the ratios the targets are stated in: simulate_scan (1 thread) / raw
embreex (1 thread) >= 0.9, and with 2 threads >= 1.6 (raw embreex's own 2-thread scaling is the limit),
each with a met / not met line.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh

from voxbench.pose import make_pose
from voxbench.scenes.base import SceneBuilder, Trajectory
from voxbench.sim import LidarModel, RayCaster, SceneRaycaster, simulate_scan
from voxbench.sim.raycast import parallel_map


def synthetic_forest(seed: int = 0, n_trees: int = 160):
    """About 200k triangles: icosphere crowns (1280 triangles each) on a 200 m ground plane."""
    rng = np.random.default_rng(seed)
    b = SceneBuilder("synthetic-forest")
    ground = trimesh.creation.box((200.0, 200.0, 0.2))
    ground.apply_translation((0, 0, -0.1))
    b.add(ground, "ground", instance=0)
    crown = trimesh.creation.icosphere(subdivisions=3)
    for _ in range(n_trees):
        xy = rng.uniform(-60, 60, 2)
        if np.hypot(*xy) < 6:
            xy *= 6 / np.hypot(*xy)
        s = rng.uniform(1.0, 3.0)
        m = crown.copy()
        m.apply_scale(s)
        m.apply_translation((xy[0], xy[1], s + rng.uniform(0, 3)))
        b.add(m, "foliage")
    return b.build(path=np.array([[-50.0, 0.0], [50.0, 0.0]]))


def make_scene(synthetic: bool):
    if not synthetic:
        try:
            from voxbench.scenes.forest import make_forest
        except ImportError:
            print("voxbench.scenes.forest not available: using the synthetic stand-in")
        else:
            return make_forest(0), "make_forest(0)"
    return synthetic_forest(), "synthetic icosphere forest"


def sensor_start_pose(scene, mount_height_m: float) -> np.ndarray:
    """Sensor pose at the middle of the scene's path, mount_height_m above the ground there."""
    path = scene.path if scene.path is not None and len(scene.path) >= 2 else np.array([[0.0, 0.0], [1.0, 0.0]])
    i = len(path) // 2 - 1 if len(path) > 2 else 0
    a, b = path[i], path[i + 1]
    yaw = np.arctan2(*(b - a)[::-1])
    down = RayCaster(scene.mesh).cast([[a[0], a[1], 500.0]], [[0, 0, -1.0]])
    ground_z = float(500.0 - down.distance[0]) if np.isfinite(down.distance[0]) else 0.0
    c, s = np.cos(yaw), np.sin(yaw)
    return make_pose(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), (a[0], a[1], ground_z + mount_height_m))


def drive(scene, sensor):
    """The trajectory to scan from: ``trajectories.drive_scene`` along the road (curves, slopes and
    the scene's speed) when the scene has one, else 10 m/s in a straight line. Returns (trajectory, t0, label)."""
    if "path_z" in scene.info:
        from voxbench.scenes.trajectories import drive_scene

        traj = drive_scene(scene, 2.0, rng=np.random.default_rng(0), mount_height_m=sensor.mount_height_m)
        speed = float(np.linalg.norm(traj.velocity_at([1.0])[0]))
        return traj, 1.0, f"drive_scene along the road at {speed:.1f} m/s"
    start = sensor_start_pose(scene, sensor.mount_height_m)
    end = start.copy()
    end[:3, 3] += start[:3, 0] * 10.0
    return Trajectory(np.array([0.0, 1.0]), np.stack([start, end])), 0.0, "straight line at 10 m/s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--synthetic", action="store_true", help="use the synthetic stand-in scene")
    args = ap.parse_args()

    scene, label = make_scene(args.synthetic)
    n_tri = len(scene.mesh.faces)
    t = time.perf_counter()
    caster = SceneRaycaster(scene)
    build_s = time.perf_counter() - t
    scene.__dict__["_voxbench_raycaster"] = caster  # what SceneRaycaster.for_scene would cache
    sensor = LidarModel.preset("hdl64e")
    traj, t0, how = drive(scene, sensor)

    # the same rays simulate_scan casts: one origin per column, directions rotated per column
    poses = traj.pose_at(sensor.column_times_s(t0))
    rot32 = np.ascontiguousarray(np.transpose(poses[:, :3, :3], (0, 2, 1)), dtype=np.float32)
    dirs = np.matmul(sensor.subray_directions(), rot32).reshape(-1, 3)
    origins = np.repeat(poses[:, :3, 3].astype(np.float32), sensor.n_lasers * sensor.subrays, axis=0)
    m = len(dirs)
    emb = caster.static

    def raw(threads: int, tfar: float | None = None):
        edges = np.linspace(0, m, 4 * threads + 1 if threads > 1 else 2).astype(int)
        parts = list(zip(edges[:-1], edges[1:]))

        def one(p):
            a, b = p
            lim = None if tfar is None else np.full(b - a, tfar, np.float32)
            return emb.run(origins[a:b], dirs[a:b], lim)

        return parallel_map(one, parts, threads)

    variants = {
        "raw embreex, 1 thread": lambda: raw(1),
        "raw embreex, 2 threads": lambda: raw(2),
        "raw embreex tfar=max_range, 1 thread": lambda: raw(1, sensor.max_range_m),
        "simulate_scan, 1 thread": lambda: simulate_scan(scene, sensor, traj, t0, np.random.default_rng(0), threads=1),
        "simulate_scan, 2 threads": lambda: simulate_scan(scene, sensor, traj, t0, np.random.default_rng(0), threads=2),
    }
    for f in variants.values():  # warm up: caches, thread pools
        f()
    best = {k: np.inf for k in variants}
    for _ in range(args.repeats):
        for k, f in variants.items():
            t = time.perf_counter()
            f()
            best[k] = min(best[k], time.perf_counter() - t)
    scan = variants["simulate_scan, 1 thread"]()
    hit_fraction = len(scan) / m

    print(f"scene: {label}, {n_tri} triangles, {len(scene.actors)} actors; sensor path: {how}")
    print(
        f"scene build (static BVH + actors): {build_s * 1e3:.0f} ms = {build_s * 1e3 * 1e5 / n_tri:.0f} ms per 100k triangles"
    )
    print(
        f"rays: {m} (hdl64e, {sensor.n_lasers} x {sensor.columns_per_turn}), returns: {hit_fraction:.1%}, "
        f"best of {args.repeats}"
    )
    base = m / best["raw embreex, 1 thread"]
    for k, v in best.items():
        rate = m / v
        print(f"  {k:40s} {v * 1e3:7.2f} ms  {rate / 1e6:6.2f} Mrays/s  {rate / base:5.2f} x raw 1 thread")
    r1 = best["raw embreex, 1 thread"] / best["simulate_scan, 1 thread"]
    r2 = best["raw embreex, 1 thread"] / best["simulate_scan, 2 threads"]
    raw2 = best["raw embreex, 1 thread"] / best["raw embreex, 2 threads"]
    print("targets, each against raw single-thread embreex in this run:")
    for what, ratio, target, limit in (
        ("simulate_scan, 1 thread", r1, 0.9, 1.0),
        ("simulate_scan, 2 threads", r2, 1.6, raw2),
    ):
        print(
            f"  {what:26s} {ratio:.2f}x (target >= {target}x; limit here {limit:.2f}x): "
            f"{'met' if ratio >= target else 'not met'}"
        )


if __name__ == "__main__":
    main()
