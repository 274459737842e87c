"""Scene containers shared by the simulator and the scene generators.

A :class:`Scene` is static geometry (one triangle mesh in the world frame, with a
semantic class and an instance id per triangle) plus moving :class:`Actor` s, each a
mesh in its own body frame that follows a :class:`Trajectory`. The simulator never
rebuilds a mesh: actors are traced by transforming rays into their body frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation, Slerp

# the semantic classes are the datasets' vocabulary (voxbench.data.classes), re-exported for the generators
from voxbench.data.classes import FOLIAGE_CLASS_IDS, SEMANTIC_CLASSES, SEMANTIC_ID, semantic_id  # noqa: F401


RIGID_TOL = 1e-6  # |R^T R - I| and |det R - 1| a rigid pose may have (float64 poses composed many times)


def check_poses(poses: np.ndarray, name: str) -> None:
    """ValueError naming ``name`` and the first bad pose unless every (4, 4) pose is finite and rigid.

    Rigid: ``R^T R = I`` and ``det R = +1`` within :data:`RIGID_TOL`, last row ``[0, 0, 0, 1]``."""
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    bad = ~np.isfinite(P).all(axis=(1, 2))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{k}] is not finite: {P[k].tolist()}")
    R = P[:, :3, :3]
    ortho = np.abs(np.einsum("kji,kjl->kil", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.abs(np.linalg.det(R) - 1.0)
    row = np.abs(P[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = (ortho > RIGID_TOL) | (det > RIGID_TOL) | (row > 0)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{name}[{k}] is not a rigid pose (|R^T R - I| = {ortho[k]:.3g}, det R = {np.linalg.det(R[k]):.6g}, "
            f"last row {P[k, 3].tolist()}); poses are 4x4 T_world_body with a rotation R"
        )


@dataclass(frozen=True)
class SceneParam:
    """How a recipe may set one keyword of a scene generator (``[scene] params``): its unit and closed range.

    The type is the generator's default's: an integer, a number, or a ``(min, max)`` pair of
    them with ``min <= max``; every value must lie in ``[low, high]`` (in ``unit``: ``"m"``,
    ``"m/s"``, ``"s"``, ``"1"`` for a fraction or probability, ``"count"``). Each scene module
    declares one per keyword in its ``PARAMS``; :mod:`voxbench.recipes` checks them at load time.
    """

    unit: str
    low: float
    high: float


@dataclass
class Trajectory:
    """A rigid-body trajectory sampled at increasing times, interpolated in between.

    times: (K,) float64 seconds, finite, strictly increasing, K >= 1.
    poses: (K, 4, 4) float64, ``T_world_body`` at each time: finite and rigid (:func:`check_poses`);
    anything else raises ``ValueError`` naming the pose.
    Positions are interpolated linearly, orientations by slerp; outside the sampled
    span the first or last pose is held.
    """

    times: np.ndarray
    poses: np.ndarray

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 4, 4)
        if len(self.times) != len(self.poses) or len(self.times) == 0:
            raise ValueError(f"Trajectory needs as many poses as times, got {len(self.poses)} and {len(self.times)}")
        if not np.isfinite(self.times).all():
            raise ValueError(
                f"Trajectory times must be finite seconds, got {self.times[~np.isfinite(self.times)][:3].tolist()}"
            )
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("Trajectory times must be strictly increasing")
        check_poses(self.poses, "Trajectory poses")
        self._slerp = Slerp(self.times, Rotation.from_matrix(self.poses[:, :3, :3])) if len(self.times) > 1 else None

    @classmethod
    def static(cls, pose: np.ndarray) -> "Trajectory":
        """A trajectory that stays at ``pose`` forever."""
        return cls(np.array([0.0]), np.asarray(pose, dtype=np.float64)[None])

    def pose_at(self, t) -> np.ndarray:
        """Poses at times ``t``: (M,) seconds -> (M, 4, 4) float64 ``T_world_body``."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.tile(np.eye(4), (len(t), 1, 1))
        if self._slerp is None:
            out[:] = self.poses[0]
            return out
        tc = np.clip(t, self.times[0], self.times[-1])
        out[:, :3, :3] = self._slerp(tc).as_matrix()
        for k in range(3):
            out[:, k, 3] = np.interp(tc, self.times, self.poses[:, k, 3])
        return out

    def velocity_at(self, t) -> np.ndarray:
        """World-frame linear velocity (M, 3) m/s at times ``t`` (central differences)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        h = 1e-3
        return (self.positions_at(t + h) - self.positions_at(t - h)) / (2 * h)

    def positions_at(self, t) -> np.ndarray:
        """World positions (M, 3) float64 of the body origin at times ``t`` (M,) seconds: the
        translations of :meth:`pose_at`, equal bit for bit, without interpolating orientations."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if len(self.times) == 1:
            return np.tile(self.poses[0, :3, 3], (len(t), 1))
        tc = np.clip(t, self.times[0], self.times[-1])
        return np.stack([np.interp(tc, self.times, self.poses[:, k, 3]) for k in range(3)], axis=1)

    @property
    def duration(self) -> float:
        """Span of the sampled times, seconds."""
        return float(self.times[-1] - self.times[0])


class LinearMotion(Trajectory):
    """A body translating at a constant velocity with a fixed orientation: ``T(t) = [R | p + v t]``
    for ``t_start <= t <= t_end``, held outside like any :class:`Trajectory`.

    rotation: (3, 3) the orientation (default identity). position: (3,) m, the origin at ``t = 0``.
    velocity: (3,) m/s. Evaluated in closed form: no interpolation tables and no slerp, which
    for the many short-lived bodies of the object families (two per task) cost more than the rays.
    """

    def __init__(self, position, velocity, t_start: float, t_end: float, rotation=None):
        self.position = np.asarray(position, dtype=np.float64).reshape(3)
        self.velocity = np.asarray(velocity, dtype=np.float64).reshape(3)
        self.rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64).reshape(3, 3)
        if not (np.isfinite(self.position).all() and np.isfinite(self.velocity).all()):
            raise ValueError(
                f"LinearMotion: position and velocity must be finite, got {self.position}, {self.velocity}"
            )
        self.times = np.array([t_start, t_end], dtype=np.float64)
        if not np.isfinite(self.times).all() or self.times[1] <= self.times[0]:
            raise ValueError(f"LinearMotion: needs finite times t_start < t_end, got {t_start}, {t_end}")
        self.poses = np.tile(np.eye(4), (2, 1, 1))
        self.poses[:, :3, :3] = self.rotation
        self.poses[:, :3, 3] = self.position + self.velocity * self.times[:, None]
        # an identity orientation is rigid as it stands: only a given rotation (or an overflow) needs the check
        if rotation is not None or not np.isfinite(self.poses[:, :3, 3]).all():
            check_poses(self.poses, "LinearMotion poses")
        self._slerp = None

    def positions_at(self, t) -> np.ndarray:
        """World positions (M, 3) of the body origin at times ``t`` (M,) seconds."""
        tc = np.clip(np.atleast_1d(np.asarray(t, dtype=np.float64)), self.times[0], self.times[1])
        return self.position + tc[:, None] * self.velocity

    def pose_at(self, t) -> np.ndarray:
        """Poses at times ``t``: (M,) seconds -> (M, 4, 4) float64 ``T_world_body``."""
        pos = self.positions_at(t)
        out = np.zeros((len(pos), 4, 4))
        out[:, :3, :3] = self.rotation
        out[:, :3, 3] = pos
        out[:, 3, 3] = 1.0
        return out


@dataclass
class Actor:
    """A moving object: a mesh in its body frame following a trajectory.

    mesh: trimesh.Trimesh in the actor's body frame.
    trajectory: ``T_world_body`` over time.
    instance_id: unique among the scene's instances (static and moving).
    semantic_id: index into :data:`SEMANTIC_CLASSES`.
    """

    mesh: trimesh.Trimesh
    trajectory: Trajectory
    instance_id: int
    semantic_id: int
    name: str = ""


@dataclass
class Scene:
    """Static geometry with per-triangle labels, plus moving actors.

    mesh: trimesh.Trimesh, world frame, F triangles.
    triangle_semantic: (F,) int16, semantic class id per triangle.
    triangle_instance: (F,) int32, instance id per triangle (0 = none, e.g. terrain).
    actors: moving objects, traced separately from the static mesh.
    path: (P, 2) float64 world xy polyline a vehicle can drive along (roads), or None.
    info: free-form description of how the scene was made (generator, seed, parameters).
    """

    mesh: trimesh.Trimesh
    triangle_semantic: np.ndarray
    triangle_instance: np.ndarray
    actors: list[Actor] = field(default_factory=list)
    path: np.ndarray | None = None
    name: str = "scene"
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.mesh.faces)
        self.triangle_semantic = np.asarray(self.triangle_semantic, dtype=np.int16)
        self.triangle_instance = np.asarray(self.triangle_instance, dtype=np.int32)
        if self.triangle_semantic.shape != (n,) or self.triangle_instance.shape != (n,):
            raise ValueError(
                f"Scene {self.name!r}: labels must have one entry per triangle ({n}), got "
                f"semantic {self.triangle_semantic.shape} and instance {self.triangle_instance.shape}"
            )

    @property
    def semantic_classes_present(self) -> set[str]:
        """Names of the semantic classes present among static triangles and actors."""
        ids = set(np.unique(self.triangle_semantic).tolist()) | {a.semantic_id for a in self.actors}
        return {SEMANTIC_CLASSES[i] for i in ids}


class SceneBuilder:
    """Accumulates labelled meshes and builds one :class:`Scene` (one concatenation at the end).

    >>> b = SceneBuilder("demo")
    >>> b.add(trimesh.creation.box((1, 1, 1)), "building")
    >>> scene = b.build()
    """

    def __init__(self, name: str = "scene"):
        self.name = name
        self._meshes: list[trimesh.Trimesh] = []
        self._semantic: list[np.ndarray] = []
        self._instance: list[np.ndarray] = []
        self._actors: list[Actor] = []
        self._next_instance = 1

    def new_instance(self) -> int:
        """Reserve a fresh instance id (for an object made of several added parts)."""
        iid = self._next_instance
        self._next_instance += 1
        return iid

    def _check_mesh(self, mesh, where: str) -> None:
        """ValueError naming the builder, the call and the first non-finite vertex (a NaN or inf vertex
        would drop its triangles from the ray cast without a word)."""
        v = np.asarray(mesh.vertices, dtype=np.float64)
        bad = ~np.isfinite(v).all(axis=1) if v.ndim == 2 else np.array([True])
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"SceneBuilder {self.name!r}: {where}: mesh vertex {k} is not finite ({v[k].tolist()}; "
                f"{int(bad.sum())} of {len(v)} vertices)"
            )

    def add(self, mesh: trimesh.Trimesh, semantic: str | int, instance: int | None = None) -> int:
        """Add a static mesh (world frame) with one semantic class; returns its instance id.

        ``instance=None`` gives the part a fresh instance id; pass 0 for unlabelled stuff
        like terrain, or an id from :meth:`new_instance` to group parts into one object.
        A mesh with a NaN or infinite vertex raises ``ValueError`` naming it.
        """
        self._check_mesh(mesh, f"add(semantic={semantic!r})")
        sid = semantic if isinstance(semantic, int) else semantic_id(semantic)
        if instance is None:
            instance = self.new_instance()
        n = len(mesh.faces)
        if n == 0:
            return instance
        self._meshes.append(mesh)
        self._semantic.append(np.full(n, sid, dtype=np.int16))
        self._instance.append(np.full(n, instance, dtype=np.int32))
        return instance

    def add_actor(self, mesh: trimesh.Trimesh, trajectory: Trajectory, semantic: str | int, name: str = "") -> int:
        """Add a moving actor (mesh in its body frame); returns its instance id."""
        self._check_mesh(mesh, f"add_actor(name={name!r})")
        if not isinstance(trajectory, Trajectory):
            raise TypeError(
                f"SceneBuilder {self.name!r}: add_actor(name={name!r}): trajectory must be a Trajectory, "
                f"got {type(trajectory).__name__}"
            )
        sid = semantic if isinstance(semantic, int) else semantic_id(semantic)
        iid = self.new_instance()
        self._actors.append(Actor(mesh=mesh, trajectory=trajectory, instance_id=iid, semantic_id=sid, name=name))
        return iid

    def build(self, path: np.ndarray | None = None, info: dict | None = None) -> Scene:
        """Concatenate everything added into one Scene."""
        if not self._meshes:
            raise ValueError(f"SceneBuilder {self.name!r}: no static mesh was added")
        vertices, faces, offset = [], [], 0
        for m in self._meshes:
            vertices.append(np.asarray(m.vertices, dtype=np.float64))
            faces.append(np.asarray(m.faces, dtype=np.int64) + offset)
            offset += len(m.vertices)
        mesh = trimesh.Trimesh(np.concatenate(vertices), np.concatenate(faces), process=False)
        return Scene(
            mesh=mesh,
            triangle_semantic=np.concatenate(self._semantic),
            triangle_instance=np.concatenate(self._instance),
            actors=list(self._actors),
            path=None if path is None else np.asarray(path, dtype=np.float64),
            name=self.name,
            info=dict(info or {}),
        )
