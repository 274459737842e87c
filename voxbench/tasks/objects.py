"""The object families (the paper's Experiment I): ``modelnet-uniform`` and ``modelnet-lidar``.

A unit is one object task: an object (a ModelNet40 mesh or a procedural one) drawn at a random scale and pose,
sampled uniformly on its surface (``modelnet-uniform``, :func:`build_uniform_unit`) or scanned twice by the
simulated LIDAR while it moves (``modelnet-lidar``, :func:`scan_object_pair`, :func:`build_lidar_object_unit`,
its truth from the returns' firing times: :func:`body_truth`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench import exact, kernels
from voxbench.recipes import Recipe
from voxbench.sampling import draw_key
from voxbench.scenes.geometry import mesh as make_mesh
from voxbench.tasks.units import (
    SPLIT_KEYS,
    Unit,
    empty_unit,
    fill_labels,
    finish_tasks,
    recipe_sensor,
    surface_keys,
    unit_rng,
)

UNIFORM_FULL_FACTOR = 100  # modelnet-uniform: points of the "full" clouds per sampled point


def ground_quad(z_m: float, half_size_m: float):
    """A flat square of ground (two triangles) at height ``z_m``, centred under the sensor."""
    h = half_size_m
    v = np.array([[-h, -h, z_m], [h, -h, z_m], [h, h, z_m], [-h, h, z_m]])
    return make_mesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


@lru_cache(maxsize=4)
def _modelnet(root: str, classes: tuple, val_fraction: float) -> dict:
    """voxbench split name -> ModelNet40 of a folder source (see ``modelnet.benchmark_splits``), cached."""
    from voxbench.scenes.modelnet import benchmark_splits

    return benchmark_splits(root, classes=list(classes) or None, val_fraction=val_fraction)


def object_classes(recipe: Recipe) -> tuple[str, ...]:
    """The class names a recipe draws objects from, in the order of ``class_id`` (the same for every split)."""
    o = recipe.objects
    if o.source == "procedural":
        from voxbench.scenes.objects import OBJECT_CLASSES

        unknown = [c for c in o.classes if c not in OBJECT_CLASSES]
        if unknown:
            raise ValueError(f"objects.classes: unknown procedural classes {unknown}; known: {list(OBJECT_CLASSES)}")
        return tuple(o.classes) or tuple(OBJECT_CLASSES)
    splits = _modelnet(o.source, tuple(o.classes), o.modelnet_val_fraction)
    return tuple(sorted(set().union(*(ds.classes for ds in splits.values()))))


def object_source_items(recipe: Recipe, split: str) -> list:
    """The meshes a folder-source recipe draws a split's objects from: list of (class name, Path).

    ``train`` and ``val`` are disjoint parts of ModelNet's ``train/`` meshes, ``test`` its ``test/``.
    Raises ValueError for the procedural source (its meshes are made, not read) or an unknown split.
    """
    o = recipe.objects
    if split not in SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; known: {', '.join(SPLIT_KEYS)}")
    if o.source == "procedural":
        raise ValueError("objects.source is 'procedural': its meshes are generated, there are no files")
    return list(_modelnet(o.source, tuple(o.classes), o.modelnet_val_fraction)[split].items)


def draw_object(recipe: Recipe, split: str, rng: np.random.Generator):
    """An object mesh of ``split`` at the recipe's random scale and orientation, centred, in its own frame.

    Returns (mesh, class_id). A folder source draws from the split's meshes
    (:func:`object_source_items`); the procedural source makes one from ``rng`` (a split's
    units have their own Generators). The mesh is normalised to the unit sphere by its source,
    then scaled per axis by ``scale_min + scale_range * r`` and rotated (yaw, optional tilt).
    """
    o = recipe.objects
    if split not in SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; known: {', '.join(SPLIT_KEYS)}")
    classes = object_classes(recipe)
    if o.source == "procedural":
        from voxbench.scenes.objects import make_object

        class_id = int(rng.integers(len(classes)))
        mesh = make_object(classes[class_id], rng)
    else:
        ds = _modelnet(o.source, tuple(o.classes), o.modelnet_val_fraction)[split]
        mesh, name = ds.load(int(rng.integers(len(ds))))
        class_id = classes.index(name)
    scale = np.asarray(o.scale_min) + np.asarray(o.scale_range) * rng.random(3)
    yaw = rng.uniform(-np.pi, np.pi) if o.random_yaw else 0.0
    tilt = np.deg2rad(o.random_tilt_deg) * rng.standard_normal(2)
    R = Rotation.from_euler("zyx", [yaw, tilt[0], tilt[1]]).as_matrix()
    vertices = exact.rotate(np.asarray(mesh.vertices) * scale, R)
    vertices = vertices - kernels.column_means(vertices) * np.array([1.0, 1.0, 0.0])
    return make_mesh(vertices, mesh.faces), class_id


def sample_surface(mesh, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniformly on a mesh's surface -> ((n, 3) float64, (n,) int64 triangle ids)."""
    tri = np.asarray(mesh.triangles)
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not (np.isfinite(area).all() and area.sum() > 0):
        raise ValueError(
            f"sample_surface: the mesh has no surface to sample ({len(tri)} triangles, total area "
            f"{area.sum():g} m^2: collinear or repeated vertices, or non-finite ones)"
        )
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]), face


def _sample_all(count: int, n: int, key: int) -> np.ndarray:
    """(n,) int64 :func:`sample_per_voxel` of ``count`` points that all lie in one voxel (id 0), without its grouping."""
    one = np.array([0], np.int64)
    return kernels.keyed_sample(
        np.arange(count, dtype=np.int64), one, np.array([count], np.int64), one.astype(np.uint64), n, key
    )[0]


def _object_task(
    recipe: Recipe,
    ref: np.ndarray,
    new: np.ndarray,
    overlap: float,
    t_true: np.ndarray,
    class_id: int,
    rng: np.random.Generator,
    extra: dict,
) -> dict:
    """One object task from the full keyframe and new clouds (object frame == voxel)."""
    from voxbench.voxels import eigen_axes, voxel_statistics

    n = recipe.dataset.points_per_voxel
    lo, hi = kernels.column_bounds(np.concatenate([ref, new]))
    lo, hi = lo - 0.05, hi + 0.05  # the "voxel": a box around the object
    zeros_ref = np.zeros(len(ref), dtype=np.int64)
    zeros_new = np.zeros(len(new), dtype=np.int64)
    s_ref = voxel_statistics(ref, zeros_ref, 1)
    s_new = voxel_statistics(new, zeros_new, 1)
    eigvals, U = eigen_axes(s_ref.cov)
    # The whole object lies inside its voxel, so no axis is cut short by the grid: the ICET
    # rule's test (mean +/- 3 sigma outside the voxel) is about truncation and does not apply.
    L = np.ones((1, 3), dtype=bool)
    i_ref = _sample_all(len(ref), n, draw_key(rng))
    i_new = _sample_all(len(new), n, draw_key(rng))
    origin = s_ref.mean[0]
    p_ref, p_new = ref[i_ref] - origin, new[i_new] - origin
    return {
        "points_ref": p_ref,
        "points_new": p_new,
        "U": U[0],
        "eigvals": eigvals[0],
        "L": L[0],
        "mean_ref": s_ref.mean[0],
        "mean_new": s_new.mean[0],
        "cov_ref": s_ref.cov[0],
        "cov_new": s_new.cov[0],
        "bounds_lo": lo,
        "bounds_hi": hi,
        "center": (lo + hi) / 2,
        "d2d_full": s_ref.mean[0] - s_new.mean[0],
        "d2d_sampled": kernels.column_means(p_ref) - kernels.column_means(p_new),
        "count_ref": len(ref),
        "count_new": len(new),
        "voxel": 0,
        "t_true": t_true,
        "moving_share": 1.0,
        "overlap": overlap,
        "foliage_share": 0.0,
        "range_m": exact.norm(origin),
        "class_id": class_id,
        **extra,
    }


def build_uniform_unit(recipe: Recipe, split: str, index: int) -> Unit:
    """``modelnet-uniform``: two independent uniform surface samples, the new one displaced.

    The "full" distributions are dense samples (``UNIFORM_FULL_FACTOR`` N points, so that
    their means sit within about a centimetre of the surface centroid); the N points an
    estimator sees are drawn from them. D2D is unbiased here up to sampling noise.
    """
    rng = unit_rng(recipe, split, index)
    n = recipe.dataset.points_per_voxel
    mesh, class_id = draw_object(recipe, split, rng)
    ref, _ = sample_surface(mesh, UNIFORM_FULL_FACTOR * n, rng)
    new, _ = sample_surface(mesh, UNIFORM_FULL_FACTOR * n, rng)
    displacement = rng.standard_normal(3) * np.asarray(recipe.motion.translation_sigma_m)
    new = new + displacement
    noise = recipe.motion.surface_noise_m
    if noise > 0:
        ref = ref + rng.normal(0, noise, ref.shape)
        new = new + rng.normal(0, noise, new.shape)
    task = _object_task(
        recipe, ref, new, 1.0, -displacement, class_id, rng, {"incidence_rad": np.nan, "frame": 0, "sweep_smear_m": 0.0}
    )
    task["moving_share"] = 0.0
    values = {k: np.asarray(v)[None] for k, v in task.items()}
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, 1, n), None, {})


def body_truth(trajectory, points: np.ndarray, times_s: np.ndarray, t_ref_s: float) -> np.ndarray:
    """Truth of a moving body's task from its returns' firing times -> (3,) float64, m.

    points: (P, 3) new-scan returns on the body, in the frame the body's ``trajectory``
    (``T_frame_body`` over time) is given in. times_s: (P,) firing time of each return, s.
    t_ref_s: the keyframe's reference time on the body, s (the mean firing time of its returns).

    Return j hit body point ``b_j = T(tau_j)^-1 p_j``; at the reference time that body point was
    at ``T(t_ref) b_j``. The truth is the mean displacement that carries the returns there:
    ``mean_j (T(t_ref) T(tau_j)^-1 p_j - p_j)``. For a body translating at velocity ``v`` it is
    ``v (t_ref - mean(tau_new))``: ``-v dt`` for an instantaneous sensor, and for a rotating
    one the time between the two sweeps' actual hits (at the sweep's seam one scan hits the
    body at the start of its sweep and the other at the end).
    """
    T_ref = trajectory.pose_at(np.array([float(t_ref_s)]))[0]
    unique, which = np.unique(np.asarray(times_s, dtype=np.float64), return_inverse=True)  # a time per column
    # T(t_ref) T(tau)^-1 p = R_ref R_tau^T (p - t_tau) + t_ref
    T_hit = np.ascontiguousarray(trajectory.pose_at(unique), dtype=np.float64)
    points = np.ascontiguousarray(points, dtype=np.float64)
    return kernels.mean_displacement(points, T_hit, which.reshape(-1).astype(np.int64), np.ascontiguousarray(T_ref))


def body_smear(trajectory, times_s: np.ndarray) -> float:
    """How far a body moves while a scan's returns on it fire: the distance its origin travels
    from the first to the last firing time, m (0 for an instantaneous scan)."""
    t = np.asarray(times_s, dtype=np.float64)
    ends = trajectory.pose_at(np.array([t.min(), t.max()]))
    return exact.norm(ends[1, :3, 3] - ends[0, :3, 3])


@dataclass
class ObjectScanPair:
    """The two scans of one ``modelnet-lidar`` task and what made them (keyframe frame = world).

    mesh: the object in its body frame. class_id: index into :func:`object_classes`.
    trajectory: ``T_world_body`` of the object (it translates at ``velocity``, m/s).
    sensor_velocity: (3,) m/s, the sensor's motion (its origin is the world origin at t = 0).
    scans: the keyframe scan (sweep from t = 0) and the new one (from ``dt_s``).
    on_object: per scan, (P,) bool, the returns that hit the object.
    """

    mesh: object
    class_id: int
    trajectory: object
    velocity: np.ndarray
    sensor_velocity: np.ndarray
    scans: list
    on_object: list

    def returns(self, which: int) -> np.ndarray:
        """(P, 3) the object's returns of scan ``which`` (0 keyframe, 1 new) in the world frame, m:
        deskewed into the scan's start frame, then moved by the sensor's known motion."""
        scan = self.scans[which]
        return scan.points_deskewed[self.on_object[which]] + self.sensor_velocity * scan.t0


_GROUND_CASTERS: dict = {}


def object_scene(ground, mesh, trajectory):
    """The scene of an object task: ``ground`` (static, instance 0) and ``mesh`` moving along
    ``trajectory`` (an actor: rays move into its frame, its mesh is never rebuilt).

    The ground's ray caster comes from a per-process pool keyed by the ground's vertices and
    faces (every task of a recipe has the same ground), so a task builds one BVH: its object's.
    """
    from voxbench.scenes.base import SceneBuilder
    from voxbench.sim.raycast import RayCaster, SceneRaycaster

    builder = SceneBuilder("object")
    builder.add(ground, "ground", instance=0)
    builder.add_actor(mesh, trajectory, "object", name="object")
    scene = builder.build()
    key = (np.asarray(scene.mesh.vertices).tobytes(), np.asarray(scene.mesh.faces).tobytes())
    if key not in _GROUND_CASTERS:
        if len(_GROUND_CASTERS) >= 4:
            _GROUND_CASTERS.pop(next(iter(_GROUND_CASTERS)))
        _GROUND_CASTERS[key] = RayCaster(scene.mesh)
    scene.__dict__["_voxbench_raycaster"] = SceneRaycaster(scene, static=_GROUND_CASTERS[key])
    return scene


def scan_object_pair(recipe: Recipe, split: str, index: int, attempts: int = 8, only_object: bool = False):
    """The scans of ``modelnet-lidar`` task ``index`` -> (ObjectScanPair or None, dropped, rng).

    Draws object, placement and motion from the unit's generator and retries (up to
    ``attempts``) while either scan has fewer than ``grid.min_points`` returns on the object.
    The returned generator continues the unit's stream (the task's point sampling uses it).
    only_object: the scans keep only the returns on the object (``simulate_scan(only_actors=True)``:
    the same returns, bit for bit, without the post-processing of the ground's).

    Each scan fires only the beams that can see the object: the columns facing it, and with a
    sensor of ``noise_draws = "per-beam"`` also only the lasers facing it (the ground is still
    cast for those beams; under per-beam draws the returns are the full sweep's, bit for bit).
    """
    from voxbench.scenes.base import LinearMotion
    from voxbench.sim.lidar import beams_facing_box, simulate_scan

    rng = unit_rng(recipe, split, index)
    m = recipe.motion
    sensor = recipe_sensor(recipe)
    per_beam = sensor.noise_draws == "per-beam"
    dropped: dict[str, int] = {}
    for _ in range(attempts):
        mesh, class_id = draw_object(recipe, split, rng)
        distance = rng.uniform(m.min_distance_m, m.max_distance_m)
        azimuth = rng.uniform(-np.pi, np.pi)
        v_lo, v_hi = kernels.column_bounds(np.asarray(mesh.vertices))
        base = np.array([distance * exact.cos(azimuth), distance * exact.sin(azimuth), -sensor.mount_height_m])
        base[2] -= v_lo[2]  # rest on the ground
        velocity = rng.standard_normal(3) * np.asarray(m.velocity_sigma_mps)
        sensor_velocity = (
            rng.standard_normal(3) * np.asarray(m.sensor_velocity_sigma_mps) if m.sensor_moves else np.zeros(3)
        )
        sweep = sensor.sweep_time_s
        # Sensor frame of the keyframe = world frame. The object is an actor: both scans trace
        # the same mesh, with rays moved into its frame (no mesh is rebuilt).
        t_end = m.dt_s + sweep + 1.0
        obj_traj = LinearMotion(base, velocity, -1.0, t_end)
        sen_traj = LinearMotion(np.zeros(3), sensor_velocity, -1.0, t_end)
        scene = object_scene(ground_quad(-sensor.mount_height_m, 2 * m.max_distance_m + 10), mesh, obj_traj)
        # the object's bounding box relative to the sensor, over each sweep (+ 1 mm for float32 rays)
        lo, hi = v_lo + base - 1e-3, v_hi + base + 1e-3
        relative = velocity - sensor_velocity
        firing = sensor.firing_window_s
        scans = []
        for t in (0.0, m.dt_s):
            ends = (relative * t, relative * (t + firing))
            columns, lasers = beams_facing_box(sensor, lo + np.minimum(*ends), hi + np.maximum(*ends))
            if not per_beam:
                lasers = None
            if lasers is not None and len(lasers) == 0:
                break  # no laser can see the object
            scans.append(
                simulate_scan(scene, sensor, sen_traj, t, rng, columns=columns, lasers=lasers, only_actors=only_object)
            )
        on_obj = [s.actor >= 0 for s in scans]
        if len(scans) < 2 or min(int(o.sum()) for o in on_obj) < recipe.grid.min_points:
            dropped["too_few_points"] = dropped.get("too_few_points", 0) + 1
            continue
        return ObjectScanPair(mesh, class_id, obj_traj, velocity, sensor_velocity, scans, on_obj), dropped, rng
    return None, dropped, rng


def build_lidar_object_unit(recipe: Recipe, split: str, index: int, attempts: int = 8) -> Unit:
    """``modelnet-lidar`` (shadowed): an object scanned twice by a LIDAR, moved in between.

    The object stands on the ground at ``min_distance_m..max_distance_m`` from a sensor
    mounted ``mount_height_m`` high, and moves with velocity ``N(0, velocity_sigma_mps^2)``.
    The scans start ``dt_s`` apart (see :func:`scan_object_pair`). Each scan only sees the
    faces turned to the sensor, so the two clouds cover different parts of the object: the
    D2D mean estimate is biased. The truth comes from the returns' firing times
    (:func:`body_truth`): the keyframe's reference time is the mean firing time of its
    returns on the object, and ``t_true`` carries the new returns to where the same body
    points were then. ``sweep_smear_m`` is how far the object moves while either scan fires
    on it (:func:`body_smear`; 0 for a ``global_shutter`` sensor).
    """
    n = recipe.dataset.points_per_voxel
    pair, dropped, rng = scan_object_pair(recipe, split, index, attempts, only_object=True)
    if pair is None:
        return empty_unit(n, False, dropped)
    scans, on_obj = pair.scans, pair.on_object
    ref, new = pair.returns(0), pair.returns(1)
    k_ref = surface_keys(scans[0].triangle[on_obj[0]], scans[0].actor[on_obj[0]])
    k_new = surface_keys(scans[1].triangle[on_obj[1]], scans[1].actor[on_obj[1]])
    overlap = float(np.isin(k_ref, k_new).mean())
    tau_ref, tau_new = scans[0].time_s[on_obj[0]], scans[1].time_s[on_obj[1]]
    t_true = body_truth(pair.trajectory, new, tau_new, float(tau_ref.mean()))
    smear = max(body_smear(pair.trajectory, tau_ref), body_smear(pair.trajectory, tau_new))
    extra = {"incidence_rad": float(scans[0].incidence_rad[on_obj[0]].mean()), "frame": 0, "sweep_smear_m": smear}
    task = _object_task(recipe, ref, new, overlap, t_true, pair.class_id, rng, extra)
    values = {k: np.asarray(v)[None] for k, v in task.items()}
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, 1, n), None, dropped)


def object_metadata(recipe: Recipe) -> dict:
    """The dataset metadata fields of an object family: the class names, in the order of ``class_id``."""
    return {"class_names": list(object_classes(recipe))}
