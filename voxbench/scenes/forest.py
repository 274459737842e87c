"""Forest-highway scenes: rolling terrain, a two-lane road through it, trees with porous leafy crowns, bushes and rocks.

:func:`make_forest` builds the scene from the vegetation, rocks and terrain of :mod:`voxbench.scenes.landscape`
(which the city and residential scenes share).

World frame: x along the road (the road starts near x = 0 and runs to ``length_m``), y across it
(the terrain spans ``-width_m / 2 .. width_m / 2``), z up, metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from . import geometry as g
from .base import Scene, SceneBuilder, SceneParam
from .landscape import Terrain, bush, conifer_tree, deciduous_tree, rocks

from voxbench import exact

__all__ = ["make_forest", "deciduous_tree", "conifer_tree", "bush", "rocks", "Terrain"]


# What a recipe's ``[scene] params`` may set, with units and ranges (type: the default's; see SceneParam).
PARAMS: dict[str, SceneParam] = {
    "length_m": SceneParam("m", 20.0, 5000.0),
    "width_m": SceneParam("m", 10.0, 2000.0),
    "ground_resolution_m": SceneParam("m", 0.1, 10.0),
    "ground_noise_m": SceneParam("m", 0.0, 1.0),
    "terrain_relief_m": SceneParam("m", 0.0, 50.0),
    "road_width_m": SceneParam("m", 2.0, 50.0),
    "shoulder_m": SceneParam("m", 0.0, 20.0),
    "road_curve_m": SceneParam("m", 0.0, 100.0),
    "tree_spacing_m": SceneParam("m", 1.0, 100.0),
    "tree_clearance_m": SceneParam("m", 0.0, 50.0),
    "conifer_fraction": SceneParam("1", 0.0, 1.0),
    "tree_height_m": SceneParam("m", 1.0, 60.0),
    "crown_base_frac": SceneParam("1", 0.0, 1.0),
    "leaves_per_tree": SceneParam("count", 0, 20000),
    "leaf_size_m": SceneParam("m", 0.01, 5.0),
    "sapling_spacing_m": SceneParam("m", 1.0, 200.0),
    "sapling_height_m": SceneParam("m", 0.2, 20.0),
    "bush_spacing_m": SceneParam("m", 1.0, 200.0),
    "edge_bush_spacing_m": SceneParam("m", 1.0, 200.0),
    "bush_radius_m": SceneParam("m", 0.05, 10.0),
    "rock_spacing_m": SceneParam("m", 1.0, 500.0),
    "rock_size_m": SceneParam("m", 0.05, 10.0),
    "n_logs": SceneParam("count", 0, 1000),
    "clearance_height_m": SceneParam("m", 1.0, 50.0),
}


def make_forest(
    seed: int,
    *,
    length_m: float = 150.0,
    width_m: float = 60.0,
    ground_resolution_m: float = 1.0,
    ground_noise_m: float = 0.03,
    terrain_relief_m: float = 2.0,
    road_width_m: float = 7.0,
    shoulder_m: float = 1.5,
    road_curve_m: float = 4.0,
    tree_spacing_m: float = 7.5,
    tree_clearance_m: float = 2.5,
    conifer_fraction: float = 0.4,
    tree_height_m=(9.0, 20.0),
    crown_base_frac=(0.1, 0.35),
    leaves_per_tree: int = 800,
    leaf_size_m: float = 0.3,
    sapling_spacing_m: float = 12.0,
    sapling_height_m=(2.0, 6.0),
    bush_spacing_m: float = 8.0,
    edge_bush_spacing_m: float = 4.0,
    bush_radius_m=(0.5, 1.6),
    rock_spacing_m: float = 16.0,
    rock_size_m=(0.25, 1.1),
    n_logs: int = 4,
    clearance_height_m: float = 5.0,
) -> Scene:
    """A stretch of two-lane road through a dense forest.

    seed: everything is drawn from ``numpy.random.default_rng(seed)``.
    length_m x width_m: extent of the terrain (x along the road, y across, centred on y = 0);
    ground_resolution_m: terrain grid step; ground_noise_m: vertex jitter of the terrain (roughness);
    terrain_relief_m: standard deviation of the hills; road_width_m, shoulder_m: asphalt width and
    the flat gravel beside it; road_curve_m: lateral amplitude of the road's gentle curves;
    tree_spacing_m: mean distance between trees (jittered grid: density = 1 / spacing^2);
    tree_clearance_m: no trunk closer than this to the shoulder's edge; conifer_fraction: share of conifers;
    tree_height_m: (min, max); crown_base_frac: (min, max) height of the lowest foliage as a fraction
    of the tree's height (conifers use a third of it: their branches reach lower);
    leaves_per_tree, leaf_size_m: crown leaf triangles and their size;
    sapling_spacing_m, sapling_height_m: young understory trees (crowns within the sensor's view);
    clearance_height_m: branches and leaves are trimmed out of the box over the road and its shoulders
    up to this height (a vehicle can drive the road);
    bush_spacing_m, bush_radius_m; edge_bush_spacing_m: extra bushes along both road edges (the forest edge);
    rock_spacing_m, rock_size_m; n_logs: fallen trunks.
    Defaults give about 200k triangles. Semantic classes: ground, road, trunk, foliage, bush, rock.
    ``Scene.path``: road centre line (P, 2) every metre from x = 0 to ``length_m``;
    ``info["path_z"]``: road surface height there; ``info["ego_lateral_offset_m"]``: the right lane.
    """
    params = {k: v for k, v in locals().items() if k != "seed"}
    site = _site(seed, params)
    _ground(site)
    _road(site)
    counts = {**_trees(site), **_saplings(site), **_bushes(site), **_rocks(site)}
    _logs(site)
    counts["n_leaves"] = counts.pop("leaves_trees") + counts.pop("leaves_saplings")
    info = {
        "generator": "forest",
        "seed": int(seed),
        "params": _jsonable(params),
        "path_z": site.road_z.tolist(),
        "ego_lateral_offset_m": -road_width_m / 4,
        "speed_mps": [11.0, 22.0],
        "start_s": 0.2 * length_m,
        **{k: counts[k] for k in ("n_trees", "n_saplings", "n_conifers", "n_leaves", "n_bushes", "n_rocks")},
    }
    return site.b.build(path=site.path, info=info)


# --------------------------------------------------------------------------- the stages of make_forest
# Each stage draws from the site's one Generator in this order: terrain, ground, trees, saplings,
# bushes, rocks, logs (the order fixes the scene of a seed).


@dataclass
class _Site:
    """What the stages of :func:`make_forest` share: its keywords ``p``, the Generator, the builder, the terrain,
    ``flat`` (road half width + shoulder, m) and, once :func:`_road` ran, the road's centre line and height."""

    p: SimpleNamespace
    rng: np.random.Generator
    b: SceneBuilder
    terrain: Terrain
    flat: float
    path: np.ndarray | None = None
    road_z: np.ndarray | None = None

    def on_terrain(self, pts: np.ndarray) -> np.ndarray:
        """Keep the points (K, 2) standing on the terrain mesh (the jittered grids spill over its edges)."""
        p = self.p
        return pts[(pts[:, 0] >= 0.5) & (pts[:, 0] <= p.length_m - 0.5) & (np.abs(pts[:, 1]) <= p.width_m / 2 - 0.5)]

    def grid(self, spacing_m: float, jitter: float) -> np.ndarray:
        """A jittered grid of positions (K, 2) over the terrain at ``spacing_m``."""
        p = self.p
        return self.on_terrain(
            g.jittered_grid(self.rng, (0.0, -p.width_m / 2), (p.length_m, p.width_m / 2), spacing_m, jitter)
        )

    def off_road(self, pts: np.ndarray, margin_m: float) -> np.ndarray:
        """The points (K, 2) farther than ``flat + margin_m`` from the road's centre line."""
        return pts[np.abs(self.terrain.lateral(pts[:, 0], pts[:, 1])) > self.flat + margin_m]

    def trim(self, m, base, reach_m):
        """Cut what hangs into the road's clearance box (only for plants that can reach it)."""
        if abs(float(self.terrain.lateral(base[0], base[1]))) - reach_m - 1.0 > self.flat:
            return m
        near = np.flatnonzero(np.abs(self.path[:, 0] - base[0]) < reach_m + 10.0)  # the stretch of road it can reach
        if len(near) < 2:
            return m
        sl = slice(near[0], near[-1] + 1)
        return g.drop_faces_in_corridor(m, self.path[sl], self.road_z[sl], self.flat, self.p.clearance_height_m)


def _site(seed: int, params: dict) -> _Site:
    """The Generator of ``seed``, an empty builder and the terrain (the first draws)."""
    p = SimpleNamespace(**params)
    rng = np.random.default_rng(seed)
    flat = p.road_width_m / 2 + p.shoulder_m
    terrain = Terrain(rng, p.length_m, p.terrain_relief_m, p.road_curve_m, flat)
    return _Site(p, rng, SceneBuilder("forest"), terrain, flat)


def _ground(site: _Site) -> None:
    """The terrain as a height field on a ``ground_resolution_m`` grid, its vertices jittered by ``ground_noise_m``."""
    p = site.p
    xs = np.arange(0.0, p.length_m + 1e-9, p.ground_resolution_m)
    ys = np.arange(-p.width_m / 2, p.width_m / 2 + 1e-9, p.ground_resolution_m)
    gx, gy = np.meshgrid(xs, ys)
    ground = g.height_field(xs, ys, site.terrain.height(gx, gy))
    site.b.add(g.displace(ground, site.rng, p.ground_noise_m), "ground", 0)


def _road(site: _Site) -> None:
    """The road: an asphalt ribbon 3 cm above the flattened corridor, a vertex every metre along."""
    p, terrain = site.p, site.terrain
    px = np.arange(0.0, p.length_m + 1e-9, 1.0)
    site.path = np.c_[px, terrain.road_y(px)]
    site.road_z = terrain.road_z(px) + 0.03
    half_road = p.road_width_m / 2
    site.b.add(g.ribbon(site.path, site.road_z, half_road, half_road, across=5), "road", 0)


def _trees(site: _Site) -> dict:
    """Trees on a jittered grid, off the road corridor; returns n_trees, n_conifers and their leaves."""
    p, rng, b, terrain = site.p, site.rng, site.b, site.terrain
    pos = site.off_road(site.grid(p.tree_spacing_m, 0.45), p.tree_clearance_m)
    n_trees = len(pos)
    heights = rng.uniform(p.tree_height_m[0], p.tree_height_m[1], n_trees)
    conifer = rng.random(n_trees) < p.conifer_fraction
    base_z = terrain.height(pos[:, 0], pos[:, 1])
    leaves_total = 0
    for k in range(n_trees):
        base = (pos[k, 0], pos[k, 1], base_z[k])
        h = heights[k]
        n_leaves = int(p.leaves_per_tree * rng.uniform(0.8, 1.2))
        if conifer[k]:
            trunk, foliage = conifer_tree(
                rng,
                base,
                height_m=h,
                crown_radius_m=h * rng.uniform(0.16, 0.24),
                crown_base_frac=rng.uniform(*p.crown_base_frac) / 3,
                trunk_radius_m=h * rng.uniform(0.012, 0.02),
                n_leaves=n_leaves,
                leaf_size_m=p.leaf_size_m * 0.85,
            )
        else:
            trunk, foliage = deciduous_tree(
                rng,
                base,
                height_m=h,
                crown_radius_m=h * rng.uniform(0.2, 0.32),
                crown_base_frac=rng.uniform(*p.crown_base_frac),
                trunk_radius_m=h * rng.uniform(0.013, 0.022),
                n_branches=int(rng.integers(7, 12)),
                n_leaves=n_leaves,
                leaf_size_m=p.leaf_size_m,
            )
        iid = b.new_instance()
        b.add(site.trim(trunk, base, h * 0.4), "trunk", iid)
        b.add(site.trim(foliage, base, h * 0.4), "foliage", iid)
        leaves_total += n_leaves
    return {"n_trees": int(n_trees), "n_conifers": int(conifer.sum()), "leaves_trees": leaves_total}


def _saplings(site: _Site) -> dict:
    """Saplings: young trees of the understory, between the big ones; returns n_saplings and their leaves."""
    p, rng, b, terrain = site.p, site.rng, site.b, site.terrain
    spos = site.off_road(site.grid(p.sapling_spacing_m, 0.5), 1.5)
    sz = terrain.height(spos[:, 0], spos[:, 1])
    leaves_total = 0
    for k in range(len(spos)):
        h = rng.uniform(*p.sapling_height_m)
        base = (spos[k, 0], spos[k, 1], sz[k])
        n_leaves = int(p.leaves_per_tree * 0.25 * h / 4.0 * rng.uniform(0.8, 1.2))
        if rng.random() < p.conifer_fraction:
            trunk, foliage = conifer_tree(
                rng,
                base,
                height_m=h,
                crown_radius_m=h * rng.uniform(0.2, 0.3),
                crown_base_frac=rng.uniform(0.0, 0.15),
                trunk_radius_m=0.03 + 0.01 * h,
                whorl_spacing_m=0.6,
                n_leaves=n_leaves,
                leaf_size_m=p.leaf_size_m * 0.7,
            )
        else:
            trunk, foliage = deciduous_tree(
                rng,
                base,
                height_m=h,
                crown_radius_m=h * rng.uniform(0.25, 0.4),
                crown_base_frac=rng.uniform(0.15, 0.4),
                trunk_radius_m=0.03 + 0.01 * h,
                n_branches=int(rng.integers(4, 7)),
                n_leaves=n_leaves,
                leaf_size_m=p.leaf_size_m * 0.8,
                cluster_spread_m=0.3,
            )
        iid = b.new_instance()
        b.add(site.trim(trunk, base, h * 0.5), "trunk", iid)
        b.add(site.trim(foliage, base, h * 0.5), "foliage", iid)
        leaves_total += n_leaves
    return {"n_saplings": int(len(spos)), "leaves_saplings": leaves_total}


def _bushes(site: _Site) -> dict:
    """Bushes: undergrowth, and (``edge_bush_spacing_m``) a band 1-9 m past each shoulder; returns n_bushes."""
    p, rng, terrain = site.p, site.rng, site.terrain
    bpos = site.off_road(site.grid(p.bush_spacing_m, 0.5), 0.8)
    if p.edge_bush_spacing_m > 0:  # the forest edge: a band of undergrowth 1-9 m past each shoulder
        ex = np.arange(rng.uniform(0, p.edge_bush_spacing_m), p.length_m, p.edge_bush_spacing_m)
        ex = np.r_[ex, ex] + rng.uniform(-1.5, 1.5, 2 * len(ex))
        side = np.r_[np.ones(len(ex) // 2), -np.ones(len(ex) // 2)]
        ey = terrain.road_y(ex) + side * (site.flat + rng.uniform(1.2, 9.0, len(ex)))
        bpos = np.r_[bpos, np.c_[ex, ey]]
    bz = terrain.height(bpos[:, 0], bpos[:, 1])
    for k in range(len(bpos)):
        r = rng.uniform(*p.bush_radius_m)
        m, _ = bush(rng, (bpos[k, 0], bpos[k, 1], bz[k]), radius_m=r)
        site.b.add(site.trim(m, (bpos[k, 0], bpos[k, 1]), r * 1.2), "bush")
    return {"n_bushes": int(len(bpos))}


def _rocks(site: _Site) -> dict:
    """Rocks on a jittered grid off the road, one instance each; returns n_rocks."""
    p = site.p
    rpos = site.off_road(site.grid(p.rock_spacing_m, 0.5), 0.5)
    if len(rpos):
        rz = site.terrain.height(rpos[:, 0], rpos[:, 1])
        rm = rocks(site.rng, np.c_[rpos, rz], size_m=p.rock_size_m)
        per = len(rm.faces) // len(rpos)
        for k in range(len(rpos)):  # one instance per rock
            site.b.add(g.mesh(rm.vertices, rm.faces[k * per : (k + 1) * per]), "rock")
    return {"n_rocks": int(len(rpos))}


def _logs(site: _Site) -> None:
    """``n_logs`` fallen trunks lying on the forest floor, beside the road."""
    p, rng, terrain = site.p, site.rng, site.terrain
    n_logs = p.n_logs
    if not n_logs:
        return
    lx = rng.uniform(0, p.length_m, n_logs)
    side = np.where(rng.random(n_logs) < 0.5, -1.0, 1.0)
    ly = terrain.road_y(lx) + side * rng.uniform(site.flat + 3.0, p.width_m / 2 - 3.0, n_logs)
    ang = rng.uniform(0, np.pi, n_logs)
    ll = rng.uniform(3.0, 8.0, n_logs)
    lr = rng.uniform(0.12, 0.3, n_logs)
    a = np.c_[lx - exact.cos(ang) * ll / 2, ly - exact.sin(ang) * ll / 2]
    c = np.c_[lx + exact.cos(ang) * ll / 2, ly + exact.sin(ang) * ll / 2]
    za = terrain.height(a[:, 0], a[:, 1]) + lr * 0.8
    zc = terrain.height(c[:, 0], c[:, 1]) + lr * 0.8
    for k in range(n_logs):
        site.b.add(
            g.frustums(np.r_[a[k], za[k]][None], np.r_[c[k], zc[k]][None], [lr[k]], [lr[k] * 0.7], sections=8), "trunk"
        )


def _jsonable(params: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()}
