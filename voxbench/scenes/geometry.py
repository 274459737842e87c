"""Vectorised mesh helpers shared by the object set and the scene generators.

Everything here builds :class:`trimesh.Trimesh` objects from numpy arrays in bulk:
one template (a trimesh primitive) instanced N times by one ``einsum``, never one
trimesh per instance concatenated in a Python loop. All lengths are metres, all
angles radians, all frames z up. Meshes are made with ``process=False`` so vertex
order (and hence reproducibility from a seed) is exactly what the arrays say.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import lru_cache


import numpy as np
import trimesh

from voxbench import exact
from voxbench.scenes.hull import clear_volume, convex_hull_arrays

__all__ = [
    "mesh",
    "concatenate",
    "transform",
    "normalize_to_unit_sphere",
    "rotation_z",
    "frames_along",
    "random_rotations",
    "instance",
    "boxes",
    "oriented_boxes",
    "box",
    "frustums",
    "spheres",
    "triangle_soup",
    "height_field",
    "convex",
    "split_by_normal",
    "SmoothNoise2D",
    "jittered_grid",
    "polyline_arclength",
    "resample_polyline",
    "polyline_frame",
    "ribbon",
    "displace",
    "revolve",
    "rotation_axis_angle",
    "corridor_mask",
    "drop_faces_in_corridor",
    "place",
]


# --------------------------------------------------------------------------- basics


def mesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A Trimesh from ``vertices (V, 3) float`` and ``faces (F, 3) int`` without any processing."""
    return trimesh.Trimesh(
        np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
        np.asarray(faces, dtype=np.int64).reshape(-1, 3),
        process=False,
    )


def concatenate(meshes: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate meshes (vertex and face arrays stacked, faces re-indexed); empty input gives an empty mesh."""
    meshes = [m for m in meshes if m is not None and len(m.faces)]
    if not meshes:
        return mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    counts = np.array([len(m.vertices) for m in meshes])
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    vertices = np.concatenate([np.asarray(m.vertices, dtype=np.float64) for m in meshes])
    faces = np.concatenate([np.asarray(m.faces, dtype=np.int64) + o for m, o in zip(meshes, offsets)])
    return mesh(vertices, faces)


def transform(m: trimesh.Trimesh, matrix: np.ndarray) -> trimesh.Trimesh:
    """A copy of ``m`` with vertices mapped by the 4x4 ``matrix`` (faces flipped if it mirrors)."""
    matrix = np.asarray(matrix, dtype=np.float64)
    v = exact.transform(np.asarray(m.vertices), matrix)
    f = np.asarray(m.faces)
    if exact.det3(matrix[:3, :3]) < 0:
        f = f[:, ::-1]
    return mesh(v, f)


def normalize_to_unit_sphere(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """Centre ``m``'s axis-aligned bounding box at the origin and scale it so its farthest vertex is at radius 1.

    The orientation is kept (z stays up); the lowest point ends at ``z = m.bounds[0, 2]`` (negative).
    Raises ``ValueError`` for an empty or zero-size mesh.
    """
    v = np.asarray(m.vertices, dtype=np.float64)
    if len(v) == 0 or len(m.faces) == 0:
        raise ValueError("cannot normalise an empty mesh")
    if not np.all(np.isfinite(v)):
        raise ValueError("cannot normalise a mesh with non-finite vertices")
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    v = v - centre
    radius = float(np.sqrt((v**2).sum(axis=1)).max())
    if radius <= 0:
        raise ValueError("cannot normalise a mesh of zero size")
    return mesh(v / radius, np.asarray(m.faces))


def rotation_z(yaw) -> np.ndarray:
    """Rotation matrices about z: ``yaw`` scalar -> (3, 3), or (N,) -> (N, 3, 3)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = exact.cos(yaw), exact.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    r = np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)
    return r


def frames_along(direction: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) whose third column is the unit ``direction (N, 3)`` (the local z axis).

    The local x axis is horizontal where possible, so a template's x-y plane lies across the direction.
    """
    d = np.asarray(direction, dtype=np.float64).reshape(-1, 3)
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    helper = np.where(np.abs(d[:, 2:3]) < 0.95, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    x = np.cross(helper, d)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(d, x)
    return np.stack([x, y, d], axis=2)


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` rotations (n, 3, 3) uniformly distributed over SO(3) (from normalised Gaussian quaternions)."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


# --------------------------------------------------------------------------- instancing


def instance(
    template_vertices: np.ndarray,
    template_faces: np.ndarray,
    rotations: np.ndarray,
    translations: np.ndarray,
    scales: np.ndarray | None = None,
) -> trimesh.Trimesh:
    """Instance a template N times in one go.

    template_vertices: (T, 3) float, template frame; template_faces: (G, 3) int.
    rotations: (N, 3, 3); translations: (N, 3); scales: (N, 3) per-axis scale applied in the template
    frame before rotating, or None. Returns one mesh with N*T vertices and N*G faces, instance k's
    vertices being ``R_k (s_k * v) + t_k``.
    """
    tv = np.asarray(template_vertices, dtype=np.float64)
    tf = np.asarray(template_faces, dtype=np.int64)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    translations = np.asarray(translations, dtype=np.float64).reshape(-1, 3)
    n = len(translations)
    if n == 0:
        return mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    local = np.broadcast_to(tv, (n,) + tv.shape)
    if scales is not None:
        local = local * np.asarray(scales, dtype=np.float64).reshape(-1, 1, 3)
    v = np.einsum("nij,ntj->nti", rotations, local) + translations[:, None, :]
    f = tf[None, :, :] + (np.arange(n) * len(tv))[:, None, None]
    return mesh(v.reshape(-1, 3), f.reshape(-1, 3))


@lru_cache(maxsize=None)
def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    b = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    return np.asarray(b.vertices), np.asarray(b.faces)


def boxes(centers: np.ndarray, extents: np.ndarray, yaw: np.ndarray | None = None) -> trimesh.Trimesh:
    """N closed boxes (12 triangles each).

    centers: (N, 3) world; extents: (N, 3) full side lengths along the box's own x, y, z;
    yaw: (N,) rotation about z, radians, or None for axis-aligned boxes.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    n = len(centers)
    rot = rotation_z(np.zeros(n) if yaw is None else np.broadcast_to(np.asarray(yaw, float), (n,)))
    tv, tf = _unit_box()
    return instance(tv, tf, rot, centers, np.broadcast_to(np.asarray(extents, float), (n, 3)))


def oriented_boxes(centers: np.ndarray, extents: np.ndarray, rotations: np.ndarray) -> trimesh.Trimesh:
    """N closed boxes with arbitrary orientation: ``centers (N, 3)``, ``extents (N, 3)``, ``rotations (N, 3, 3)``."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    n = len(centers)
    tv, tf = _unit_box()
    rot = np.broadcast_to(np.asarray(rotations, float).reshape(-1, 3, 3), (n, 3, 3))
    return instance(tv, tf, rot, centers, np.broadcast_to(np.asarray(extents, float), (n, 3)))


def rotation_axis_angle(axis, angle) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` radians about the unit vector ``axis (3,)`` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / exact.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + exact.sin(angle) * k + (1 - exact.cos(angle)) * exact.matmul(k, k)


def revolve(profile_rz: np.ndarray, sections: int = 24) -> trimesh.Trimesh:
    """A solid of revolution about z from a closed profile ``(K, 2)`` of (radius, z) points.

    The profile should start and end on the axis (radius 0) and run counter-clockwise in the
    (r, z) plane (outward, up, back in); the result is flipped if needed so normals face out.
    """
    profile = np.asarray(profile_rz, dtype=np.float64)
    m = trimesh.creation.revolve(profile, sections=int(sections))
    v, f = _on_exact_circles(np.asarray(m.vertices), profile, int(sections)), np.asarray(m.faces)
    volume = clear_volume(v, f)
    if (mesh(v, f).volume if volume is None else volume) < 0:
        f = f[:, ::-1]
    return mesh(v, f)


def box(lo, hi) -> trimesh.Trimesh:
    """One axis-aligned box between corners ``lo (3,)`` and ``hi (3,)``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return boxes((lo + hi)[None] / 2, (hi - lo)[None])


@lru_cache(maxsize=None)
def _unit_cylinder(sections: int, caps: bool) -> tuple[np.ndarray, np.ndarray]:
    c = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=sections)
    v = _on_exact_circles(np.asarray(c.vertices), np.array([[0, -0.5], [1, -0.5], [1, 0.5], [0, 0.5]]), sections)
    v[:, 2] += 0.5  # z in [0, 1]
    f = np.asarray(c.faces)
    if not caps:
        ring = exact.hypot(v[:, 0], v[:, 1]) > 0.5
        f = f[ring[f].all(axis=1)]
    return v, f


def frustums(
    p0: np.ndarray,
    p1: np.ndarray,
    r0: np.ndarray,
    r1: np.ndarray,
    sections: int = 8,
    caps: bool = True,
) -> trimesh.Trimesh:
    """N tapered cylinders (truncated cones) from ``p0 (N, 3)`` with radius ``r0 (N,)`` to ``p1 (N, 3)`` with ``r1 (N,)``.

    ``sections`` sides each; ``caps=False`` leaves the ends open (fewer triangles, for branches
    hidden in foliage). Each has ``4 * sections`` triangles with caps, ``2 * sections`` without.
    """
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 3)
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 3)
    n = len(p0)
    r0 = np.broadcast_to(np.asarray(r0, dtype=np.float64), (n,))
    r1 = np.broadcast_to(np.asarray(r1, dtype=np.float64), (n,))
    tv, tf = _unit_cylinder(int(sections), bool(caps))
    axis = p1 - p0
    length = np.linalg.norm(axis, axis=1)
    rot = frames_along(axis)
    # radius varies with the template's z in [0, 1]: build per-instance local vertices
    radius = r0[:, None] + (r1 - r0)[:, None] * tv[None, :, 2]  # (N, T)
    local = np.empty((n, len(tv), 3))
    local[:, :, 0] = tv[None, :, 0] * radius
    local[:, :, 1] = tv[None, :, 1] * radius
    local[:, :, 2] = tv[None, :, 2] * length[:, None]
    v = np.einsum("nij,ntj->nti", rot, local) + p0[:, None, :]
    f = tf[None] + (np.arange(n) * len(tv))[:, None, None]
    return mesh(v.reshape(-1, 3), f.reshape(-1, 3))


@lru_cache(maxsize=None)
def _unit_sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    # trimesh's icosphere normalises with BLAS dot products (other last bits on other CPUs):
    # the same subdivision of the same icosahedron, its vertices put on the sphere by voxbench.exact
    ico = trimesh.creation.icosahedron()
    v, f = _exact_icosahedron_vertices(np.asarray(ico.vertices)), np.asarray(ico.faces)
    for _ in range(int(subdivisions)):
        v, f = trimesh.remesh.subdivide(v, f)
        v = v / exact.norm(v)[:, None]
    return v, np.asarray(f)


def _exact_icosahedron_vertices(v: np.ndarray) -> np.ndarray:
    """The unit icosahedron's vertices (components 0, +-a, +-b) recomputed exactly from their signs and sizes."""
    t = (1.0 + math.sqrt(5.0)) / 2.0
    a, b = 1.0 / math.sqrt(1.0 + t * t), t / math.sqrt(1.0 + t * t)
    size = np.where(np.abs(v) < 0.25 * a, 0.0, np.where(np.abs(v) < 0.5 * (a + b), a, b))
    return np.where(v < 0, -size, size)


def _on_exact_circles(v: np.ndarray, profile_rz: np.ndarray, sections: int) -> np.ndarray:
    """Vertices of trimesh's revolution of ``profile_rz`` recomputed with voxbench.exact's cos and sin.

    trimesh places vertex (profile point i, angle k) at ``r_i (cos, sin)(theta_k)`` with numpy's
    SIMD cos/sin; each vertex is matched to its profile point (nearest (r, z)) and angle step
    (nearest multiple of ``2 pi / sections``), both far apart compared to any rounding, and put
    back exactly there. Vertices on the axis are (0, 0, z).
    """
    theta = np.linspace(0.0, np.pi * 2.0, sections + 1)
    r_z = np.stack([exact.hypot(v[:, 0], v[:, 1]), v[:, 2]], axis=1)
    i = np.argmin(((r_z[:, None, :] - profile_rz[None, :, :]) ** 2).sum(axis=2), axis=1)
    k = np.rint(exact.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi / sections)).astype(np.int64) % sections
    r = profile_rz[i, 0]
    out = np.empty_like(v)
    out[:, 0] = np.where(r == 0, 0.0, r * exact.cos(theta[k]))
    out[:, 1] = np.where(r == 0, 0.0, r * exact.sin(theta[k]))
    out[:, 2] = profile_rz[i, 1]
    return out


def spheres(
    centers: np.ndarray,
    radii: np.ndarray,
    subdivisions: int = 1,
    rng: np.random.Generator | None = None,
    roughness: float = 0.0,
) -> trimesh.Trimesh:
    """N icospheres (ellipsoids if ``radii`` is (N, 3)), optionally made lumpy.

    centers: (N, 3); radii: (N,) or (N, 3) metres; subdivisions: 0 -> 20, 1 -> 80, 2 -> 320 triangles each.
    roughness: relative radial perturbation per vertex (needs ``rng``), e.g. 0.25 for rocks.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    n = len(centers)
    radii = np.asarray(radii, dtype=np.float64)
    radii = np.broadcast_to(radii.reshape(n, -1), (n, 3)) if radii.ndim else np.full((n, 3), float(radii))
    tv, tf = _unit_sphere(int(subdivisions))
    local = np.broadcast_to(tv, (n,) + tv.shape) * radii[:, None, :]
    if roughness > 0:
        if rng is None:
            raise ValueError("spheres: roughness > 0 needs an rng")
        # smooth lumps: a few random low-order harmonics per instance
        k = rng.standard_normal((n, 4, 3))
        ph = rng.uniform(0, 2 * np.pi, (n, 4))
        amp = rng.uniform(0.3, 1.0, (n, 4)) / np.arange(1, 5)
        arg = np.einsum("tj,nkj->ntk", tv, k) * 1.5 + ph[:, None, :]
        bump = (exact.sin(arg) * amp[:, None, :]).sum(-1) / amp.sum(-1, keepdims=True)
        local = local * (1.0 + roughness * bump)[:, :, None]
    v = local + centers[:, None, :]
    f = tf[None] + (np.arange(n) * len(tv))[:, None, None]
    return mesh(v.reshape(-1, 3), f.reshape(-1, 3))


_LEAF_TEMPLATES = {
    # unit leaf in its own x-y plane, centred near the origin
    "triangle": (
        np.array([[0.0, 3**-0.5, 0.0], [-0.5, -0.5 * 3**-0.5, 0.0], [0.5, -0.5 * 3**-0.5, 0.0]]),
        np.array([[0, 1, 2]]),
    ),  # side 1
    "needle": (np.array([[0.0, 0.5, 0.0], [-0.06, -0.5, 0.0], [0.06, -0.5, 0.0]]), np.array([[0, 1, 2]])),
    "quad": (
        np.array([[0.0, 0.6, 0.0], [-0.35, 0.0, 0.0], [0.0, -0.6, 0.0], [0.35, 0.0, 0.0]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
    ),
}


def triangle_soup(
    rng: np.random.Generator,
    centers: np.ndarray,
    size_m,
    shape: str = "triangle",
    rotations: np.ndarray | None = None,
) -> trimesh.Trimesh:
    """Many small leaves at once: one randomly oriented leaf per centre.

    centers: (N, 3) leaf centres; size_m: scalar or (N,) leaf length, metres;
    shape: ``"triangle"`` (1 triangle), ``"needle"`` (1 thin triangle), ``"quad"`` (a 2-triangle rhombus);
    rotations: (N, 3, 3) or None for uniformly random orientations.
    """
    if shape not in _LEAF_TEMPLATES:
        raise ValueError(f"unknown leaf shape {shape!r}; known: {', '.join(_LEAF_TEMPLATES)}")
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    n = len(centers)
    tv, tf = _LEAF_TEMPLATES[shape]
    rot = random_rotations(rng, n) if rotations is None else rotations
    size = np.broadcast_to(np.asarray(size_m, dtype=np.float64), (n,))
    return instance(tv, tf, rot, centers, np.repeat(size[:, None], 3, axis=1))


def height_field(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> trimesh.Trimesh:
    """A grid surface: ``xs (nx,)``, ``ys (ny,)`` increasing, ``z (ny, nx)`` heights; 2 (nx-1)(ny-1) triangles, normals up."""
    xs, ys, z = np.asarray(xs, float), np.asarray(ys, float), np.asarray(z, float)
    nx, ny = len(xs), len(ys)
    if z.shape != (ny, nx):
        raise ValueError(f"height_field: z must be ({ny}, {nx}), got {z.shape}")
    gx, gy = np.meshgrid(xs, ys)
    v = np.stack([gx.ravel(), gy.ravel(), z.ravel()], axis=1)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return mesh(v, f)


def convex(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull (scipy qhull, as trimesh makes it: ``scenes.hull``) of ``points (K, 3)``, outward normals."""
    return mesh(*convex_hull_arrays(points))


def split_by_normal(m: trimesh.Trimesh, up_min: float = 0.5) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """Split ``m`` into (faces whose normal has z > ``up_min``, the rest), e.g. roof tops from walls."""
    n = m.face_normals
    up = n[:, 2] > up_min
    return _subset(m, up), _subset(m, ~up)


def _subset(m: trimesh.Trimesh, keep: np.ndarray) -> trimesh.Trimesh:
    return mesh(np.asarray(m.vertices), np.asarray(m.faces)[keep])


# --------------------------------------------------------------------------- fields and layouts


class SmoothNoise2D:
    """A smooth random field h(x, y): a sum of random plane waves (random Fourier features).

    wavelength_m: (min, max) of the waves' wavelengths; amplitude_m: the field's standard deviation.
    Deterministic given the rng; evaluate anywhere with ``field(x, y)`` (arrays broadcast, metres).
    """

    def __init__(self, rng: np.random.Generator, amplitude_m: float, wavelength_m=(20.0, 120.0), n_waves: int = 24):
        lo, hi = float(wavelength_m[0]), float(wavelength_m[1])
        if not 0 < lo <= hi:
            raise ValueError(f"SmoothNoise2D: wavelength_m must be 0 < min <= max, got {wavelength_m}")
        lam = exact.exp(rng.uniform(exact.log(lo), exact.log(hi), n_waves))
        theta = rng.uniform(0, 2 * np.pi, n_waves)
        self.k = (2 * np.pi / lam)[:, None] * np.stack([exact.cos(theta), exact.sin(theta)], 1)  # (W, 2)
        self.phase = rng.uniform(0, 2 * np.pi, n_waves)
        w = lam / lam.max()  # long waves carry more energy
        self.amp = w * float(amplitude_m) * np.sqrt(2.0 / np.sum(w**2))

    def __call__(self, x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        arg = x[..., None] * self.k[:, 0] + y[..., None] * self.k[:, 1] + self.phase
        return exact.matmul(exact.cos(arg), self.amp)


def jittered_grid(rng: np.random.Generator, lo, hi, spacing_m: float, jitter: float = 0.45) -> np.ndarray:
    """Points (K, 2) on a grid of ``spacing_m`` over the box ``lo (2,)``-``hi (2,)``, each moved by up to ``jitter`` spacings.

    A blue-noise-like layout: no two points closer than ``(1 - 2 jitter) * spacing_m``.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    gx = np.arange(lo[0] + spacing_m / 2, hi[0], spacing_m)
    gy = np.arange(lo[1] + spacing_m / 2, hi[1], spacing_m)
    g = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    return g + rng.uniform(-jitter, jitter, g.shape) * spacing_m


def polyline_arclength(path: np.ndarray) -> np.ndarray:
    """Cumulative arc length (P,) of a polyline ``path (P, D)``, starting at 0."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_polyline(path: np.ndarray, step_m: float) -> np.ndarray:
    """The polyline ``path (P, D)`` resampled at (nearly) uniform arc-length steps of about ``step_m``."""
    s = polyline_arclength(path)
    n = max(2, int(np.ceil(s[-1] / step_m)) + 1)
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, path[:, k]) for k in range(path.shape[1])], axis=1)


def polyline_frame(path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (P, 2) and left normals (P, 2) of a 2-D polyline ``path (P, 2)`` (central differences)."""
    t = np.gradient(path, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return t, np.stack([-t[:, 1], t[:, 0]], axis=1)


def ribbon(path: np.ndarray, z: np.ndarray, left_m: float, right_m: float, across: int = 2) -> trimesh.Trimesh:
    """A strip along a 2-D polyline: from ``right_m`` right of it to ``left_m`` left of it, at heights ``z (P,)``.

    path: (P, 2) world xy; across: vertices across the strip (>= 2). Normals up.
    Used for roads: the strip spans lateral offsets [-right_m, left_m].
    """
    path = np.asarray(path, float)
    _, normal = polyline_frame(path)
    offs = np.linspace(-right_m, left_m, across)
    xy = path[:, None, :] + offs[None, :, None] * normal[:, None, :]  # (P, A, 2)
    zz = np.broadcast_to(np.asarray(z, float)[:, None], xy.shape[:2])
    # height_field-like indexing with rows = along path, cols = across
    p, a = xy.shape[:2]
    v = np.concatenate([xy.reshape(-1, 2), zz.reshape(-1, 1)], axis=1)
    idx = np.arange(p * a).reshape(p, a)
    i00, i01 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    i11, i10 = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    # rows advance along +tangent, cols along +normal (left): (t, n) right-handed -> normal up
    f = np.concatenate([np.stack([i00, i10, i11], 1), np.stack([i00, i11, i01], 1)])
    return mesh(v, f)


def displace(m: trimesh.Trimesh, rng: np.random.Generator, sigma_m: float) -> trimesh.Trimesh:
    """``m`` with every vertex moved by isotropic Gaussian noise of ``sigma_m`` metres (surface roughness)."""
    if sigma_m <= 0:
        return m
    v = np.asarray(m.vertices) + rng.normal(0.0, sigma_m, (len(m.vertices), 3))
    return mesh(v, np.asarray(m.faces))


def corridor_mask(
    points: np.ndarray, path: np.ndarray, path_z: np.ndarray, half_width_m: float, height_m: float
) -> np.ndarray:
    """(N,) bool: which ``points (N, 3)`` lie in the clearance box of a road: within ``half_width_m``
    of the polyline ``path (P, 2)`` (horizontal distance) and below ``path_z + height_m`` there
    (``path_z (P,)`` the road height at each vertex, interpolated along the nearest segment).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    a, b = path[:-1], path[1:]
    ab = b - a
    ab2 = np.maximum((ab**2).sum(axis=1), 1e-18)
    out = np.zeros(len(points), dtype=bool)
    for lo in range(0, len(points), 2048):
        q = points[lo : lo + 2048, :2]
        u = np.clip(((q[:, None, :] - a[None]) * ab[None]).sum(-1) / ab2, 0.0, 1.0)
        d2 = (((a[None] + u[..., None] * ab[None]) - q[:, None, :]) ** 2).sum(-1)
        k = np.argmin(d2, axis=1)
        r = np.arange(len(q))
        zr = path_z[k] + u[r, k] * (path_z[k + 1] - path_z[k])
        out[lo : lo + 2048] = (d2[r, k] < half_width_m**2) & (points[lo : lo + 2048, 2] < zr + height_m)
    return out


def drop_faces_in_corridor(
    m: trimesh.Trimesh, path: np.ndarray, path_z: np.ndarray, half_width_m: float, height_m: float
) -> trimesh.Trimesh:
    """``m`` without the faces having a vertex inside a road's clearance box (see :func:`corridor_mask`):
    trims branches and leaves that would hang into the space a vehicle drives through."""
    f = np.asarray(m.faces)
    if len(f) == 0:
        return m
    inside = corridor_mask(np.asarray(m.vertices), path, path_z, half_width_m, height_m)
    return mesh(np.asarray(m.vertices), f[~inside[f].any(axis=1)])


Field = Callable[[np.ndarray, np.ndarray], np.ndarray]


def place(m: trimesh.Trimesh, x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> trimesh.Trimesh:
    """``m`` rotated by ``yaw`` (rad) about z and moved to (x, y, z) (m): a copy, in the frame the numbers are in."""
    from voxbench.pose import make_pose

    return transform(m, make_pose(rotation_z(yaw), (x, y, z)))
