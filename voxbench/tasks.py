"""Per-voxel registration tasks built from scans: the benchmark's definition in one place.

A *unit* is the smallest deterministic piece of a dataset: one object task for the
ModelNet40-style families, one scan pair (all its voxels) for the scene family. Its
random numbers come from ``SeedSequence(recipe seed, spawn_key=(split, index))``, so a
dataset is the same whatever the number of workers or the order units are built in.

Scene family, one scan pair, top to bottom (see :func:`build_scene_unit`):
scene -> trajectory -> keyframe and new scans -> place the new scan by the true pose
composed with a known perturbation -> voxelise the keyframe -> put the new scan's points
in the same voxels -> statistics, ``U``, ``L`` -> drop thin voxels -> sample N points
per voxel -> truth, D2D estimates, bias label, causes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench import d2d
from voxbench.data.schema import TASK_FIELDS, FRAME_FIELDS
from voxbench.recipes import Recipe
from voxbench.scenes.base import FOLIAGE_CLASS_IDS, SEMANTIC_ID, make_pose

SPLIT_KEYS = {"train": 0, "val": 1, "test": 2}
# Stream ids inside a unit's SeedSequence, so that adding a draw in one place never
# shifts the random numbers of another.
UNIFORM_FULL_FACTOR = 100  # modelnet-uniform: points of the "full" clouds per sampled point
_SCENE_STREAM, _TRAJECTORY_STREAM, _SCAN_STREAM, _UNIT_STREAM = 0, 1, 2, 3


@dataclass
class Unit:
    """The tasks of one unit. ``frames`` is None for object families.

    tasks: field name -> (B, ...) array, one entry per field of ``TASK_FIELDS``.
    frames: field name -> (1, ...) array per field of ``FRAME_FIELDS``, or None.
    dropped: reason -> number of candidate tasks (voxels or objects) dropped.
    """

    tasks: dict
    frames: dict | None
    dropped: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.tasks["t_true"])


def unit_rng(recipe: Recipe, split: str, index: int, stream: int = _UNIT_STREAM) -> np.random.Generator:
    """The Generator of one unit (or of one shared resource, e.g. a sequence's scene)."""
    ss = np.random.SeedSequence(recipe.dataset.seed, spawn_key=(SPLIT_KEYS[split], stream, int(index)))
    return np.random.default_rng(ss)


# --------------------------------------------------------------------------------------
# Sampling and statistics shared by all families
# --------------------------------------------------------------------------------------


def sample_per_voxel(voxel_of: np.ndarray, voxels: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` points drawn from each of ``voxels``.

    voxel_of: (P,) int, voxel of each point (-1: none). voxels: (V,) int, voxel ids to sample.
    Returns (V, n) int64 indices into the points. A voxel with at least ``n`` points is
    sampled without replacement; a smaller one keeps all its points and fills the rest
    by drawing with replacement (its count is stored, so estimators can tell).
    """
    voxels = np.asarray(voxels, dtype=np.int64)
    pos = np.full(int(max(voxel_of.max(initial=-1), voxels.max(initial=-1))) + 2, -1, dtype=np.int64)
    pos[voxels] = np.arange(len(voxels))
    slot = np.where(voxel_of >= 0, pos[np.maximum(voxel_of, 0)], -1)
    member = np.flatnonzero(slot >= 0)
    # random order inside each voxel: sort by slot + U[0, 1) (one float sort; the same order
    # as a lexsort by (slot, random), at a fraction of its cost)
    order = member[np.argsort(slot[member] + rng.random(len(member)))]
    counts = np.bincount(slot[member], minlength=len(voxels))
    if np.any(counts == 0):
        raise ValueError("sample_per_voxel: a requested voxel has no points")
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    k = np.arange(n)[None, :]
    fill = (rng.random((len(voxels), n)) * counts[:, None]).astype(np.int64)
    within = np.where(k < counts[:, None], k, fill)
    return order[starts[:, None] + within]


def grouped_mean(values: np.ndarray, voxel_of: np.ndarray, n_voxels: int) -> np.ndarray:
    """Mean of ``values`` (P,) per voxel (-1 ignored) -> (V,) float64, NaN where empty."""
    ok = voxel_of >= 0
    s = np.bincount(voxel_of[ok], weights=values[ok].astype(np.float64), minlength=n_voxels)
    c = np.bincount(voxel_of[ok], minlength=n_voxels)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s / c


def dominant_label(labels: np.ndarray, voxel_of: np.ndarray, n_voxels: int, n_labels: int) -> np.ndarray:
    """Most frequent label per voxel -> (V,) int64 (ties to the smaller id)."""
    ok = voxel_of >= 0
    table = np.bincount(voxel_of[ok] * n_labels + labels[ok].astype(np.int64), minlength=n_voxels * n_labels)
    return table.reshape(n_voxels, n_labels).argmax(axis=1)


def surface_keys(triangle: np.ndarray, actor: np.ndarray) -> np.ndarray:
    """An int64 key per return naming the surface hit: the triangle, of the static mesh or of an actor."""
    return (actor.astype(np.int64) + 1) << 40 | triangle.astype(np.int64)


def ground_quad(z_m: float, half_size_m: float):
    """A flat square of ground (two triangles) at height ``z_m``, centred under the sensor."""
    import trimesh

    h = half_size_m
    v = np.array([[-h, -h, z_m], [h, -h, z_m], [h, h, z_m], [-h, h, z_m]])
    return trimesh.Trimesh(v, np.array([[0, 1, 2], [0, 2, 3]]), process=False)


def fill_labels(tasks: dict, threshold_m: float) -> None:
    """Compute the derived truth fields in place: errors (full and compact) and the bias label."""
    U, L, t = tasks["U"], tasks["L"], tasks["t_true"]
    tasks["err_full"] = tasks["d2d_full"] - t
    tasks["err_sampled"] = tasks["d2d_sampled"] - t
    tasks["err_full_compact"] = d2d.compact(tasks["err_full"], U, L)
    tasks["err_sampled_compact"] = d2d.compact(tasks["err_sampled"], U, L)
    tasks["bias_label"] = d2d.bias_label(tasks["d2d_full"], t, U, L, threshold_m)


def finish_tasks(values: dict, n_tasks: int, n_points: int) -> dict:
    """Cast ``values`` to the schema's dtypes and check every field is present."""
    out = {}
    for f in TASK_FIELDS:
        if f.name not in values:
            raise KeyError(f"task builder did not set field {f.name!r}")
        a = np.asarray(values[f.name]).astype(f.dtype, copy=False)
        out[f.name] = a.reshape((n_tasks, *f.concrete_shape(n_points)))
    return out


def empty_unit(n_points: int, with_frames: bool, dropped: dict) -> Unit:
    """A unit with no task (everything dropped)."""
    from voxbench.data.schema import empty_tasks

    frames = {f.name: np.zeros((0, *f.concrete_shape(n_points)), f.dtype) for f in FRAME_FIELDS} if with_frames else None
    return Unit(empty_tasks(0, n_points), frames, dropped)


# --------------------------------------------------------------------------------------
# Object families (the paper's Experiment I)
# --------------------------------------------------------------------------------------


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
    vertices = (np.asarray(mesh.vertices) * scale) @ R.T
    mesh = mesh.copy()
    mesh.vertices = vertices - vertices.mean(axis=0) * np.array([1.0, 1.0, 0.0])
    return mesh, class_id


def sample_surface(mesh, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniformly on a mesh's surface -> ((n, 3) float64, (n,) int64 triangle ids)."""
    tri = np.asarray(mesh.triangles)
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]), face


def _object_task(recipe: Recipe, ref: np.ndarray, new: np.ndarray, overlap: float, t_true: np.ndarray,
                 class_id: int, rng: np.random.Generator, extra: dict) -> dict:
    """One object task from the full keyframe and new clouds (object frame == voxel)."""
    from voxbench.voxels import eigen_axes, voxel_statistics

    n = recipe.dataset.points_per_voxel
    both = np.concatenate([ref, new])
    lo, hi = both.min(axis=0) - 0.05, both.max(axis=0) + 0.05  # the "voxel": a box around the object
    zeros_ref = np.zeros(len(ref), dtype=np.int64)
    zeros_new = np.zeros(len(new), dtype=np.int64)
    s_ref = voxel_statistics(ref, zeros_ref, 1)
    s_new = voxel_statistics(new, zeros_new, 1)
    eigvals, U = eigen_axes(s_ref.cov)
    # The whole object lies inside its voxel, so no axis is cut short by the grid: the ICET
    # rule's test (mean +/- 3 sigma outside the voxel) is about truncation and does not apply.
    L = np.ones((1, 3), dtype=bool)
    i_ref = sample_per_voxel(zeros_ref, np.array([0]), n, rng)[0]
    i_new = sample_per_voxel(zeros_new, np.array([0]), n, rng)[0]
    origin = s_ref.mean[0]
    p_ref, p_new = ref[i_ref] - origin, new[i_new] - origin
    return {
        "points_ref": p_ref, "points_new": p_new, "U": U[0], "eigvals": eigvals[0], "L": L[0],
        "mean_ref": s_ref.mean[0], "mean_new": s_new.mean[0], "cov_ref": s_ref.cov[0], "cov_new": s_new.cov[0],
        "bounds_lo": lo, "bounds_hi": hi, "center": (lo + hi) / 2,
        "d2d_full": s_ref.mean[0] - s_new.mean[0], "d2d_sampled": p_ref.mean(axis=0) - p_new.mean(axis=0),
        "count_ref": len(ref), "count_new": len(new), "voxel": 0, "t_true": t_true,
        "moving_share": 1.0, "overlap": overlap, "foliage_share": 0.0,
        "range_m": float(np.linalg.norm(origin)), "class_id": class_id, **extra,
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
    task = _object_task(recipe, ref, new, 1.0, -displacement, class_id, rng,
                        {"incidence_rad": np.nan, "frame": 0, "sweep_smear_m": 0.0})
    task["moving_share"] = 0.0
    values = {k: np.asarray(v)[None] for k, v in task.items()}
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, 1, n), None, {})


@lru_cache(maxsize=2)
def _sensor(recipe_text: str, preset: str, overrides_items: tuple):
    from voxbench.sim.sensors import LidarModel

    return LidarModel.preset(preset, **dict(overrides_items))


def recipe_sensor(recipe: Recipe):
    """The recipe's LidarModel (cached per recipe)."""
    return _sensor(recipe.text, recipe.sensor.preset, tuple(sorted(recipe.sensor.overrides.items())))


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
    T_hit = trajectory.pose_at(np.asarray(times_s, dtype=np.float64))
    # T(t_ref) T(tau)^-1 p = R_ref R_tau^T (p - t_tau) + t_ref
    local = np.einsum("pji,pj->pi", T_hit[:, :3, :3], points - T_hit[:, :3, 3])
    at_ref = local @ T_ref[:3, :3].T + T_ref[:3, 3]
    return (at_ref - points).mean(axis=0)


def body_smear(trajectory, times_s: np.ndarray) -> float:
    """How far a body moves while a scan's returns on it fire: the distance its origin travels
    from the first to the last firing time, m (0 for an instantaneous scan)."""
    t = np.asarray(times_s, dtype=np.float64)
    ends = trajectory.pose_at(np.array([t.min(), t.max()]))
    return float(np.linalg.norm(ends[1, :3, 3] - ends[0, :3, 3]))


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


def scan_object_pair(recipe: Recipe, split: str, index: int, attempts: int = 8):
    """The scans of ``modelnet-lidar`` task ``index`` -> (ObjectScanPair or None, dropped, rng).

    Draws object, placement and motion from the unit's generator and retries (up to
    ``attempts``) while either scan has fewer than ``grid.min_points`` returns on the object.
    The returned generator continues the unit's stream (the task's point sampling uses it).
    """
    from voxbench.scenes.base import SceneBuilder, Trajectory
    from voxbench.sim.lidar import columns_facing, simulate_scan

    rng = unit_rng(recipe, split, index)
    m = recipe.motion
    sensor = recipe_sensor(recipe)
    dropped: dict[str, int] = {}
    for _ in range(attempts):
        mesh, class_id = draw_object(recipe, split, rng)
        distance = rng.uniform(m.min_distance_m, m.max_distance_m)
        azimuth = rng.uniform(-np.pi, np.pi)
        base = np.array([distance * np.cos(azimuth), distance * np.sin(azimuth), -sensor.mount_height_m])
        base[2] -= np.asarray(mesh.vertices)[:, 2].min()  # rest on the ground
        velocity = rng.standard_normal(3) * np.asarray(m.velocity_sigma_mps)
        sensor_velocity = rng.standard_normal(3) * np.asarray(m.sensor_velocity_sigma_mps) if m.sensor_moves else np.zeros(3)
        sweep = sensor.sweep_time_s
        # Sensor frame of the keyframe = world frame. The object is an actor: both scans trace
        # the same mesh, with rays moved into its frame (no mesh is rebuilt).
        times = np.array([-1.0, m.dt_s + sweep + 1.0])
        obj_traj = Trajectory(times, [make_pose(translation=base + velocity * t) for t in times])
        sen_traj = Trajectory(times, [make_pose(translation=sensor_velocity * t) for t in times])
        builder = SceneBuilder("object")
        builder.add(ground_quad(-sensor.mount_height_m, 2 * m.max_distance_m + 10), "ground", instance=0)
        builder.add_actor(mesh, obj_traj, "object", name="object")
        scene = builder.build()
        # fire only the columns that can see the object (at either scan, wherever it moves)
        reach = np.linalg.norm(np.asarray(mesh.vertices)[:, :2], axis=1).max() + np.linalg.norm(
            (velocity - sensor_velocity)[:2]) * (m.dt_s + 2 * sweep)
        window = columns_facing(sensor, azimuth, float(np.arcsin(reach / distance))) if reach < 0.95 * distance else None
        scans = [simulate_scan(scene, sensor, sen_traj, t, rng, columns=window) for t in (0.0, m.dt_s)]
        on_obj = [s.actor >= 0 for s in scans]
        if min(int(o.sum()) for o in on_obj) < recipe.grid.min_points:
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
    pair, dropped, rng = scan_object_pair(recipe, split, index, attempts)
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


# --------------------------------------------------------------------------------------
# Scene family (forest, city, residential: the paper's Experiment II and KITTI voxels)
# --------------------------------------------------------------------------------------


_SCENE_CACHE: dict = {}


def _build_scene_and_trajectory(recipe: Recipe, split: str, sequence: int):
    from voxbench.recipes import scene_generator
    from voxbench.scenes.trajectories import drive_scene

    sc = recipe.scene
    make = scene_generator(sc.generator)
    scene_seed = int(unit_rng(recipe, split, sequence, _SCENE_STREAM).integers(2**31))
    scene = make(scene_seed, **sc.params)
    duration = sc.start_s + (sc.frames_per_sequence + sc.frame_stride + 1) / sc.scan_rate_hz  # + one sweep
    speed = sc.speed_mps[0] if sc.speed_mps[0] == sc.speed_mps[1] else tuple(sc.speed_mps)
    # along the road, in the ego lane, at the road's height (the scene's info says where those are)
    trajectory = drive_scene(scene, duration, speed_profile_mps=speed, mount_height_m=recipe_sensor(recipe).mount_height_m,
                             rng=unit_rng(recipe, split, sequence, _TRAJECTORY_STREAM))
    return scene, trajectory


def scene_and_trajectory(recipe: Recipe, split: str, sequence: int):
    """The scene and sensor trajectory of one sequence (built once per process and cached)."""
    key = (recipe.text, split, sequence)
    if key not in _SCENE_CACHE:
        if len(_SCENE_CACHE) >= 2:  # a worker moves through sequences in order: keep the latest
            _SCENE_CACHE.pop(next(iter(_SCENE_CACHE)))
        _SCENE_CACHE[key] = _build_scene_and_trajectory(recipe, split, sequence)
    return _SCENE_CACHE[key]


_SCAN_CACHE: dict = {}


def sequence_scan(recipe: Recipe, split: str, sequence: int, scan_index: int):
    """Scan ``scan_index`` of a sequence; its noise comes from its own stream, so the scan is
    the same whether it serves as a keyframe or as a new scan."""
    key = (recipe.text, split, sequence, scan_index)
    if key not in _SCAN_CACHE:
        from voxbench.sim.lidar import simulate_scan

        scene, trajectory = scene_and_trajectory(recipe, split, sequence)
        stream = _SCAN_STREAM + 1000 * (1 + sequence)
        rng = unit_rng(recipe, split, scan_index, stream)
        t0 = recipe.scene.start_s + scan_index / recipe.scene.scan_rate_hz
        if len(_SCAN_CACHE) > 4:
            _SCAN_CACHE.pop(next(iter(_SCAN_CACHE)))
        _SCAN_CACHE[key] = simulate_scan(scene, recipe_sensor(recipe), trajectory, t0, rng)
    return _SCAN_CACHE[key]


def make_grid(recipe: Recipe):
    """The recipe's voxel grid."""
    from voxbench.voxels import CartesianGrid, SphericalGrid

    g = recipe.grid
    if g.kind == "cartesian":
        return CartesianGrid(edge_m=g.edge_m, min_points=g.min_points)
    return SphericalGrid(fid=g.fid, elevation_span_rad=(np.deg2rad(g.elevation_min_deg), np.deg2rad(g.elevation_max_deg)),
                         min_range_m=g.min_range_m, gap_m=g.gap_m, pad_m=g.pad_m, min_points=g.min_points)


def random_perturbation(sigma_t_m, sigma_rot_deg, rng: np.random.Generator) -> np.ndarray:
    """A small random rigid transform (4, 4): translation ~ N(0, sigma_t^2), roll/pitch/yaw ~ N(0, sigma^2)."""
    rot = Rotation.from_euler("xyz", np.deg2rad(np.asarray(sigma_rot_deg) * rng.standard_normal(3))).as_matrix()
    return make_pose(rot, np.asarray(sigma_t_m) * rng.standard_normal(3))


def perturbed_placement(T_keyframe_new: np.ndarray, T_perturbation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the new scan is placed, and the correction that undoes the perturbation.

    T_keyframe_new: (4, 4) true pose of the new sensor in the keyframe frame.
    T_perturbation: (4, 4) initial-estimate error, applied in the new sensor's frame.
    Returns ``T_init = T_keyframe_new @ T_perturbation`` (the pose the new scan is placed by)
    and ``T_correction`` with ``T_correction @ T_init = T_keyframe_new``: applied to the
    placed points (keyframe frame), it aligns them with the keyframe.
    """
    T_init = T_keyframe_new @ T_perturbation
    return T_init, T_keyframe_new @ np.linalg.inv(T_init)


def translation_at(T_correction: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Displacement (B, 3) that ``T_correction`` gives each of ``points`` (B, 3): R p + t - p.

    At a voxel's new-scan mean this is ``t_true``: adding it to the new points moves
    their mean exactly where the rigid correction moves it.
    """
    return points @ T_correction[:3, :3].T + T_correction[:3, 3] - points


def scan_smear(scan, scene, trajectory, voxel_of: np.ndarray, n_voxels: int) -> np.ndarray:
    """Sweep smear of each voxel in one scan -> (V,) float64, m.

    The firing window of the voxel's returns (last minus first ``time_s``) times the largest
    speed, relative to the sensor, of what they hit: the sensor's own speed for static
    geometry (the scan's ``points`` are not motion compensated), ``|v_actor - v_sensor|`` on
    moving actors. Rotation of the sensor during the window is not counted. 0 where the
    voxel has no return in this scan. voxel_of: (P,) int, voxel of each return (-1: none).
    """
    col_times = scan.sensor.column_times_s(scan.t0)
    v_sensor = trajectory.velocity_at(col_times)  # (C, 3)
    speed = np.linalg.norm(v_sensor, axis=1)[scan.column]
    for a in np.unique(scan.actor[scan.actor >= 0]):
        on = scan.actor == a
        v_actor = scene.actors[int(a)].trajectory.velocity_at(col_times)
        speed[on] = np.linalg.norm((v_actor - v_sensor)[scan.column[on]], axis=1)
    ok = voxel_of >= 0
    first = np.full(n_voxels, np.inf)
    last = np.full(n_voxels, -np.inf)
    fastest = np.zeros(n_voxels)
    np.minimum.at(first, voxel_of[ok], scan.time_s[ok])
    np.maximum.at(last, voxel_of[ok], scan.time_s[ok])
    np.maximum.at(fastest, voxel_of[ok], speed[ok])
    return np.where(last >= first, (last - first) * fastest, 0.0)


def build_scene_unit(recipe: Recipe, split: str, index: int) -> Unit:
    """One scan pair of a sequence, cut into keyframe voxels (see the module docstring)."""
    from voxbench.voxels import compact_mask, eigen_axes, voxel_statistics

    sc, n = recipe.scene, recipe.dataset.points_per_voxel
    sequence, k = divmod(index, sc.frames_per_sequence)
    rng = unit_rng(recipe, split, index)
    # scene, trajectory and the two scans
    scene, trajectory = scene_and_trajectory(recipe, split, sequence)
    key, new = sequence_scan(recipe, split, sequence, k), sequence_scan(recipe, split, sequence, k + sc.frame_stride)
    # place the new scan in the keyframe frame by the true pose composed with a perturbation
    T_key_new = np.linalg.inv(key.pose) @ new.pose
    T_pert = random_perturbation(recipe.perturbation.translation_sigma_m, recipe.perturbation.rotation_sigma_deg, rng)
    T_init, T_corr = perturbed_placement(T_key_new, T_pert)
    x_ref = key.points
    x_new = new.points @ T_init[:3, :3].T + T_init[:3, 3]
    # voxelise the keyframe, put the new scan in the same voxels
    vox = make_grid(recipe).fit(x_ref)
    vox_new = vox.assign(x_new)
    n_vox = len(vox.centers)
    s_ref = voxel_statistics(x_ref, vox.voxel_of, n_vox)
    s_new = voxel_statistics(x_new, vox_new, n_vox)
    # keep voxels with enough points in both scans
    keep = np.flatnonzero((s_ref.count >= recipe.grid.min_points) & (s_new.count >= recipe.grid.min_points))
    dropped = {"too_few_points": int(n_vox - len(keep))}
    frame_row = {
        "T_correction": T_corr, "T_world_keyframe": key.pose, "T_world_new": new.pose, "T_perturbation": T_pert,
        "time_s": recipe.scene.start_s + k / sc.scan_rate_hz,
        "speed_mps": float(np.linalg.norm(trajectory.velocity_at([recipe.scene.start_s + k / sc.scan_rate_hz])[0])),
        "n_voxels": len(keep), "n_dropped": dropped["too_few_points"], "sequence": sequence,
    }
    frames = {f.name: np.asarray(frame_row[f.name], dtype=f.dtype).reshape(1, *f.concrete_shape(n)) for f in FRAME_FIELDS}
    if len(keep) == 0:
        unit = empty_unit(n, True, dropped)
        unit.frames = frames
        return unit
    eigvals, U = eigen_axes(s_ref.cov[keep])
    mean_ref, mean_new = s_ref.mean[keep], s_new.mean[keep]
    L = compact_mask(vox.subset(keep), mean_ref, eigvals, U)
    # sample N points per voxel in each scan, in the voxel-local frame
    i_ref = sample_per_voxel(vox.voxel_of, keep, n, rng)
    i_new = sample_per_voxel(vox_new, keep, n, rng)
    p_ref = x_ref[i_ref] - mean_ref[:, None, :]
    p_new = x_new[i_new] - mean_ref[:, None, :]
    # truth: the correction's displacement at the new points' mean
    t_true = translation_at(T_corr, mean_new)
    # causes
    remap = np.full(n_vox, -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    v_ref, v_new = remap[np.maximum(vox.voxel_of, 0)], remap[np.maximum(vox_new, 0)]
    v_ref[vox.voxel_of < 0] = -1
    v_new[vox_new < 0] = -1
    both_v = np.concatenate([v_ref, v_new])
    moving = np.concatenate([key.actor >= 0, new.actor >= 0]).astype(np.float64)
    foliage = np.isin(np.concatenate([key.semantic, new.semantic]), list(FOLIAGE_CLASS_IDS)).astype(np.float64)
    seen_again = np.isin(surface_keys(key.triangle, key.actor), surface_keys(new.triangle, new.actor)).astype(np.float64)
    values = {
        "points_ref": p_ref, "points_new": p_new, "U": U, "eigvals": eigvals, "L": L,
        "mean_ref": mean_ref, "mean_new": mean_new, "cov_ref": s_ref.cov[keep], "cov_new": s_new.cov[keep],
        "bounds_lo": vox.bounds_lo[keep], "bounds_hi": vox.bounds_hi[keep], "center": vox.centers[keep],
        "d2d_full": d2d.d2d_estimate(mean_ref, mean_new),
        "d2d_sampled": p_ref.mean(axis=1) - p_new.mean(axis=1),
        "count_ref": s_ref.count[keep], "count_new": s_new.count[keep],
        "frame": np.zeros(len(keep)), "voxel": keep, "t_true": t_true,
        "moving_share": grouped_mean(moving, both_v, len(keep)),
        "overlap": grouped_mean(seen_again, v_ref, len(keep)),
        "foliage_share": grouped_mean(foliage, both_v, len(keep)),
        "range_m": np.linalg.norm(mean_ref, axis=1),
        "incidence_rad": grouped_mean(key.incidence_rad, v_ref, len(keep)),
        "class_id": dominant_label(key.semantic, v_ref, len(keep), len(SEMANTIC_ID)),
        "sweep_smear_m": np.maximum(scan_smear(key, scene, trajectory, v_ref, len(keep)),
                                    scan_smear(new, scene, trajectory, v_new, len(keep))),
    }
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, len(keep), n), frames, dropped)


BUILDERS = {
    "modelnet-uniform": build_uniform_unit,
    "modelnet-lidar": build_lidar_object_unit,
    "scene": build_scene_unit,
}


def build_unit(recipe: Recipe, split: str, unit_index: int) -> Unit:
    """Build unit ``unit_index`` of ``split`` (deterministic from the recipe's seed)."""
    if split not in SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; expected one of {list(SPLIT_KEYS)}")
    return BUILDERS[recipe.dataset.family](recipe, split, unit_index)


def concatenate_units(units: list[Unit], n_points: int, with_frames: bool) -> Unit:
    """Concatenate units into one shard; ``frame`` becomes the shard-local frame index
    (scene family) or the shard-local task index (object families)."""
    tasks = {f.name: np.concatenate([u.tasks[f.name] for u in units]) for f in TASK_FIELDS}
    if with_frames:
        frame_ids = np.concatenate([np.full(len(u), i, dtype=np.int32) for i, u in enumerate(units)])
        frames = {f.name: np.concatenate([u.frames[f.name] for u in units]) for f in FRAME_FIELDS}
    else:
        frame_ids = np.arange(len(tasks["t_true"]), dtype=np.int32)
        frames = None
    tasks["frame"] = frame_ids
    dropped: dict[str, int] = {}
    for u in units:
        for reason, count in u.dropped.items():
            dropped[reason] = dropped.get(reason, 0) + count
    return Unit(tasks, frames, dropped)
