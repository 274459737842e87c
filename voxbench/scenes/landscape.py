"""The landscape the outdoor scenes share: trees with porous leafy crowns, bushes, rocks, and rolling terrain with a
road corridor flattened into it.

:func:`deciduous_tree`, :func:`conifer_tree`, :func:`bush` and :func:`rocks` are the vegetation builders
of the forest, city and residential scenes; :class:`Terrain` is the ground of the forest and the
residential scenes. Crowns and bushes are clouds of thousands of small, randomly oriented leaf triangles
in fuzzy clusters, made in bulk from numpy arrays: they are porous (beams pass between clusters) and look
different from every viewpoint, which is what makes D2D biased on them (perspective shift).

Local frames: a tree, bush or rock stands on z = 0 at its position; world frame of :class:`Terrain`: x along
the road, y across it, z up, metres.
"""

from __future__ import annotations

import numpy as np
import trimesh

from . import geometry as g

from voxbench import exact

__all__ = ["deciduous_tree", "conifer_tree", "bush", "rocks", "Terrain"]


# --------------------------------------------------------------------------- vegetation


def _ellipsoid_exit(p: np.ndarray, d: np.ndarray, centre: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance (N,) from points ``p (N, 3)`` along unit ``d (N, 3)`` to the boundary of an ellipsoid containing them."""
    q, e = (p - centre) / radii, d / radii
    a, b, c = (e * e).sum(1), 2 * (q * e).sum(1), (q * q).sum(1) - 1.0
    return (-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))) / (2 * a)


def _in_ellipsoid_shell(rng, n: int, centre, radii, inner: float) -> np.ndarray:
    """``n`` points (n, 3) uniform in direction, radius fraction in [inner, 1] of an ellipsoid (biased outward)."""
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = exact.power(rng.uniform(inner**3, 1.0, n), 1 / 3)
    return np.asarray(centre) + d * r[:, None] * np.asarray(radii)


def _clustered_leaves(
    rng, cluster_centres: np.ndarray, n_leaves: int, spread_m: float, size_m: float, shape: str = "triangle"
) -> trimesh.Trimesh:
    """``n_leaves`` leaves spread (Gaussian, ``spread_m``) around randomly chosen cluster centres."""
    k = rng.integers(0, len(cluster_centres), n_leaves)
    pts = cluster_centres[k] + rng.normal(0.0, spread_m, (n_leaves, 3)) * rng.uniform(0.4, 1.0, (n_leaves, 1))
    return g.triangle_soup(rng, pts, size_m * rng.uniform(0.65, 1.35, n_leaves), shape=shape)


def deciduous_tree(
    rng: np.random.Generator,
    base,
    *,
    height_m: float = 14.0,
    crown_radius_m: float = 4.0,
    crown_base_frac: float = 0.4,
    trunk_radius_m: float = 0.25,
    n_branches: int = 9,
    n_leaves: int = 1400,
    leaf_size_m: float = 0.3,
    cluster_spread_m: float = 0.45,
) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A broadleaf tree standing at ``base (3,)`` world: returns (trunk and branches, foliage) meshes.

    The trunk is a bent, tapered stack of frustums with a root flare; ``n_branches`` primary
    branches leave it inside the crown and reach towards the crown's ellipsoid boundary, each
    with a few twigs; ``n_leaves`` leaf triangles of about ``leaf_size_m`` are spread in fuzzy
    clusters (``cluster_spread_m``) at twig ends, along branches and in the crown's outer shell.
    About ``64 + 28 n_branches`` trunk triangles and ``n_leaves`` leaf triangles.
    """
    base = np.asarray(base, dtype=np.float64)
    H = float(height_m)
    hb = H * crown_base_frac
    crown_c = base + [0, 0, hb + (H - hb) / 2]
    radii = np.array([crown_radius_m, crown_radius_m, (H - hb) / 2]) * rng.uniform(0.85, 1.15, 3)
    lean = rng.normal(0, 0.04, 2)
    crown_c[:2] += lean * H * 0.5
    # trunk: 4 bent segments from just below the ground to 70% of the crown
    top = hb + 0.7 * (H - hb)
    zs = np.array([-0.3, 0.8, hb * 0.6, hb, top])
    wobble = np.c_[np.cumsum(rng.normal(0, 0.08, (len(zs), 2)), axis=0)] + np.outer(zs / top, lean * H * 0.5)
    pts = base + np.c_[wobble, zs]
    r = trunk_radius_m * np.array([1.35, 1.0, 0.85, 0.7, 0.3])
    parts = [g.frustums(pts[:-1], pts[1:], r[:-1], r[1:], sections=8, caps=False)]

    def trunk_at(z):
        return np.stack([np.interp(z, zs, pts[:, 0]), np.interp(z, zs, pts[:, 1]), base[2] + z], -1), np.interp(
            z, zs, r
        )

    # primary branches: golden-angle azimuths, rising, reaching 70-95% of the way to the crown boundary
    nb = int(n_branches)
    zb = np.sort(rng.uniform(hb * 0.95, top * 0.95, nb))
    az = np.arange(nb) * 2.39996 + rng.uniform(0, 2 * np.pi)
    el = rng.uniform(0.35, 1.0, nb)
    d = np.c_[exact.cos(az) * exact.cos(el), exact.sin(az) * exact.cos(el), exact.sin(el)]
    p0, r0 = trunk_at(zb)
    length = _ellipsoid_exit(p0, d, crown_c, radii) * rng.uniform(0.7, 0.95, nb)
    mid = p0 + d * length[:, None] * 0.5 + [0, 0, 0.0]
    mid[:, 2] += length * 0.08
    end = p0 + d * length[:, None]
    rb = r0 * 0.55
    parts.append(
        g.frustums(
            np.r_[p0, mid],
            np.r_[mid, end],
            np.r_[rb, rb * 0.6],
            np.r_[rb * 0.6, np.full(nb, 0.02)],
            sections=4,
            caps=False,
        )
    )
    # twigs: 2 per branch from its outer half
    nt = 2
    t = rng.uniform(0.45, 0.9, (nb, nt))
    tp0 = (p0[:, None] + t[..., None] * (end - p0)[:, None]).reshape(-1, 3)
    td = np.repeat(d, nt, axis=0) + rng.normal(0, 0.6, (nb * nt, 3))
    td /= np.linalg.norm(td, axis=1, keepdims=True)
    tl = np.repeat(length, nt) * rng.uniform(0.25, 0.45, nb * nt)
    tend = tp0 + td * tl[:, None]
    parts.append(g.frustums(tp0, tend, 0.03, 0.01, sections=3, caps=False))
    # leaf clusters: twig ends, points along twigs and branch tips, and the crown's outer shell
    along = tp0 + (tend - tp0) * rng.uniform(0.3, 1.0, (nb * nt, 1))
    shell = _in_ellipsoid_shell(rng, max(8, nb * 3), crown_c, radii * 0.9, 0.6)
    centres = np.r_[tend, along, end, shell]
    foliage = _clustered_leaves(rng, centres, int(n_leaves), cluster_spread_m, leaf_size_m)
    return g.concatenate(parts), foliage


def conifer_tree(
    rng: np.random.Generator,
    base,
    *,
    height_m: float = 18.0,
    crown_radius_m: float = 3.0,
    crown_base_frac: float = 0.25,
    trunk_radius_m: float = 0.25,
    whorl_spacing_m: float = 1.2,
    n_leaves: int = 1400,
    leaf_size_m: float = 0.25,
) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A spruce-like conifer at ``base (3,)``: returns (trunk and branches, foliage) meshes.

    A straight tapered trunk to the top; whorls of 3-5 slightly drooping branches every
    ``whorl_spacing_m`` whose length shrinks linearly to the top (a cone of base radius
    ``crown_radius_m``); ``n_leaves`` sprig triangles spread along the branches.
    """
    base = np.asarray(base, dtype=np.float64)
    H = float(height_m)
    hb = H * crown_base_frac
    zs = np.array([-0.3, hb, 0.6 * H, H])
    lean = rng.normal(0, 0.01, 2)
    pts = base + np.c_[np.outer(zs, lean), zs]
    r = trunk_radius_m * np.array([1.25, 0.8, 0.45, 0.05])
    parts = [g.frustums(pts[:-1], pts[1:], r[:-1], r[1:], sections=8, caps=False)]
    zw = np.arange(hb, H - 0.4, whorl_spacing_m) + rng.uniform(
        -0.15, 0.15, len(np.arange(hb, H - 0.4, whorl_spacing_m))
    )
    per = rng.integers(3, 6, len(zw))
    zb = np.repeat(zw, per)
    nbr = len(zb)
    az = rng.uniform(0, 2 * np.pi, nbr)
    droop = rng.uniform(-0.35, 0.05, nbr)
    length = crown_radius_m * (H - zb) / (H - hb) * rng.uniform(0.75, 1.1, nbr) + 0.25
    d = np.c_[exact.cos(az) * exact.cos(droop), exact.sin(az) * exact.cos(droop), exact.sin(droop)]
    p0 = base + np.c_[np.outer(zb, lean), zb]
    end = p0 + d * length[:, None]
    parts.append(g.frustums(p0, end, np.interp(zb, zs, r) * 0.3 + 0.01, 0.008, sections=3, caps=False))
    # sprigs: along each branch, proportional to its length, hanging in a flat spray around it
    w = length / length.sum()
    k = rng.choice(nbr, size=int(n_leaves), p=w)
    tt = exact.power(rng.uniform(0.15, 1.0, int(n_leaves)), 0.7)
    spread = 0.12 + 0.12 * length[k]
    off = rng.normal(0, 1, (int(n_leaves), 3)) * spread[:, None] * [1, 1, 0.5]
    centres = p0[k] + tt[:, None] * (end[k] - p0[k]) + off
    foliage = g.triangle_soup(rng, centres, leaf_size_m * rng.uniform(0.6, 1.3, int(n_leaves)), shape="triangle")
    return g.concatenate(parts), foliage


def bush(
    rng: np.random.Generator,
    base,
    *,
    radius_m: float = 0.9,
    leaf_density_per_m3: float = 100.0,
    leaf_size_m: float = 0.18,
    max_leaves: int = 600,
) -> tuple[trimesh.Trimesh, int]:
    """A bush at ``base (3,)``: a fuzzy, squat ellipsoid of leaves with a few stems; returns (mesh, n_leaves).

    radius_m: horizontal radius (height about 0.7 of it above the ground); the leaf count is
    ``leaf_density_per_m3`` times the half-ellipsoid's volume, at most ``max_leaves``.
    """
    base = np.asarray(base, dtype=np.float64)
    radii = np.array([radius_m, radius_m * rng.uniform(0.7, 1.0), radius_m * rng.uniform(0.6, 0.85)])
    vol = 2.0 / 3.0 * np.pi * radii.prod()
    n = int(min(max_leaves, max(20, leaf_density_per_m3 * vol)))
    centre = base + [0, 0, radii[2] * 0.25]
    pts = _in_ellipsoid_shell(rng, n, centre, radii, 0.35)
    pts[:, 2] = np.maximum(pts[:, 2], base[2] + 0.05)
    leaves = g.triangle_soup(rng, pts, leaf_size_m * rng.uniform(0.6, 1.4, n))
    ns = int(rng.integers(3, 6))
    tips = _in_ellipsoid_shell(rng, ns, centre, radii * 0.7, 0.5)
    stems = g.frustums(np.tile(base, (ns, 1)), tips, 0.025, 0.008, sections=3, caps=False)
    return g.concatenate([stems, leaves]), n


def rocks(
    rng: np.random.Generator, positions: np.ndarray, *, size_m=(0.3, 1.2), roughness: float = 0.3
) -> trimesh.Trimesh:
    """Lumpy, flattened boulders at ``positions (N, 3)`` (their base), sizes uniform in ``size_m``, sunk a third into the ground."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = len(positions)
    s = rng.uniform(size_m[0], size_m[1], n)
    radii = s[:, None] * np.c_[np.ones(n), rng.uniform(0.6, 1.0, n), rng.uniform(0.4, 0.7, n)]
    centres = positions + np.c_[np.zeros((n, 2)), radii[:, 2] * 0.4]
    m = g.spheres(centres, radii, subdivisions=1, rng=rng, roughness=roughness)
    # random yaw per rock
    yaw = rng.uniform(0, 2 * np.pi, n)
    v = np.asarray(m.vertices).reshape(n, -1, 3) - centres[:, None]
    v = np.einsum("nij,ntj->nti", g.rotation_z(yaw), v) + centres[:, None]
    return g.mesh(v.reshape(-1, 3), m.faces)


# --------------------------------------------------------------------------- terrain and road


class Terrain:
    """Rolling terrain with a road corridor flattened into it.

    The road centre line is ``y = road_y(x)``; the road surface height ``road_z(x)`` follows the
    terrain smoothed along x. Ground height ``height(x, y)`` blends from the road height at the
    corridor to the raw terrain beyond ``flat_m + ramp_m`` from the centre line, with a shallow
    ditch just past the shoulder.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        length_m: float,
        relief_m: float,
        road_curve_m: float,
        flat_m: float,
        ramp_m: float = 6.0,
        ditch_m: float = 0.3,
        bump_m: float = 0.12,
    ):
        self.hills = g.SmoothNoise2D(rng, relief_m, (40.0, 200.0))
        self.bumps = g.SmoothNoise2D(rng, bump_m, (2.0, 8.0))
        lam = rng.uniform(180.0, 400.0, 2)
        ph = rng.uniform(0, 2 * np.pi, 2)
        amp = road_curve_m * np.array([0.7, 0.3])
        self._curve = (2 * np.pi / lam, ph, amp)
        self.flat_m, self.ramp_m, self.ditch_m = flat_m, ramp_m, ditch_m  # flat_m: road half width + shoulder
        xs = np.arange(-50.0, length_m + 51.0, 1.0)
        raw_c = self.hills(xs, self.road_y(xs))
        self._road_xs = xs
        self._road_zs = exact.gaussian_filter1d(raw_c, 15.0, mode="nearest")

    def road_y(self, x) -> np.ndarray:
        w, ph, amp = self._curve
        x = np.asarray(x, dtype=np.float64)
        return (amp * exact.sin(np.multiply.outer(x, w) + ph)).sum(-1)

    def road_dy(self, x) -> np.ndarray:
        w, ph, amp = self._curve
        x = np.asarray(x, dtype=np.float64)
        return (amp * w * exact.cos(np.multiply.outer(x, w) + ph)).sum(-1)

    def road_z(self, x) -> np.ndarray:
        return np.interp(x, self._road_xs, self._road_zs)

    def lateral(self, x, y) -> np.ndarray:
        """Signed distance (left +) of points from the road centre line, metres (small-curvature approximation)."""
        return (np.asarray(y) - self.road_y(x)) / np.sqrt(1.0 + self.road_dy(x) ** 2)

    def height(self, x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        d = np.abs(self.lateral(x, y))
        raw = self.hills(x, y) + self.bumps(x, y)
        u = np.clip((d - self.flat_m) / self.ramp_m, 0.0, 1.0)
        blend = u * u * (3 - 2 * u)
        ditch = self.ditch_m * exact.exp(-(((d - self.flat_m - 1.2) / 0.9) ** 2))
        under_road = 0.25 * (d < self.flat_m - 0.8)  # keep the terrain clearly below the asphalt
        return self.road_z(x) + blend * (raw - self.road_z(x)) - ditch * (d > self.flat_m) - under_road
