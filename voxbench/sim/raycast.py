"""First-hit ray casting with Embree (embreex): one BVH per mesh, built once, cast in threaded chunks.

:class:`RayCaster` wraps one triangle mesh. :class:`SceneRaycaster` traces a
:class:`~voxbench.scenes.base.Scene`: the static mesh in the world frame, and each moving
actor by transforming the rays into the actor's body frame at each ray's time, so no mesh
is ever rebuilt. Embree releases the GIL, so chunks of rays run in parallel threads.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import trimesh
from embreex import rtcore as rtc
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from voxbench import kernels
from voxbench.kernels.hit_choice import REJECTED, canonical_hits, face_candidates
from voxbench.scenes.base import Scene

# Rays per Embree call when a cast is split over threads (large enough to amortise the
# Python overhead, small enough for the working set to stay in cache).
CHUNK_RAYS = 16384
_EMBREE_MISS_T = 1e37
# A hit that float64 rejects (a graze) is cast on from this far past it, per metre of 1 + t + max|origin|; and at
# most this many times for one ray.
RECAST_STEP = 1e-5
RECAST_ROUNDS = 3

_pools: dict[int, ThreadPoolExecutor] = {}
_pools_lock = threading.Lock()


THREADS_ENV = "VOXBENCH_RAY_THREADS"

_device: tuple[int, object] | None = None  # (pid, the process's Embree device)


def _embree_device():
    """The process's one Embree device: a new device per scene costs more than a small object's BVH."""
    global _device
    if _device is None or _device[0] != os.getpid():
        _device = (os.getpid(), rtc.EmbreeDevice())
    return _device[1]


def resolve_threads(threads: int | None) -> int:
    """Number of worker threads: ``None`` means ``$VOXBENCH_RAY_THREADS`` or else ``os.cpu_count()``
    (worker processes of ``voxbench generate`` set it to 1: the processes already fill the cores)."""
    if threads is None:
        env = os.environ.get(THREADS_ENV)
        if env:
            if not env.isdigit() or int(env) < 1:
                raise ValueError(f"${THREADS_ENV} must be a positive integer, got {env!r}")
            return int(env)
        return os.cpu_count() or 1
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
    return int(threads)


def parallel_map(fn: Callable, items: Sequence, threads: int | None) -> list:
    """``[fn(x) for x in items]``, run on a shared pool of ``threads`` workers when > 1."""
    n = resolve_threads(threads)
    if n == 1 or len(items) <= 1:
        return [fn(x) for x in items]
    with _pools_lock:
        pool = _pools.get(n)
        if pool is None:
            pool = _pools[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="voxbench-ray")
    return list(pool.map(fn, items))


def _chunks(m: int, threads: int) -> list[slice]:
    """Split ``m`` rays into slices of about CHUNK_RAYS, at least one per thread."""
    if m == 0:
        return [slice(0, 0)]
    n = max(threads, math.ceil(m / CHUNK_RAYS)) if threads > 1 else 1
    edges = np.linspace(0, m, n + 1).astype(np.int64)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _as_rays(origins, directions, name: str = "rays") -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise ValueError(f"{name}: origins and directions must both be (M, 3), got {o.shape} and {d.shape}")
    norm = np.linalg.norm(d, axis=1)
    if np.any(~np.isfinite(norm)) or np.any(norm == 0):
        raise ValueError(f"{name}: every direction must be finite and non-zero")
    return o, d / norm[:, None]


@dataclass
class Hits:
    """First hits of M rays.

    distance: (M,) float64, metres along the ray to the hit; ``inf`` on a miss.
    triangle: (M,) int64, index of the hit triangle in its mesh; -1 on a miss.
    barycentric: (M, 2) float64, Embree's (u, v) of the hit in its triangle; 0 on a miss.
    normal: (M, 3) float64, unit geometric normal of the hit triangle (trimesh's winding:
        outward for a consistently wound mesh), world frame; 0 on a miss.
    """

    distance: np.ndarray
    triangle: np.ndarray
    barycentric: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(M,) bool, True where the ray hit something."""
        return self.triangle >= 0

    def __len__(self) -> int:
        return len(self.distance)


@dataclass
class SceneHits(Hits):
    """First hits of M rays in a scene (static mesh and actors); :class:`Hits` plus labels.

    instance: (M,) int32, instance id of what was hit (-1 on a miss).
    semantic: (M,) int16, semantic class id (index into SEMANTIC_CLASSES; -1 on a miss).
    actor: (M,) int32, index into ``scene.actors`` of the actor hit; -1 for static or miss.
    ``triangle`` indexes the static mesh, or the actor's own mesh where ``actor >= 0``.
    """

    instance: np.ndarray = None
    semantic: np.ndarray = None
    actor: np.ndarray = None


class RayCaster:
    """An Embree BVH over one triangle mesh, built once at construction.

    mesh: trimesh.Trimesh with F triangles (any frame; hits are in that frame).
    """

    def __init__(self, mesh: trimesh.Trimesh):
        faces = np.asarray(mesh.faces, dtype=np.int64)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"RayCaster: the mesh needs at least one triangle, got faces of shape {faces.shape}")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise ValueError(
                f"RayCaster: face indices must lie in [0, {len(vertices)}), got {faces.min()}..{faces.max()}"
            )
        self.n_triangles = len(faces)
        vertices, faces = np.ascontiguousarray(vertices), np.ascontiguousarray(faces)
        self.face_normals = kernels.face_normals(vertices, faces)  # (F, 3) float32 unit (degenerate: 0)
        # each face's alternatives (1-ring, coincident faces) for deciding hits the same way on every CPU
        self._alternatives = face_candidates(vertices, faces)
        self.mesh = mesh
        self._vertices, self._faces = vertices, faces
        self._scene = rtcs.EmbreeScene(_embree_device())
        # indexed triangles: the same float32 corners as a triangle soup, half the copying
        TriangleMesh(
            self._scene,
            np.ascontiguousarray(vertices, dtype=np.float32),
            np.ascontiguousarray(faces, dtype=np.int32),
        )
        # Embree builds the BVH at the first query: do it now, once.
        self._scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32))

    def __reduce__(self):
        # an Embree scene cannot be pickled: rebuild the BVH from the mesh on unpickling
        return (RayCaster, (self.mesh,))

    def run(self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray | None = None) -> dict:
        """One raw Embree call on the calling thread (no checks, no copies).

        origins, directions: (M, 3) float32 C-contiguous; directions unit for metric tfar.
        tfar: (M,) float32 C-contiguous maximum distances, overwritten with the hit distance;
            None for unbounded rays.
        Returns Embree's dict: 'tfar' (M,) float32, 'primID' (M,) int32 (-1 miss), 'u', 'v'
        (M,) float32, 'Ng' (M, 3) float32 unnormalised normal, 'geomID' (M,) int32.
        """
        return self._scene.run(origins, directions, dists=tfar, output=1)

    def cos_incidence(self, directions: np.ndarray, triangle: np.ndarray) -> np.ndarray:
        """|cos| of the angle between rays and the normals of the triangles they hit.

        directions: (M, 3) float32 unit, mesh frame; triangle: (M,) int32 hit triangles (-1 miss).
        Returns (M,) float32 in [0, 1] (meaningless on a miss). The normals are the mesh's own
        (float64 cross products, stored float32), not Embree's ``Ng``, whose float32 rounding
        depends on the instruction set Embree picked for the CPU.
        """
        n = self.face_normals.take(triangle, axis=0, mode="clip")
        cos = n[:, 0] * directions[:, 0]
        cos += n[:, 1] * directions[:, 1]
        cos += n[:, 2] * directions[:, 2]
        np.abs(cos, out=cos)
        np.minimum(cos, np.float32(1.0), out=cos)
        return cos

    def decide_hits(
        self, origins: np.ndarray, directions: np.ndarray, triangle: np.ndarray, out: np.ndarray, limit
    ) -> None:
        """Re-decide Embree's hits in float64: overwrite ``triangle`` (M,) int32 and ``out`` (M,) float32 where
        ``triangle >= 0`` with the hit face and the ray's distance to its plane.

        Embree's kernels (SSE, AVX2, AVX-512, picked by the CPU) round their float32 distance differently and,
        where two faces are hit at one point (coincident faces, shared edges) or a ray grazes a silhouette, may
        report another face or none: the face is chosen by one rule and the distance recomputed from the mesh's
        float64 vertices (:func:`voxbench.kernels.hit_choice.canonical_hits`). A hit that float64 places outside
        every face near it is cast on from just past it (at most :data:`RECAST_ROUNDS` times), a miss there
        gets ``limit`` (the ray's maximum distance: a scalar or (M,) float32), as Embree gives a miss.
        origins, directions: the (M, 3) float32 rays that were cast.
        """
        ptr, idx, _, height, normal, across, table = self._alternatives
        alternatives = (ptr, idx, table, height, normal, across)
        canonical_hits(origins, directions, self._vertices, self._faces, *alternatives, triangle, out)
        rejected = np.flatnonzero(triangle == REJECTED)
        limits = np.broadcast_to(np.asarray(limit, np.float32), triangle.shape)
        for _ in range(RECAST_ROUNDS):
            if len(rejected) == 0:
                return
            o, d = origins[rejected], directions[rejected]
            lim = limits[rejected]
            past = out[rejected].astype(np.float64)
            past += RECAST_STEP * (1.0 + np.abs(past) + np.abs(o.astype(np.float64)).max(axis=1))
            start = np.ascontiguousarray(o + past[:, None] * d, dtype=np.float32)
            res = self.run(start, d, np.maximum(lim - past, 0.0).astype(np.float32))
            sub_triangle, sub_out = res["primID"], res["tfar"]
            canonical_hits(o, d, self._vertices, self._faces, *alternatives, sub_triangle, sub_out)
            missed = sub_triangle == -1
            sub_out[missed] = lim[missed]
            triangle[rejected], out[rejected] = sub_triangle, sub_out
            rejected = rejected[sub_triangle == REJECTED]
        triangle[rejected] = -1  # a graze behind a graze behind a graze: taken as a miss
        out[rejected] = limits[rejected]

    def cast(self, origins, directions, threads: int | None = None, max_distance: float | None = None) -> Hits:
        """First hits of rays ``origins + s * directions``, ``0 <= s <= max_distance``.

        origins: (M, 3) float, mesh frame, metres. directions: (M, 3) float, any non-zero
        length (normalised here). threads: worker threads (None = os.cpu_count()).
        Returns :class:`Hits` with Euclidean distances in metres.
        """
        o, d = _as_rays(origins, directions, "RayCaster.cast")
        o32 = np.ascontiguousarray(o, dtype=np.float32)
        d32 = np.ascontiguousarray(d, dtype=np.float32)
        m = len(o32)
        limit = np.float32(_EMBREE_MISS_T if max_distance is None else max_distance)
        n = resolve_threads(threads)

        def work(s: slice) -> dict:
            res = self.run(o32[s], d32[s], np.full(s.stop - s.start, limit, np.float32))
            self.decide_hits(o32[s], d32[s], res["primID"], res["tfar"], limit)
            return res

        parts = parallel_map(work, _chunks(m, n), n)
        tfar = np.concatenate([p["tfar"] for p in parts]) if m else np.zeros(0, np.float32)
        prim = np.concatenate([p["primID"] for p in parts]).astype(np.int64) if m else np.zeros(0, np.int64)
        u = np.concatenate([p["u"] for p in parts]) if m else np.zeros(0, np.float32)
        v = np.concatenate([p["v"] for p in parts]) if m else np.zeros(0, np.float32)
        hit = prim >= 0
        distance = np.where(hit, tfar.astype(np.float64), np.inf)
        normal = np.zeros((m, 3))
        normal[hit] = self.face_normals[prim[hit]]
        bary = np.where(hit[:, None], np.stack([u, v], axis=1).astype(np.float64), 0.0)
        return Hits(distance=distance, triangle=np.where(hit, prim, -1), barycentric=bary, normal=normal)


@dataclass
class ColumnTrace:
    """Raw first hits of a block of firing columns (the result of :meth:`SceneRaycaster.trace_columns`).

    Rays are ordered column-major: ray ``i * R + j`` is ray ``j`` of column ``i``.
    distance: (n*R,) float32, metres (the range limit on a miss).
    triangle: (n*R,) int32, triangle index in the static mesh or in the actor's mesh; -1 miss.
    actor: (n*R,) int32 actor index (-1 static or miss), or None when no actor was hit.
    directions: (n*R, 3) float32, unit ray directions, world frame.
    Call :meth:`cos_incidence` for the incidence (kept apart from the casting so that the
    Embree calls of a scan run back to back, with the BVH in cache).
    """

    distance: np.ndarray
    triangle: np.ndarray
    actor: np.ndarray | None
    directions: np.ndarray
    _static: "RayCaster"
    _actor_rays: list  # per actor that was hit: (rays (H,) int64, cos (H,) float32)

    @classmethod
    def concatenate(cls, parts: list["ColumnTrace"]) -> "ColumnTrace":
        """The trace of consecutive blocks of columns, in order."""
        if len(parts) == 1:
            return parts[0]
        offsets = np.cumsum([0] + [len(p.distance) for p in parts])
        actor = None
        if any(p.actor is not None for p in parts):
            actor = np.concatenate(
                [np.full(len(p.distance), -1, np.int32) if p.actor is None else p.actor for p in parts]
            )
        return cls(
            distance=np.concatenate([p.distance for p in parts]),
            triangle=np.concatenate([p.triangle for p in parts]),
            actor=actor,
            directions=np.concatenate([p.directions for p in parts]),
            _static=parts[0]._static,
            _actor_rays=[(rays + off, c) for p, off in zip(parts, offsets) for rays, c in p._actor_rays],
        )

    def cos_incidence(self) -> np.ndarray:
        """(n*R,) float32 |cos| of the angle between each ray and the normal it hit, in [0, 1]
        (meaningless on a miss)."""
        cos = self._static.cos_incidence(self.directions, self.triangle)
        for rays, c in self._actor_rays:  # in actor order: a later (nearer) hit overwrites
            cos[rays] = c
        return cos

    def actor_cos_incidence(self) -> np.ndarray:
        """(n*R,) float32 like :meth:`cos_incidence` on the rays that hit an actor, 0 elsewhere
        (the static mesh's incidence is not computed)."""
        cos = np.zeros(len(self.distance), np.float32)
        for rays, c in self._actor_rays:
            cos[rays] = c
        return cos


class SceneRaycaster:
    """Traces a Scene: the static mesh in the world frame plus each actor in its body frame.

    Build it once per scene with :meth:`for_scene` (cached on the scene object).
    """

    def __init__(self, scene: Scene, static: RayCaster | None = None):
        # static: a caster already built over a mesh equal to scene.mesh (a per-worker pool's)
        self.static = RayCaster(scene.mesh) if static is None else static
        self.triangle_semantic = np.asarray(scene.triangle_semantic, dtype=np.int16)
        self.triangle_instance = np.asarray(scene.triangle_instance, dtype=np.int32)
        self.actors = list(scene.actors)
        self.actor_casters = [RayCaster(a.mesh) for a in self.actors]
        # radius of a sphere about each body origin enclosing the actor's mesh
        self.actor_radius = np.array(
            [float(np.linalg.norm(np.asarray(a.mesh.vertices), axis=1).max()) for a in self.actors]
        )
        self._mesh = scene.mesh
        self._n_actors = len(scene.actors)

    def __reduce__(self):
        # pickling a scene (say, to a worker process) drops its cached caster instead of
        # shipping BVHs; for_scene builds a new one there on first use
        return (_no_caster, ())

    @classmethod
    def for_scene(cls, scene: Scene) -> "SceneRaycaster":
        """The scene's caster, built on first use and cached on the scene (never rebuilt).

        The cache is the scene attribute ``_voxbench_raycaster``; it is dropped when the scene
        is pickled or deep-copied. A scene's mesh must not be edited once it has been cast into.
        """
        cached = scene.__dict__.get("_voxbench_raycaster")
        if cached is not None and cached._mesh is scene.mesh and cached._n_actors == len(scene.actors):
            return cached
        caster = cls(scene)
        scene.__dict__["_voxbench_raycaster"] = caster
        return caster

    # ---- general rays ----------------------------------------------------------------

    def cast(
        self, origins, directions, times=0.0, threads: int | None = None, max_distance: float | None = None
    ) -> SceneHits:
        """First hits of rays fired at ``times`` into the scene, actors at their pose then.

        origins: (M, 3) float, world frame, metres. directions: (M, 3) float, non-zero.
        times: (M,) float seconds, or one time for all rays. threads: None = os.cpu_count().
        Returns :class:`SceneHits`, normals in the world frame.
        """
        o, d = _as_rays(origins, directions, "SceneRaycaster.cast")
        m = len(o)
        t = np.broadcast_to(np.asarray(times, dtype=np.float64), (m,))
        hits = self.static.cast(o, d, threads=threads, max_distance=max_distance)
        actor = np.full(m, -1, np.int32)
        bary = hits.barycentric
        if self.actors and m:
            utimes, group = np.unique(t, return_inverse=True)
            group = group.reshape(-1)
            for ai, a in enumerate(self.actors):
                pos = _positions_at(a.trajectory, utimes)[group]  # (M, 3) body origin, world
                w = pos - o
                along = np.einsum("ij,ij->i", w, d)
                closest2 = np.einsum("ij,ij->i", w, w) - np.maximum(along, 0.0) ** 2
                rad = self.actor_radius[ai]
                cand = np.flatnonzero((closest2 <= rad * rad) & (along >= -rad) & (along - rad <= hits.distance))
                if len(cand) == 0:
                    continue
                pose = a.trajectory.pose_at(utimes)[group[cand]]  # (K, 4, 4) T_world_body
                rot_t = np.transpose(pose[:, :3, :3], (0, 2, 1))
                ob = np.einsum("kij,kj->ki", rot_t, o[cand] - pose[:, :3, 3])
                db = np.einsum("kij,kj->ki", rot_t, d[cand])
                limit = hits.distance[cand]
                limit = np.where(np.isfinite(limit), limit, max_distance or _EMBREE_MISS_T)
                sub = self.actor_casters[ai].cast(ob, db, threads=threads, max_distance=None)
                closer = sub.hit & (sub.distance < limit)
                sel = cand[closer]
                hits.distance[sel] = sub.distance[closer]
                hits.triangle[sel] = sub.triangle[closer]
                bary[sel] = sub.barycentric[closer]
                hits.normal[sel] = np.einsum("kij,kj->ki", pose[closer, :3, :3], sub.normal[closer])
                actor[sel] = ai
        hit = hits.triangle >= 0
        static_hit = hit & (actor < 0)
        instance = np.full(m, -1, np.int32)
        semantic = np.full(m, -1, np.int16)
        instance[static_hit] = self.triangle_instance[hits.triangle[static_hit]]
        semantic[static_hit] = self.triangle_semantic[hits.triangle[static_hit]]
        for ai, a in enumerate(self.actors):
            on = actor == ai
            instance[on] = a.instance_id
            semantic[on] = a.semantic_id
        return SceneHits(
            distance=hits.distance,
            triangle=hits.triangle,
            barycentric=bary,
            normal=hits.normal,
            instance=instance,
            semantic=semantic,
            actor=actor,
        )

    # ---- firing columns of a spinning sensor (the scan simulator's hot path) ---------

    @staticmethod
    def column_rays(sensor_dirs: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rays of n firing columns: sensor_dirs (n, R, 3) float32 sensor frame, poses (n, 4, 4)
        ``T_world_sensor`` -> origins (n*R, 3) float32, directions (n*R, 3) float32 (C-contiguous)."""
        n, r = sensor_dirs.shape[:2]
        rot_t = np.transpose(poses[:, :3, :3], (0, 2, 1)).astype(np.float32)
        origins, dirs = np.empty((n * r, 3), np.float32), np.empty((n * r, 3), np.float32)
        kernels.column_rays(sensor_dirs, rot_t, poses[:, :3, 3].astype(np.float32), origins, dirs)
        return origins, dirs

    def trace_columns(
        self,
        sensor_dirs: np.ndarray,
        poses: np.ndarray,
        times: np.ndarray,
        column_azimuths: np.ndarray,
        azimuth_halfwidth: float,
        max_range: float,
        rays: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> ColumnTrace:
        """Trace n firing columns of R rays each, on the calling thread.

        sensor_dirs: (n, R, 3) float32 unit ray directions, sensor frame, per column.
        poses: (n, 4, 4) float64 ``T_world_sensor`` at each column's firing time.
        times: (n,) float64 firing times, seconds (actors are placed at these times).
        column_azimuths: (n,) azimuth of each column, sensor frame, radians; every ray of
            column i has its azimuth within ``azimuth_halfwidth`` of it (for actor culling).
        max_range: rays stop at this distance, metres.
        rays: the world rays of these columns if already made by :meth:`column_rays`.
        """
        n, r = sensor_dirs.shape[:2]
        origins, dirs = self.column_rays(sensor_dirs, poses) if rays is None else rays
        res = self.static.run(origins, dirs, np.full(n * r, max_range, np.float32))
        distance, triangle = res["tfar"], res["primID"]
        self.static.decide_hits(origins, dirs, triangle, distance, np.float32(max_range))
        actor = None
        actor_rays = []
        for ai, a in enumerate(self.actors):
            cols = self._actor_columns(ai, poses, times, column_azimuths, azimuth_halfwidth, max_range)
            if len(cols) == 0:
                continue
            body = a.trajectory.pose_at(times[cols])  # (K, 4, 4) T_world_body
            sensor_in_body = kernels.sensor_in_body(body, np.ascontiguousarray(poses[cols]))  # T_body_sensor
            ob, db = self.column_rays(sensor_dirs[cols], sensor_in_body)  # the columns' rays, body frame
            rays = (cols[:, None] * r + np.arange(r)).reshape(-1)
            caster = self.actor_casters[ai]
            nearer = distance[rays]
            sub = caster.run(ob, db, nearer.copy())  # only nearer hits count
            caster.decide_hits(ob, db, sub["primID"], sub["tfar"], nearer)
            on = np.flatnonzero(sub["primID"] >= 0)
            if len(on) == 0:
                continue
            sel = rays[on]
            distance[sel] = sub["tfar"][on]
            triangle[sel] = sub["primID"][on]
            actor_rays.append((sel, caster.cos_incidence(db[on], sub["primID"][on])))
            if actor is None:
                actor = np.full(n * r, -1, np.int32)
            actor[sel] = ai
        return ColumnTrace(
            distance=distance,
            triangle=triangle,
            actor=actor,
            directions=dirs,
            _static=self.static,
            _actor_rays=actor_rays,
        )

    def _actor_columns(self, ai: int, poses, times, column_azimuths, halfwidth: float, max_range: float) -> np.ndarray:
        """Columns whose rays can reach actor ``ai``'s bounding sphere: (K,) int64 (``kernels.actor_columns``)."""
        trajectory = self.actors[ai].trajectory
        keep = kernels.actor_columns(
            np.ascontiguousarray(trajectory.times, dtype=np.float64),
            np.ascontiguousarray(trajectory.poses[:, :3, 3], dtype=np.float64),
            np.ascontiguousarray(times, dtype=np.float64),
            np.ascontiguousarray(poses, dtype=np.float64),
            np.ascontiguousarray(column_azimuths, dtype=np.float64),
            float(self.actor_radius[ai]),
            float(halfwidth),
            float(max_range),
        )
        return np.flatnonzero(keep)


def _no_caster() -> None:
    return None


def _positions_at(trajectory, t: np.ndarray) -> np.ndarray:
    """World positions of a trajectory's body origin at times t: (M,) -> (M, 3) float64."""
    tr = trajectory.poses[:, :3, 3]
    if len(trajectory.times) == 1:
        return np.broadcast_to(tr[0], (len(t), 3)).copy()
    return np.stack([np.interp(t, trajectory.times, tr[:, k]) for k in range(3)], axis=1)
