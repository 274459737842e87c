"""Per-voxel registration tasks built from scans: the benchmark's definition in one place.

A *unit* is the smallest deterministic piece of a dataset: one object task for the
ModelNet40-style families, one scan pair (all its voxels) for the scene family. Its
random numbers come from ``SeedSequence(recipe seed, spawn_key=(split, stream, index))``,
one stream per use (a scene's layout, its trajectory, each scan's noise, a pair's
perturbations, the sampling), so a dataset is the same whatever the number of workers or the
order units are built in, and a draw added in one place shifts no other.

Scene family, one scan pair, top to bottom (see :func:`scan_pair` and :func:`build_scene_unit`):
scene -> trajectory -> keyframe and new scans -> motion compensation (``scene.compensation``)
-> voxelise the keyframe -> place the new scan where a converged solver sees it (the true
pose composed with a small residual perturbation) -> put its points in the keyframe's voxels
-> statistics, ``U``, ``L`` -> drop thin voxels -> sample N points per voxel -> truth, D2D
estimates, bias label, causes.

Reference times of the scene family. Every scan is expressed in the sensor frame at the
start of its sweep, ``Scan.t0`` (= ``scene.start_s + k / scene.scan_rate_hz`` for scan k),
and every pose of the frames table (``T_world_keyframe``, ``T_world_new``, hence
``T_keyframe_new`` and the truth) is the sensor pose at that time, whatever the mode:

- ``none``: the raw sweep (``Scan.points``). Each return is range x beam direction in the
  sensor frame *at its own firing time*, collected into the t0 frame uncorrected; only the
  returns fired at t0 are where the frame says. Static geometry is smeared by the sensor's
  motion since t0 (about ``speed * (time_s - t0)`` along the travel, up to one sweep).
- ``ego``: each return moved by the sensor's true motion from its firing time to t0
  (``Scan.points_deskewed``): static geometry is exact (up to range noise), moving actors
  stay smeared by their own motion during the sweep. KITTI odometry's processing.
- ``constant-velocity``: the sensor's motion over the sweep modelled as the constant twist
  ``log(T(t0 - dt)^-1 T(t0)) / dt`` (true poses of the previous scan and this one, ``dt`` one
  scan interval), a return fired at ``t0 + s`` moved by ``exp(s * twist)``: exact at t0 and
  for a constant twist; otherwise it carries the error of the change in speed or yaw rate
  since the last interval, growing over the sweep. KISS-ICP deskews with the same model (from
  its last two estimated poses) to the middle of the sweep instead; the two clouds differ by
  one rigid transform (the model's motion over half a sweep), so they have the same shape, and
  anchoring at t0 keeps the frames table's poses the truth of every mode.

Per-voxel scene tasks are cut where the voxel filter sees them, near convergence (the paper
runs it from ICET's iteration 7): the new scan is placed by ``T_keyframe_new @ T_residual``,
``T_residual`` a random error of converged size (``perturbation.residual_*``), and ``t_true``
is the displacement of the residual correction at each voxel's new-scan mean. The scan-level
initial estimate ``T_init = T_keyframe_new @ T_perturbation`` (``perturbation.translation_sigma_m``,
``rotation_sigma_deg``), where a scan solve starts, is in the frames table and in
:class:`ScanPair`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench import d2d, exact, kernels
from voxbench.data.schema import TASK_FIELDS, FRAME_FIELDS
from voxbench.recipes import Recipe
from voxbench.sampling import draw_key, sample_per_voxel  # noqa: F401 - tasks.sample_per_voxel is public
from voxbench.pose import make_pose, se3_exp, se3_log
from voxbench.scenes.base import FOLIAGE_CLASS_IDS, SEMANTIC_ID
from voxbench.scenes.geometry import mesh as make_mesh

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
    h = half_size_m
    v = np.array([[-h, -h, z_m], [h, -h, z_m], [h, h, z_m], [-h, h, z_m]])
    return make_mesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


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

    frames = (
        {f.name: np.zeros((0, *f.concrete_shape(n_points)), f.dtype) for f in FRAME_FIELDS} if with_frames else None
    )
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


# --------------------------------------------------------------------------------------
# Scene family (forest, city, residential: the paper's Experiment II and KITTI voxels)
# --------------------------------------------------------------------------------------


_SCENE_CACHE: dict = {}


def _build_scene_and_trajectory(recipe: Recipe, split: str, sequence: int):
    from voxbench.scenes.registry import scene_generator
    from voxbench.scenes.trajectories import drive_scene

    sc = recipe.scene
    make = scene_generator(sc.generator)
    scene_seed = int(unit_rng(recipe, split, sequence, _SCENE_STREAM).integers(2**31))
    scene = make(scene_seed, **sc.params)
    duration = sc.start_s + (sc.frames_per_sequence + sc.frame_stride + 1) / sc.scan_rate_hz  # + one sweep
    speed = sc.speed_mps[0] if sc.speed_mps[0] == sc.speed_mps[1] else tuple(sc.speed_mps)
    # along the road, in the ego lane, at the road's height (the scene's info says where those are)
    trajectory = drive_scene(
        scene,
        duration,
        speed_profile_mps=speed,
        mount_height_m=recipe_sensor(recipe).mount_height_m,
        rng=unit_rng(recipe, split, sequence, _TRAJECTORY_STREAM),
    )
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
    return SphericalGrid(
        fid=g.fid,
        elevation_span_rad=(np.deg2rad(g.elevation_min_deg), np.deg2rad(g.elevation_max_deg)),
        min_range_m=g.min_range_m,
        gap_m=g.gap_m,
        pad_m=g.pad_m,
        min_points=g.min_points,
    )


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
    T_init = exact.matmul(T_keyframe_new, T_perturbation)
    return T_init, exact.matmul(T_keyframe_new, exact.rigid_inverse(T_init))


def translation_at(T_correction: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Displacement (B, 3) that ``T_correction`` gives each of ``points`` (B, 3): R p + t - p.

    At a voxel's new-scan mean this is ``t_true``: adding it to the new points moves
    their mean exactly where the rigid correction moves it.
    """
    return exact.transform(points, T_correction) - points


def constant_velocity_twist(trajectory, t0: float, interval_s: float) -> np.ndarray:
    """KISS-ICP's constant-velocity model of the motion over the sweep starting at ``t0`` -> (6,) per second.

    The relative pose between the true sensor poses at ``t0 - interval_s`` (the previous scan)
    and ``t0``, as a twist ``(v (3,) m/s, omega (3,) rad/s)`` in the sensor frame at ``t0``:
    ``log(T(t0 - interval)^-1 T(t0)) / interval``. The sensor at ``t0 + s`` is modelled at
    ``T(t0) exp(s * twist)``.
    """
    T_prev, T_now = trajectory.pose_at(np.array([t0 - interval_s, t0]))
    return se3_log(exact.matmul(exact.rigid_inverse(T_prev), T_now)) / interval_s


def compensation_poses(scan, trajectory, mode: str, interval_s: float) -> np.ndarray:
    """Pose of the sensor at each column's firing time in the frame at ``scan.t0``, as ``mode`` models it.

    Returns (C, 4, 4) float64 ``T_t0_column``: identity for ``"none"`` (no compensation), the true
    relative pose for ``"ego"``, ``exp((time - t0) * twist)`` for ``"constant-velocity"``
    (:func:`constant_velocity_twist`; ``interval_s``: the scan interval, s). A return of column c
    reported at ``p`` (sensor frame at its firing time) is compensated to ``T_t0_column[c] p``.
    """
    from voxbench.sim.lidar import column_poses

    times = scan.sensor.column_times_s(scan.t0)
    if mode == "none":
        return np.tile(np.eye(4), (len(times), 1, 1))
    if mode == "ego":
        return exact.matmul(exact.rigid_inverse(scan.pose), column_poses(trajectory, times))
    if mode == "constant-velocity":
        twist = constant_velocity_twist(trajectory, scan.t0, interval_s)
        return se3_exp((times - scan.t0)[:, None] * twist[None, :])
    raise ValueError(f"scene.compensation must be one of none, ego, constant-velocity, got {mode!r}")


def compensated_points(scan, trajectory, mode: str, interval_s: float) -> np.ndarray:
    """A scan's returns motion compensated by ``mode`` -> (P, 3) float64, sensor frame at ``scan.t0``, m.

    ``"none"``: ``scan.points`` (the raw sweep); ``"ego"``: ``scan.points_deskewed`` (the true
    motion; the simulator computes it with each column's pose); ``"constant-velocity"``: the raw
    returns moved by :func:`compensation_poses` (KISS-ICP's model). See the module docstring for
    what each mode's reference time means. trajectory: the sensor's ``T_world_sensor`` over time.
    """
    if mode == "none":
        return scan.points.astype(np.float64)
    if mode == "ego":
        return scan.points_deskewed.astype(np.float64)
    T = compensation_poses(scan, trajectory, mode, interval_s)[scan.column]  # (P, 4, 4)
    return np.einsum("pij,pj->pi", T[:, :3, :3], scan.points.astype(np.float64)) + T[:, :3, 3]


def compensation_velocity(scan, trajectory, mode: str, interval_s: float) -> np.ndarray:
    """World-frame velocity (C, 3), m/s, that ``mode``'s compensation credits the sensor with at each column.

    0 for ``"none"``, the sensor's true velocity for ``"ego"``, the modelled one for
    ``"constant-velocity"`` (``R_world_model(t) v``, the twist's linear part carried by the
    modelled rotation). What a return hits appears to move, in the compensated frame, at
    ``v_hit - v_sensor + v_compensation`` (:func:`scan_smear`).
    """
    times = scan.sensor.column_times_s(scan.t0)
    if mode == "none":
        return np.zeros((len(times), 3))
    if mode == "ego":
        return trajectory.velocity_at(times)
    if mode != "constant-velocity":
        raise ValueError(f"scene.compensation must be one of none, ego, constant-velocity, got {mode!r}")
    twist = constant_velocity_twist(trajectory, scan.t0, interval_s)
    R = exact.matmul(scan.pose[:3, :3], compensation_poses(scan, trajectory, mode, interval_s)[:, :3, :3])
    return exact.matmul(R, twist[:3])


def scan_smear(
    scan, scene, trajectory, voxel_of: np.ndarray, n_voxels: int, v_compensation: np.ndarray | None = None
) -> np.ndarray:
    """Sweep smear of each voxel in one scan -> (V,) float64, m.

    The firing window of the voxel's returns (last minus first ``time_s``) times the largest
    speed, in the frame the points are reported in, of what they hit: ``|v_hit - v_sensor +
    v_compensation|`` with ``v_hit`` 0 on static geometry and the actor's velocity on moving
    actors. v_compensation: (C, 3) world velocity per column from :func:`compensation_velocity`
    (None: 0, the raw sweep, where static geometry moves at the sensor's speed; with ``ego``
    static geometry does not move and actors move at their own speed). Rotation of the sensor
    during the window is not counted. 0 where the voxel has no return in this scan.
    voxel_of: (P,) int, voxel of each return (-1: none).
    """
    col_times = scan.sensor.column_times_s(scan.t0)
    v_sensor = trajectory.velocity_at(col_times)  # (C, 3)
    v_frame = v_sensor if v_compensation is None else v_sensor - v_compensation  # how the report frame's view moves
    speed = np.linalg.norm(v_frame, axis=1)[scan.column]
    for a in np.unique(scan.actor[scan.actor >= 0]):
        on = scan.actor == a
        v_actor = scene.actors[int(a)].trajectory.velocity_at(col_times)
        speed[on] = np.linalg.norm((v_actor - v_frame)[scan.column[on]], axis=1)
    ok = voxel_of >= 0
    first = np.full(n_voxels, np.inf)
    last = np.full(n_voxels, -np.inf)
    fastest = np.zeros(n_voxels)
    np.minimum.at(first, voxel_of[ok], scan.time_s[ok])
    np.maximum.at(last, voxel_of[ok], scan.time_s[ok])
    np.maximum.at(fastest, voxel_of[ok], speed[ok])
    return np.where(last >= first, (last - first) * fastest, 0.0)


_PERTURBATION_STREAM = 4  # a scan pair's T_perturbation and T_residual (after the streams at the top)


@dataclass
class PairPlacements:
    """The true pose of a scan pair and the placements drawn for it (scene and kitti families).

    T_key_new: (4, 4) true pose of the new sensor in the keyframe frame (reference times).
    T_perturbation: (4, 4) scan-level initial-estimate error (new sensor frame).
    T_init: (4, 4) ``T_key_new @ T_perturbation``, where a scan-level solve starts.
    T_correction: (4, 4) ``T_key_new @ inv(T_init)``: applied to the scan placed by ``T_init``, aligns it.
    T_residual: (4, 4) the placement error of the per-voxel tasks (``perturbation.residual_*`` times
        the pair's ``placement_scale``).
    T_converged: (4, 4) ``T_key_new @ T_residual``, the placement the per-voxel tasks are binned at.
    T_converged_correction: (4, 4) ``T_key_new @ inv(T_converged)``; the frames table's ``T_correction``.
    placement_scale: the factor drawn for this pair (``perturbation.placement_scale``, log-uniform).
    placement_sigma_m: ``placement_scale * residual_translation_sigma_m[0]``, the pair's horizontal
        placement sigma, m (the frames table's ``placement_sigma_m``; its band: :func:`voxbench.evaluation.placement_band`).
    """

    T_key_new: np.ndarray
    T_perturbation: np.ndarray
    T_init: np.ndarray
    T_correction: np.ndarray
    T_residual: np.ndarray
    T_converged: np.ndarray
    T_converged_correction: np.ndarray
    placement_scale: float
    placement_sigma_m: float


def placement_scale(scale_range, rng: np.random.Generator) -> float:
    """A factor log-uniform over ``scale_range`` = (min, max), one uniform drawn from ``rng``; ``min`` itself,
    nothing drawn, when the two are equal (so a recipe with a constant scale draws what it drew before the
    range existed)."""
    lo, hi = float(scale_range[0]), float(scale_range[1])
    if lo == hi:
        return lo
    log_lo, log_hi = exact.log(np.float64(lo)), exact.log(np.float64(hi))
    return float(exact.exp(log_lo + rng.random() * (log_hi - log_lo)))


def pair_placements(recipe: Recipe, split: str, index: int, T_key_new: np.ndarray) -> dict:
    """The :class:`PairPlacements` fields of unit ``index``: ``T_perturbation``, the placement scale, then
    ``T_residual`` drawn from the unit's own stream (``perturbation.*``), composed with the true ``T_key_new`` (4, 4)."""
    pert = recipe.perturbation
    rng = unit_rng(recipe, split, index, _PERTURBATION_STREAM)
    T_pert = random_perturbation(pert.translation_sigma_m, pert.rotation_sigma_deg, rng)
    scale = placement_scale(pert.placement_scale, rng)
    T_res = random_perturbation(
        scale * np.asarray(pert.residual_translation_sigma_m), scale * np.asarray(pert.residual_rotation_sigma_deg), rng
    )
    T_init, T_corr = perturbed_placement(T_key_new, T_pert)
    T_conv, T_conv_corr = perturbed_placement(T_key_new, T_res)
    return {
        "T_key_new": T_key_new,
        "T_perturbation": T_pert,
        "T_init": T_init,
        "T_correction": T_corr,
        "T_residual": T_res,
        "T_converged": T_conv,
        "T_converged_correction": T_conv_corr,
        "placement_scale": scale,
        "placement_sigma_m": scale * float(pert.residual_translation_sigma_m[0]),
    }


@dataclass
class ScanPair(PairPlacements):
    """One scan pair of the scene family, as :func:`build_scene_unit` cuts it into tasks.

    points_ref: (P, 3) float64, keyframe returns, keyframe sensor frame at its reference time
        (``key_scan.t0``), with the recipe's motion compensation (``compensation``), m.
    points_new: (Q, 3) float64, new-scan returns, new sensor frame at its reference time, same
        compensation, m. The new scan placed by a pose T is ``points_new @ T[:3, :3].T + T[:3, 3]``
        (keyframe frame).
    The placements (``T_key_new``, ``T_perturbation``, ``T_init``, ``T_correction``, ``T_residual``,
    ``T_converged``, ``T_converged_correction``): see :class:`PairPlacements`.
    grid: the recipe's grid (:func:`make_grid`); voxelization: ``grid.fit(points_ref)``.
    key_scan, new_scan: the raw :class:`voxbench.sim.lidar.Scan` s (``actor``, ``semantic``, ``time_s``...,
        row for row with ``points_ref`` / ``points_new``).
    scene, trajectory: the sequence's scene and sensor trajectory (``T_world_sensor``).
    frame_index: row of the split's frames table (the unit index); sequence: its sequence;
    keyframe_scan: index of the keyframe scan in the sequence; time_s: keyframe reference time, s;
    speed_mps: sensor speed then, m/s; compensation: the recipe's mode.
    """

    points_ref: np.ndarray
    points_new: np.ndarray
    grid: object
    voxelization: object
    key_scan: object
    new_scan: object
    scene: object
    trajectory: object
    frame_index: int
    sequence: int
    keyframe_scan: int
    time_s: float
    speed_mps: float
    compensation: str


def _check_pair_index(recipe: Recipe, family: str, caller: str, split: str, index: int) -> None:
    """The family, split and pair index a scan-pair builder was asked for, checked: ValueError or IndexError naming them."""
    if recipe.dataset.family != family:
        raise ValueError(
            f"{recipe.path}: {caller} needs a {family}-family recipe, got family {recipe.dataset.family!r}"
        )
    if split not in SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; expected one of {list(SPLIT_KEYS)}")
    size = getattr(recipe.splits, split)
    if not 0 <= int(index) < size:
        raise IndexError(f"{recipe.path}: scan pair {index} outside split {split!r} of {size} pairs")


def scan_pair(recipe: Recipe, split: str, index: int) -> ScanPair:
    """Scan pair ``index`` of ``split`` (a scene-family recipe), deterministic from the recipe.

    The pair's keyframe is scan ``k`` of sequence ``s`` (``s, k = divmod(index,
    scene.frames_per_sequence)``), the new scan is ``k + scene.frame_stride``; both are motion
    compensated by ``scene.compensation``. ``T_perturbation`` and ``T_residual`` come from the
    unit's own stream. These are the scans, poses and voxels :func:`build_scene_unit` cuts into
    tasks (row ``index`` of the split's frames table). Raises ValueError for another family or
    split, IndexError for an index outside the split.
    """
    _check_pair_index(recipe, "scene", "scan_pair", split, index)
    sc = recipe.scene
    sequence, k = divmod(int(index), sc.frames_per_sequence)
    interval = 1.0 / sc.scan_rate_hz
    # scene, trajectory and the two scans, motion compensated
    scene, trajectory = scene_and_trajectory(recipe, split, sequence)
    key, new = sequence_scan(recipe, split, sequence, k), sequence_scan(recipe, split, sequence, k + sc.frame_stride)
    points_ref = compensated_points(key, trajectory, sc.compensation, interval)
    points_new = compensated_points(new, trajectory, sc.compensation, interval)
    # the true pose, the scan-level initial estimate and the converged placement
    placements = pair_placements(recipe, split, index, exact.matmul(exact.rigid_inverse(key.pose), new.pose))
    grid = make_grid(recipe)
    return ScanPair(
        points_ref=points_ref,
        points_new=points_new,
        **placements,
        grid=grid,
        voxelization=grid.fit(points_ref),
        key_scan=key,
        new_scan=new,
        scene=scene,
        trajectory=trajectory,
        frame_index=int(index),
        sequence=sequence,
        keyframe_scan=k,
        time_s=float(key.t0),
        speed_mps=exact.norm(trajectory.velocity_at([key.t0])[0]),
        compensation=sc.compensation,
    )


def frame_poses(frames: dict, row: int) -> dict:
    """The poses of row ``row`` of a scene split's frames table (``VoxelSplit.frames()``) -> dict of (4, 4).

    ``T_key_new`` (true pose of the new sensor in the keyframe frame), ``T_init`` (the scan-level
    initial estimate, ``T_key_new @ T_perturbation``), ``T_init_correction``
    (``T_key_new @ inv(T_init)``, :attr:`ScanPair.T_correction`), ``T_residual`` and
    ``T_converged`` (the tasks' placement, whose correction is the table's ``T_correction``).
    """
    T_key_new = exact.matmul(exact.rigid_inverse(frames["T_world_keyframe"][row]), frames["T_world_new"][row])
    T_init = exact.matmul(T_key_new, frames["T_perturbation"][row])
    T_converged = exact.matmul(exact.rigid_inverse(frames["T_correction"][row]), T_key_new)
    return {
        "T_key_new": T_key_new,
        "T_init": T_init,
        "T_init_correction": exact.matmul(T_key_new, exact.rigid_inverse(T_init)),
        "T_converged": T_converged,
        "T_residual": exact.matmul(exact.rigid_inverse(T_key_new), T_converged),
    }


@dataclass
class VoxelCut:
    """A scan pair cut into the keyframe's voxels, everything but the causes (shared by the scene and kitti families).

    values: task field -> (K, ...) array for every field of ``TASK_FIELDS`` but the causes and the
    derived truth (:func:`fill_labels`); keep: (K,) int64 keyframe voxel ids kept; v_ref: (P,) int64,
    row in ``keep`` of each keyframe point (-1: none); v_new: (Q,) the same for the placed new scan;
    dropped: reason -> voxels dropped.
    """

    values: dict
    keep: np.ndarray
    v_ref: np.ndarray
    v_new: np.ndarray
    dropped: dict


def cut_voxels(recipe: Recipe, pair, rng: np.random.Generator) -> VoxelCut:
    """The voxel tasks of one scan pair: statistics, ``U``, ``L``, N sampled points, ``t_true``, D2D.

    pair: a :class:`ScanPair` or any object with ``points_ref`` (P, 3) keyframe frame, ``points_new``
    (Q, 3) new sensor frame, ``T_converged`` (the placement of the new scan), ``T_converged_correction``
    and ``voxelization`` (``grid.fit(points_ref)``). The new scan is placed by ``T_converged`` and put
    in the keyframe's voxels; voxels with fewer than ``grid.min_points`` points in either scan are
    dropped; ``recipe.dataset.points_per_voxel`` points are sampled from each scan by ``rng`` (keyframe
    first); ``t_true`` is the correction's displacement at each voxel's new-scan mean.
    """
    from voxbench.voxels import compact_mask, eigen_axes, voxel_statistics

    n, vox = recipe.dataset.points_per_voxel, pair.voxelization
    # the tasks' new scan where a converged solver sees it: the truth composed with the residual
    x_ref = pair.points_ref
    x_new = exact.transform(pair.points_new, pair.T_converged)
    # put the new scan in the keyframe's voxels
    vox_new = vox.assign(x_new)
    n_vox = len(vox.centers)
    s_ref = voxel_statistics(x_ref, vox.voxel_of, n_vox)
    s_new = voxel_statistics(x_new, vox_new, n_vox)
    # keep voxels with enough points in both scans
    keep = np.flatnonzero((s_ref.count >= recipe.grid.min_points) & (s_new.count >= recipe.grid.min_points))
    dropped = {"too_few_points": int(n_vox - len(keep))}
    if n_vox == 0:  # why a scan pair gives no candidate at all (counted once per pair; the reasons of an empty split)
        reason = (
            "keyframe_without_returns"
            if len(x_ref) == 0
            else f"keyframe_without_a_voxel_of_{recipe.grid.min_points}_points"
        )
        dropped[reason] = 1
    remap = np.full(n_vox + 1, -1, dtype=np.int64)  # the last slot: points in no voxel (also when there is none)
    remap[keep] = np.arange(len(keep))
    v_ref, v_new = remap[np.where(vox.voxel_of < 0, n_vox, vox.voxel_of)], remap[np.where(vox_new < 0, n_vox, vox_new)]
    if len(keep) == 0:
        return VoxelCut({}, keep, v_ref, v_new, dropped)
    eigvals, U = eigen_axes(s_ref.cov[keep])
    mean_ref, mean_new = s_ref.mean[keep], s_new.mean[keep]
    L = compact_mask(vox.subset(keep), mean_ref, eigvals, U)
    # sample N points per voxel in each scan, in the voxel-local frame
    i_ref = sample_per_voxel(vox.voxel_of, keep, n, draw_key(rng), ids=vox.cell[keep])
    i_new = sample_per_voxel(vox_new, keep, n, draw_key(rng), ids=vox.cell[keep])
    p_ref = x_ref[i_ref] - mean_ref[:, None, :]
    p_new = x_new[i_new] - mean_ref[:, None, :]
    # truth: the residual correction's displacement at the new points' mean
    t_true = translation_at(pair.T_converged_correction, mean_new)
    values = {
        "points_ref": p_ref,
        "points_new": p_new,
        "U": U,
        "eigvals": eigvals,
        "L": L,
        "mean_ref": mean_ref,
        "mean_new": mean_new,
        "cov_ref": s_ref.cov[keep],
        "cov_new": s_new.cov[keep],
        "bounds_lo": vox.bounds_lo[keep],
        "bounds_hi": vox.bounds_hi[keep],
        "center": vox.centers[keep],
        "d2d_full": d2d.d2d_estimate(mean_ref, mean_new),
        "d2d_sampled": p_ref.mean(axis=1) - p_new.mean(axis=1),
        "count_ref": s_ref.count[keep],
        "count_new": s_new.count[keep],
        "frame": np.zeros(len(keep)),
        "voxel": keep,
        "t_true": t_true,
        "range_m": np.linalg.norm(mean_ref, axis=1),
    }
    return VoxelCut(values, keep, v_ref, v_new, dropped)


def frame_table(row: dict, n_points: int) -> dict:
    """One frames-table row (field -> value) as (1, ...) arrays of ``FRAME_FIELDS``' dtypes."""
    return {
        f.name: np.asarray(row[f.name], dtype=f.dtype).reshape(1, *f.concrete_shape(n_points)) for f in FRAME_FIELDS
    }


def pair_frame_table(pair, T_world_keyframe: np.ndarray, T_world_new: np.ndarray, cut: VoxelCut, n: int) -> dict:
    """The one-row frames table of a scan pair cut into ``cut`` (scene and kitti families): its placements,
    the keyframe's and new scan's world poses (4, 4), time, speed, voxels kept and dropped, sequence."""
    return frame_table(
        {
            "T_correction": pair.T_converged_correction,
            "T_world_keyframe": T_world_keyframe,
            "T_world_new": T_world_new,
            "T_perturbation": pair.T_perturbation,
            "time_s": pair.time_s,
            "speed_mps": pair.speed_mps,
            "n_voxels": len(cut.keep),
            "n_dropped": cut.dropped["too_few_points"],
            "sequence": pair.sequence,
            "placement_sigma_m": pair.placement_sigma_m,
        },
        n,
    )


def empty_pair_unit(frames: dict, n: int, dropped: dict) -> Unit:
    """A scan pair without a task: its frames row is kept (the pair exists), ``dropped`` says why."""
    unit = empty_unit(n, True, dropped)
    unit.frames = frames
    return unit


def build_scene_unit(recipe: Recipe, split: str, index: int) -> Unit:
    """One scan pair of a sequence (:func:`scan_pair`), cut into keyframe voxels (see the module docstring)."""
    sc, n = recipe.scene, recipe.dataset.points_per_voxel
    rng = unit_rng(recipe, split, index)
    # the two compensated scans, the true pose and the placements
    pair = scan_pair(recipe, split, index)
    key, new = pair.key_scan, pair.new_scan
    cut = cut_voxels(recipe, pair, rng)
    keep, dropped = cut.keep, cut.dropped
    frames = pair_frame_table(pair, key.pose, new.pose, cut, n)
    if len(keep) == 0:
        return empty_pair_unit(frames, n, dropped)
    # causes
    v_ref, v_new = cut.v_ref, cut.v_new
    both_v = np.concatenate([v_ref, v_new])
    moving = np.concatenate([key.actor >= 0, new.actor >= 0]).astype(np.float64)
    foliage = np.isin(np.concatenate([key.semantic, new.semantic]), list(FOLIAGE_CLASS_IDS)).astype(np.float64)
    seen_again = np.isin(surface_keys(key.triangle, key.actor), surface_keys(new.triangle, new.actor)).astype(
        np.float64
    )
    interval = 1.0 / sc.scan_rate_hz
    smear = [
        scan_smear(
            scan,
            pair.scene,
            pair.trajectory,
            v,
            len(keep),
            compensation_velocity(scan, pair.trajectory, sc.compensation, interval),
        )
        for scan, v in ((key, v_ref), (new, v_new))
    ]
    values = {
        **cut.values,
        "moving_share": grouped_mean(moving, both_v, len(keep)),
        "overlap": grouped_mean(seen_again, v_ref, len(keep)),
        "foliage_share": grouped_mean(foliage, both_v, len(keep)),
        "incidence_rad": grouped_mean(key.incidence_rad, v_ref, len(keep)),
        "class_id": dominant_label(key.semantic, v_ref, len(keep), len(SEMANTIC_ID)),
        "sweep_smear_m": np.maximum(*smear),
    }
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, len(keep), n), frames, dropped)


# --------------------------------------------------------------------------------------
# kitti family: tasks cut from any folder in the KITTI odometry layout (voxbench.kitti)
# --------------------------------------------------------------------------------------

#: Neighbours of a return whose covariance gives its local normal (the kitti family's incidence).
NORMAL_NEIGHBOURS = 10


def local_incidence(points: np.ndarray, k: int = NORMAL_NEIGHBOURS) -> np.ndarray:
    """Incidence angle of each return from its local normal -> (P,) float64, rad in [0, pi/2].

    points: (P, 3) float, sensor frame (the beam of a return runs from the origin to it), m. The
    normal of a return is the least-variance axis of its ``k`` nearest returns (itself included);
    the incidence is the angle between that normal and the beam, ``arccos(|n . p| / |p|)``. What
    the scene family reads from the mesh (``Scan.incidence_rad``), estimated from the points alone.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < k:
        return np.full(len(pts), np.nan)
    _, nb = cKDTree(pts).query(pts, k=k)
    local = pts[nb] - pts[nb].mean(axis=1, keepdims=True)  # (P, k, 3)
    cov = np.einsum("pki,pkj->pij", local, local)
    normal = exact.eigh3(cov)[1][:, :, 0]  # eigenvalues ascending: the first axis is the normal
    beam = pts / np.maximum(np.linalg.norm(pts, axis=1, keepdims=True), 1e-12)
    return exact.arccos(np.clip(np.abs(np.einsum("pi,pi->p", normal, beam)), 0.0, 1.0))


@dataclass
class KittiPair(PairPlacements):
    """One scan pair of a ``kitti``-family recipe, as :func:`build_kitti_unit` cuts it into tasks.

    points_ref: (P, 3) float64 keyframe points, its velodyne frame (the .bin's float32 values), m;
    points_new: (Q, 3) the new scan's, its velodyne frame. labels_ref, labels_new: (P,), (Q,) uint32
    SemanticKITTI-style labels or None. T_world_keyframe, T_world_new: (4, 4) velodyne poses
    (``Tr^-1 P Tr`` of the poses file); the placements (``T_key_new``, ``T_perturbation``, ``T_init``,
    ``T_correction``, ``T_residual``, ``T_converged``, ``T_converged_correction``) have the meaning of
    :class:`ScanPair`'s and come from the same random streams. grid, voxelization: as there.
    sequence: the KITTI sequence number; keyframe_scan: the keyframe's scan index; time_s: its time
    (``times.txt``, or ``keyframe_scan / 10`` s without one); speed_mps: the pose difference over the
    pair divided by its time difference; space: the folder's :class:`voxbench.kitti.LabelSpace`.
    """

    points_ref: np.ndarray
    points_new: np.ndarray
    labels_ref: np.ndarray | None
    labels_new: np.ndarray | None
    T_world_keyframe: np.ndarray
    T_world_new: np.ndarray
    grid: object
    voxelization: object
    frame_index: int
    sequence: int
    keyframe_scan: int
    time_s: float
    speed_mps: float
    space: object


def kitti_root(recipe: Recipe):
    """The folder a kitti-family recipe reads: ``source.path``, relative to the recipe file's folder."""
    from pathlib import Path

    root = Path(recipe.source.path).expanduser()
    if not root.is_absolute() and recipe.path and Path(recipe.path).is_file():
        root = Path(recipe.path).resolve().parent / root
    return root


def kitti_sequences(recipe: Recipe, split: str) -> tuple:
    """The sequence ids (``"07"``) of a kitti-family recipe's split."""
    from voxbench.data.kitti import sequence_id

    key = {"test": "sequences", "train": "train_sequences", "val": "val_sequences"}[split]
    return tuple(sequence_id(s) for s in getattr(recipe.source, key))


def kitti_pair(recipe: Recipe, split: str, index: int) -> KittiPair:
    """Scan pair ``index`` of a kitti-family recipe's split, read from its folder.

    The keyframe is scan ``k`` of the split's sequence ``i`` (``i, k = divmod(index,
    source.frames_per_sequence)``), the new scan ``k + source.frame_stride``: the numbering of
    :func:`scan_pair`. ``T_key_new`` comes from the ground-truth poses, ``T_perturbation`` and
    ``T_residual`` from the unit's stream, as the scene family draws them (the same seed and index
    give the same perturbations). Raises :class:`voxbench.kitti.KittiFormatError` naming the file
    for a bad folder, a sequence without poses, or a pair past the sequence's last scan.
    """
    from voxbench.data.kitti import KittiFormatError, cached_sequence, label_space

    _check_pair_index(recipe, "kitti", "kitti_pair", split, index)
    src = recipe.source
    which, k = divmod(int(index), src.frames_per_sequence)
    root = kitti_root(recipe)
    seq = cached_sequence(root, kitti_sequences(recipe, split)[which])
    poses = seq.need_poses()
    j = k + src.frame_stride
    if j >= len(seq):
        raise KittiFormatError(
            f"{root / 'sequences' / seq.sequence}: pair {index} of split {split!r} needs scan {j}, "
            f"the sequence has {len(seq)} (scans 0-{len(seq) - 1}); lower source.frames_per_sequence "
            f"or splits.{split}"
        )
    points_ref, points_new = seq.points(k), seq.points(j)
    placements = pair_placements(recipe, split, index, exact.matmul(exact.rigid_inverse(poses[k]), poses[j]))
    T_key_new = placements["T_key_new"]
    times = seq.times if seq.times is not None else np.arange(len(seq)) / 10.0
    dt = float(times[j] - times[k])
    speed = exact.norm(T_key_new[:3, 3]) / dt if dt > 0 else float("nan")
    grid = make_grid(recipe)
    return KittiPair(
        points_ref=points_ref,
        points_new=points_new,
        labels_ref=seq.labels(k, len(points_ref)),
        labels_new=seq.labels(j, len(points_new)),
        T_world_keyframe=poses[k],
        T_world_new=poses[j],
        **placements,
        grid=grid,
        voxelization=grid.fit(points_ref),
        frame_index=int(index),
        sequence=int(seq.sequence),
        keyframe_scan=k,
        time_s=float(times[k]),
        speed_mps=speed,
        space=label_space(root),
    )


def build_kitti_unit(recipe: Recipe, split: str, index: int) -> Unit:
    """``kitti``: one scan pair of a KITTI-layout folder (:func:`kitti_pair`) cut into keyframe voxels.

    The voxels, points, ``U``, ``L``, ``t_true`` and D2D estimates are the scene family's
    (:func:`cut_voxels`, the same placements). Causes: ``range_m`` as there; ``incidence_rad`` from
    local normals (:func:`local_incidence`); with ``labels/`` ``class_id`` (dominant class of the
    keyframe's returns, in the folder's label space), ``foliage_share`` and ``moving_share``, else
    NaN (``class_id`` -1). ``overlap`` and ``sweep_smear_m`` need the scene's meshes and motions:
    NaN, unavailable, never invented.
    """
    n = recipe.dataset.points_per_voxel
    rng = unit_rng(recipe, split, index)
    pair = kitti_pair(recipe, split, index)
    cut = cut_voxels(recipe, pair, rng)
    keep, dropped = cut.keep, cut.dropped
    frames = pair_frame_table(pair, pair.T_world_keyframe, pair.T_world_new, cut, n)
    if len(keep) == 0:
        return empty_pair_unit(frames, n, dropped)
    K, nan = len(keep), np.full(len(keep), np.nan)
    values = {
        **cut.values,
        "overlap": nan,
        "sweep_smear_m": nan,
        "incidence_rad": grouped_mean(local_incidence(pair.points_ref), cut.v_ref, K),
    }
    if pair.labels_ref is None:
        values.update(moving_share=nan, foliage_share=nan, class_id=np.full(K, -1))
    else:
        space, both_v = pair.space, np.concatenate([cut.v_ref, cut.v_new])
        both = np.concatenate([pair.labels_ref, pair.labels_new])
        values.update(
            moving_share=grouped_mean(space.moving_mask(both).astype(np.float64), both_v, K),
            foliage_share=grouped_mean(space.foliage_mask(both).astype(np.float64), both_v, K),
            class_id=dominant_label(space.classes(pair.labels_ref), cut.v_ref, K, len(space.names)),
        )
    fill_labels(values, recipe.dataset.bias_threshold_m)
    return Unit(finish_tasks(values, K, n), frames, dropped)


BUILDERS = {
    "modelnet-uniform": build_uniform_unit,
    "modelnet-lidar": build_lidar_object_unit,
    "scene": build_scene_unit,
    "kitti": build_kitti_unit,
}
#: The families whose units are scan pairs with a frames table.
FRAME_FAMILIES = ("scene", "kitti")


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
