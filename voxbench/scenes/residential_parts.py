"""The residential street's parts, each in its local frame: detached houses (windows, door and porch, gable or
hip roof, chimney, attached garage), hedges, picket fences and board fences.
"""

from __future__ import annotations

import numpy as np
import trimesh

from . import geometry as g

from voxbench import exact


def _lohi(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float).reshape(-1, 3), np.asarray(hi, float).reshape(-1, 3)
    return g.boxes((lo + hi) / 2, hi - lo)


def _pitched_roof(
    w: float, d: float, z: float, pitch: float, overhang: float, hip: bool, ridge_along_x: bool
) -> trimesh.Trimesh:
    """A solid gable or hip roof over the footprint [-w/2, w/2] x [0, d] with eaves at height z."""
    if not ridge_along_x:  # build it on the swapped footprint, then map (x, y) -> (y - w/2, x + d/2)
        v = np.asarray(_pitched_roof(d, w, z, pitch, overhang, hip, True).vertices)
        return g.convex(np.c_[v[:, 1] - w / 2, v[:, 0] + d / 2, v[:, 2]])
    o = overhang
    half = d / 2 + o
    rise = (d / 2) * exact.tan(pitch)
    end = o if hip else 0.15  # gable ends overhang only a little
    x0, x1 = -w / 2 - end, w / 2 + end
    eave = [[x0, d / 2 - half, z], [x1, d / 2 - half, z], [x0, d / 2 + half, z], [x1, d / 2 + half, z]]
    under = [[p[0], p[1], z - 0.2] for p in eave]
    rx = max(w / 2 - d / 2, 0.3) if hip else x1  # hips slope in by half the span
    ridge = [[-rx, d / 2, z + rise], [rx, d / 2, z + rise]]
    return g.convex(np.array(eave + under + ridge))


def house(
    rng: np.random.Generator,
    *,
    width_m: float | None = None,
    depth_m: float | None = None,
    storeys: int | None = None,
    garage: bool | None = None,
) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A detached house in its local frame: returns (walls and details, roof) meshes.

    Local frame: main footprint x in [-width/2, width/2], y in [0, depth], front wall in the plane
    y = 0 facing -y, ground at z = 0 (a plinth reaches 0.6 m below for sloping lots). A garage,
    when present, is attached at +x.
    """
    w = rng.uniform(9.0, 15.0) if width_m is None else width_m
    d = rng.uniform(8.0, 12.0) if depth_m is None else depth_m
    n = int(rng.integers(1, 3)) if storeys is None else storeys
    sh = rng.uniform(2.7, 3.0)
    wall_h = 0.4 + n * sh
    walls = [
        _lohi([-w / 2, 0, -0.6], [w / 2, d, wall_h]),
        _lohi([-w / 2 - 0.08, -0.08, -0.6], [w / 2 + 0.08, d + 0.08, 0.4]),
    ]
    door_x = _windows(rng, walls, w, d, n, sh)
    roofs = _door_and_porch(rng, walls, door_x)
    pitch = _roof(rng, walls, roofs, w, d, wall_h)
    if rng.random() < 0.5:  # chimney through the roof
        cx = rng.uniform(-w / 2 + 1, w / 2 - 1)
        cy = rng.uniform(1.5, d - 1.5)
        top_z = wall_h + (min(w, d) / 2) * exact.tan(pitch) + 1.0
        walls.append(_lohi([cx - 0.35, cy - 0.35, wall_h - 0.5], [cx + 0.35, cy + 0.35, top_z]))
    _garage(rng, walls, roofs, w, garage)
    return g.concatenate(walls), g.concatenate(roofs)


def _windows(rng: np.random.Generator, walls: list, w: float, d: float, n: int, sh: float) -> float:
    """The house's windows on the front and the sides (into ``walls``); returns the door's x (it takes one
    ground-floor bay of the front)."""
    # windows: protruding frames with sills, optional shutters, on the front and the sides
    ww, wh = rng.uniform(0.9, 1.5), rng.uniform(1.1, 1.6)
    n_front = max(2, int(w // 2.8))
    xs = np.linspace(-w / 2 + 1.3, w / 2 - 1.3, n_front)
    zs = 0.4 + 0.9 + sh * np.arange(n)
    X, Z = np.meshgrid(xs, zs)
    X, Z = X.ravel(), Z.ravel()
    door_x = xs[int(rng.integers(len(xs)))] if n_front > 2 else 0.0
    keep = ~((np.abs(X - door_x) < 0.1) & (Z < 0.4 + sh))  # the door takes one ground-floor bay
    X, Z = X[keep], Z[keep]
    k = len(X)
    walls.append(_lohi(np.c_[X - ww / 2, np.full(k, -0.1), Z], np.c_[X + ww / 2, np.zeros(k), Z + wh]))  # frames
    walls.append(
        _lohi(np.c_[X - ww / 2 - 0.1, np.full(k, -0.18), Z - 0.08], np.c_[X + ww / 2 + 0.1, np.zeros(k), Z])
    )  # sills
    if rng.random() < 0.4:  # shutters
        for s in (-1, 1):
            xc = X + s * (ww / 2 + 0.3)
            walls.append(_lohi(np.c_[xc - 0.25, np.full(k, -0.06), Z], np.c_[xc + 0.25, np.zeros(k), Z + wh]))
    ys = np.linspace(2.0, d - 2.0, max(1, int(d // 4)))
    Y, Zs = np.meshgrid(ys, zs)
    Y, Zs = Y.ravel(), Zs.ravel()
    k = len(Y)
    for s in (-1, 1):
        xw = s * w / 2
        walls.append(
            _lohi(
                np.c_[np.full(k, min(xw, xw + s * 0.1)), Y - ww / 2, Zs],
                np.c_[np.full(k, max(xw, xw + s * 0.1)), Y + ww / 2, Zs + wh],
            )
        )
    return door_x


def _door_and_porch(rng: np.random.Generator, walls: list, door_x: float) -> list:
    """The front door and, often, a porch (deck and posts into ``walls``); returns the roofs so far (the porch's)."""
    # door and porch
    walls.append(_lohi([door_x - 0.55, -0.08, 0.4], [door_x + 0.55, 0.0, 0.4 + 2.15]))
    roofs = []
    if rng.random() < 0.6:
        pw, pd = rng.uniform(2.2, 4.0), rng.uniform(1.5, 2.4)
        walls.append(_lohi([door_x - pw / 2, -pd, -0.3], [door_x + pw / 2, 0, 0.35]))  # porch deck
        posts_x = np.array([door_x - pw / 2 + 0.15, door_x + pw / 2 - 0.15])
        walls.append(
            g.frustums(
                np.c_[posts_x, np.full(2, -pd + 0.15), np.full(2, 0.35)],
                np.c_[posts_x, np.full(2, -pd + 0.15), np.full(2, 0.4 + 2.5)],
                0.08,
                0.08,
                sections=6,
            )
        )
        roofs.append(
            g.oriented_boxes(
                np.array([[door_x, -pd / 2, 0.4 + 2.6]]),
                np.array([[pw + 0.4, pd + 0.6, 0.12]]),
                g.rotation_axis_angle((1, 0, 0), -0.25)[None],
            )
        )
    return roofs


def _roof(rng: np.random.Generator, walls: list, roofs: list, w: float, d: float, wall_h: float) -> float:
    """The main roof, gable or hip: its slopes and soffits into ``roofs``, its gable ends into ``walls``; returns
    its pitch."""
    # roof
    pitch = rng.uniform(np.deg2rad(22), np.deg2rad(40))
    hip = rng.random() < 0.4
    along_x = rng.random() < 0.75
    roof = _pitched_roof(w, d, wall_h, pitch, rng.uniform(0.35, 0.6), hip, along_x)
    top, rest = g.split_by_normal(roof, 0.15)
    down = rest.face_normals[:, 2] < -0.5
    roofs += [top, g.mesh(rest.vertices, rest.faces[down])]  # slopes and soffits
    walls.append(g.mesh(rest.vertices, rest.faces[~down]))  # gable ends
    return pitch


def _garage(rng: np.random.Generator, walls: list, roofs: list, w: float, garage: bool | None) -> None:
    """An attached garage at +x (drawn unless ``garage`` says), with its door panel and roof."""
    has_garage = (rng.random() < 0.6) if garage is None else garage
    if has_garage:
        gw, gd = rng.uniform(5.5, 7.0), rng.uniform(6.0, 7.5)
        gx0 = w / 2
        walls.append(_lohi([gx0, 0.3, -0.6], [gx0 + gw, 0.3 + gd, 2.8]))
        walls.append(_lohi([gx0 + 0.4, 0.22, 0.0], [gx0 + gw - 0.4, 0.3, 2.3]))  # garage door panel
        groof = _pitched_roof(gw, gd, 2.8, rng.uniform(0.3, 0.5), 0.3, False, True)
        groof = g.mesh(np.asarray(groof.vertices) + [gx0 + gw / 2, 0.3, 0], groof.faces)
        top, rest = g.split_by_normal(groof, 0.15)
        roofs.append(top)
        walls.append(rest)


def hedge(
    rng: np.random.Generator,
    length_m: float,
    *,
    height_m: float = 1.4,
    thickness_m: float = 0.8,
    leaf_size_m: float = 0.15,
    leaves_per_m2: float = 28.0,
) -> trimesh.Trimesh:
    """A clipped hedge along local x from 0 to ``length_m`` (centred on y = 0): a dense core with a fuzzy leaf skin."""
    L, H, T = float(length_m), float(height_m), float(thickness_m)
    core = _lohi([0.15, -T / 2 + 0.18, 0.0], [L - 0.15, T / 2 - 0.18, H - 0.18])
    # leaves on the two long faces and the top, 0-0.2 m proud of the core
    area = 2 * L * H + L * T
    n = int(leaves_per_m2 * area)
    face = rng.choice(3, size=n, p=[L * H / area, L * H / area, L * T / area])
    u = rng.uniform(0, 1, n)
    v = rng.uniform(0, 1, n)
    depth = rng.uniform(-0.05, 0.2, n)
    x = u * L
    y = np.where(face == 0, -T / 2 + 0.18 - depth, np.where(face == 1, T / 2 - 0.18 + depth, (v - 0.5) * T))
    z = np.where(face == 2, H - 0.18 + depth, v * H)
    leaves = g.triangle_soup(rng, np.c_[x, y, z], leaf_size_m * rng.uniform(0.6, 1.4, n))
    return g.concatenate([core, leaves])


def picket_fence(
    rng: np.random.Generator, length_m: float, *, height_m: float = 1.0, spacing_m: float = 0.14
) -> trimesh.Trimesh:
    """A picket fence along local x from 0 to ``length_m``: posts every 2.4 m, two rails and pickets."""
    L = float(length_m)
    posts = np.arange(0.0, L + 1e-6, 2.4)
    pk = np.arange(spacing_m / 2, L, spacing_m)
    parts = [
        g.boxes(
            np.c_[posts, np.zeros(len(posts)), np.full(len(posts), (height_m + 0.1) / 2)],
            np.tile([0.09, 0.09, height_m + 0.1], (len(posts), 1)),
        ),
        g.boxes(np.array([[L / 2, 0.06, 0.3], [L / 2, 0.06, height_m - 0.25]]), np.tile([L, 0.03, 0.08], (2, 1))),
        g.boxes(
            np.c_[pk, np.full(len(pk), 0.09), np.full(len(pk), height_m / 2)],
            np.tile([0.07, 0.02, height_m], (len(pk), 1)),
        ),
    ]
    return g.concatenate(parts)


def board_fence(rng: np.random.Generator, length_m: float, *, height_m: float = 1.8) -> trimesh.Trimesh:
    """A solid board fence along local x from 0 to ``length_m``: panels between posts every 2.4 m, gaps at the bottom."""
    L = float(length_m)
    posts = np.arange(0.0, L + 1e-6, 2.4)
    n = len(posts) - 1
    parts = [
        g.boxes(
            np.c_[posts, np.zeros(len(posts)), np.full(len(posts), height_m / 2)],
            np.tile([0.1, 0.1, height_m], (len(posts), 1)),
        )
    ]
    if n > 0:
        mid = (posts[:-1] + posts[1:]) / 2
        parts.append(
            g.boxes(
                np.c_[mid, np.full(n, 0.07), np.full(n, (height_m + 0.08) / 2)],
                np.tile([2.3, 0.03, height_m - 0.08], (n, 1)),
            )
        )
    return g.concatenate(parts)
