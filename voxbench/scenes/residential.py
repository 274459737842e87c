"""Residential scenes: a gently curving street lined with houses, lawns, hedges, fences, many trees and parked cars.

:func:`make_residential` builds both sides of a street: each lot is a lawn with a house (gable or
hip roof, one or two storeys, window frames and shutters in relief, a porch, a chimney, often an
attached garage), a driveway with a car, foundation bushes and garden beds, a front hedge or
picket fence, board fences around the back yard, and yard trees; street trees stand on the verge
between the curb and the sidewalk. A few cars drive in the opposite lane and people walk on the
sidewalks (actors). World frame: x along the street (0 .. ``length_m``), z up.

One concern, the residential family: the named stages ``make_residential`` runs (street, lawn, road, lots —
house, garden, boundaries, yard trees — verges, actors); its parts (houses, hedges, fences) are in
:mod:`voxbench.scenes.residential_parts`.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from . import geometry as g
from .geometry import place
from .base import Scene, SceneBuilder, SceneParam
from .landscape import Terrain, bush, conifer_tree, deciduous_tree
from .objects import make_car, make_person
from .residential_parts import _lohi, board_fence, hedge, house, picket_fence
from .trajectories import drive_along

from voxbench import exact

__all__ = ["make_residential"]


def _lot_pose(
    path: np.ndarray, tangent: np.ndarray, normal: np.ndarray, i: int, side: int, offset: float
) -> tuple[float, float, float]:
    """(x, y, yaw) of a lot frame whose local y points away from the road on ``side`` (+1 left, -1 right)."""
    p = path[i] + side * offset * normal[i]
    yaw = exact.arctan2(tangent[i, 1], tangent[i, 0]) + (0.0 if side > 0 else np.pi)
    return float(p[0]), float(p[1]), float(yaw)


# What a recipe's ``[scene] params`` may set, with units and ranges (type: the default's; see SceneParam).
PARAMS: dict[str, SceneParam] = {
    "length_m": SceneParam("m", 20.0, 5000.0),
    "lot_depth_m": SceneParam("m", 5.0, 200.0),
    "lot_width_m": SceneParam("m", 5.0, 200.0),
    "road_width_m": SceneParam("m", 2.0, 50.0),
    "verge_m": SceneParam("m", 0.0, 20.0),
    "sidewalk_width_m": SceneParam("m", 0.0, 20.0),
    "road_curve_m": SceneParam("m", 0.0, 100.0),
    "terrain_relief_m": SceneParam("m", 0.0, 50.0),
    "ground_resolution_m": SceneParam("m", 0.1, 10.0),
    "lawn_noise_m": SceneParam("m", 0.0, 1.0),
    "house_setback_m": SceneParam("m", 0.0, 100.0),
    "trees_per_lot": SceneParam("count", 0, 50),
    "ornamental_tree_prob": SceneParam("1", 0.0, 1.0),
    "street_tree_spacing_m": SceneParam("m", 1.0, 500.0),
    "conifer_fraction": SceneParam("1", 0.0, 1.0),
    "hedge_prob": SceneParam("1", 0.0, 1.0),
    "fence_prob": SceneParam("1", 0.0, 1.0),
    "driveway_car_prob": SceneParam("1", 0.0, 1.0),
    "street_parking_prob": SceneParam("1", 0.0, 1.0),
    "n_moving_cars": SceneParam("count", 0, 1000),
    "n_pedestrians": SceneParam("count", 0, 10000),
    "actor_duration_s": SceneParam("s", 1.0, 3600.0),
    "clearance_height_m": SceneParam("m", 1.0, 50.0),
}


def make_residential(
    seed: int,
    *,
    length_m: float = 200.0,
    lot_depth_m: float = 36.0,
    lot_width_m=(20.0, 30.0),
    road_width_m: float = 10.0,
    verge_m: float = 2.0,
    sidewalk_width_m: float = 1.6,
    road_curve_m: float = 6.0,
    terrain_relief_m: float = 0.4,
    ground_resolution_m: float = 1.0,
    lawn_noise_m: float = 0.03,
    house_setback_m=(8.0, 13.0),
    trees_per_lot=(1, 4),
    ornamental_tree_prob: float = 0.6,
    street_tree_spacing_m: float = 16.0,
    conifer_fraction: float = 0.25,
    hedge_prob: float = 0.45,
    fence_prob: float = 0.7,
    driveway_car_prob: float = 0.6,
    street_parking_prob: float = 0.12,
    n_moving_cars: int = 3,
    n_pedestrians: int = 5,
    actor_duration_s: float = 60.0,
    clearance_height_m: float = 4.5,
) -> Scene:
    """A residential street.

    seed: everything is drawn from ``numpy.random.default_rng(seed)``.
    length_m: street length along x; lot_depth_m, lot_width_m (min, max): the lots on both sides;
    road_width_m (two 3.2 m lanes plus parking strips), verge_m (lawn strip with street trees),
    sidewalk_width_m; road_curve_m: lateral amplitude of the street's curves; terrain_relief_m,
    ground_resolution_m, lawn_noise_m: the lawn surface; house_setback_m: (min, max) from the
    sidewalk; trees_per_lot: (min, max) yard trees; ornamental_tree_prob: a small front-yard tree; street_tree_spacing_m; conifer_fraction;
    hedge_prob: front hedge (else maybe a picket fence); fence_prob: board fences around the back
    yard; driveway_car_prob, street_parking_prob: parked cars; n_moving_cars (opposite lane),
    n_pedestrians (sidewalks), actor_duration_s; clearance_height_m: tree parts are trimmed out of the
    box over the road up to this height. Classes: lawn, road, sidewalk, building, roof,
    hedge, fence, trunk, foliage, bush, ground, car, pedestrian. ``Scene.path``: street centre line.
    """
    params = {k: v for k, v in locals().items() if k != "seed"}
    st = _street(seed, params)
    _lawn(st)
    _road(st)
    counts = dict.fromkeys(("n_lots", "n_houses", "n_trees", "n_hedges", "n_fences", "n_parked_cars"), 0)
    _lots(st, counts)
    _verges(st, counts)
    lane = _actors(st)
    info = {
        "generator": "residential",
        "seed": int(seed),
        "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()},
        "path_z": (st.road_z + 0.03).tolist(),
        "ego_lateral_offset_m": -lane,
        "speed_mps": 8.0,
        "start_s": 0.2 * length_m,
        **counts,
        "n_moving_cars": n_moving_cars,
        "n_pedestrians": n_pedestrians,
    }
    return st.b.build(path=st.path, info=info)


# --------------------------------------------------------------------------- the stages of make_residential
# Each stage draws from the street's one Generator in the order make_residential calls them: terrain,
# lawn, lots (per side, per lot: house, driveway car, garden, hedge or fence, back fences, trees),
# verges (per side: street trees, parked cars), actors. The order fixes the scene of a seed.


@dataclass
class _Street:
    """What the stages of :func:`make_residential` share: its keywords ``p``, the Generator, the builder, the
    terrain, the cross-section (``half``: the road's half width; ``sw_in``, ``sw_out``: the sidewalk's edges;
    ``front``: where the lots begin, m from the centre line) and the centre line (``px``: x every metre,
    ``path`` (P, 2), ``road_z`` (P,), its unit ``tangent`` and left ``normal`` (P, 2))."""

    p: SimpleNamespace
    rng: np.random.Generator
    b: SceneBuilder
    terrain: Terrain
    half: float
    sw_in: float
    sw_out: float
    front: float
    px: np.ndarray
    path: np.ndarray
    road_z: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray

    def trim(self, m, x_m):
        """Cut branches and leaves out of the street's clearance box (the road, up to ``clearance_height_m``)."""
        near = np.flatnonzero(np.abs(self.px - x_m) < 20.0)
        if len(near) < 2:
            return m
        sl = slice(near[0], near[-1] + 1)
        return g.drop_faces_in_corridor(m, self.path[sl], self.road_z[sl], self.half, self.p.clearance_height_m)


def _street(seed: int, params: dict) -> _Street:
    """The Generator of ``seed``, the cross-section, the terrain (the first draws) and the street's centre line."""
    p = SimpleNamespace(**params)
    rng = np.random.default_rng(seed)
    half = p.road_width_m / 2
    sw_in, sw_out = half + p.verge_m, half + p.verge_m + p.sidewalk_width_m
    front = sw_out + 0.3  # lot lines start just behind the sidewalk
    terrain = Terrain(rng, p.length_m, p.terrain_relief_m, p.road_curve_m, front, ramp_m=8.0, ditch_m=0.0, bump_m=0.05)
    px = np.arange(0.0, p.length_m + 1e-9, 1.0)
    path = np.c_[px, terrain.road_y(px)]
    tangent, normal = g.polyline_frame(path)
    return _Street(
        p,
        rng,
        SceneBuilder("residential"),
        terrain,
        half,
        sw_in,
        sw_out,
        front,
        px,
        path,
        terrain.road_z(px),
        tangent,
        normal,
    )


def _lawn(st: _Street) -> None:
    """Lawn everywhere: the terrain as a height field, its vertices jittered by ``lawn_noise_m``."""
    p = st.p
    width = 2 * (st.front + p.lot_depth_m)
    xs = np.arange(0.0, p.length_m + 1e-9, p.ground_resolution_m)
    ys = np.arange(-width / 2 - 10.0, width / 2 + 10.0 + 1e-9, p.ground_resolution_m)
    gx, gy = np.meshgrid(xs, ys)
    st.b.add(g.displace(g.height_field(xs, ys, st.terrain.height(gx, gy)), st.rng, p.lawn_noise_m), "lawn", 0)


def _road(st: _Street) -> None:
    """The street 3 cm above the terrain's corridor, a sidewalk on each side and curb stones along both edges."""
    p, b, path, road_z, normal, half = st.p, st.b, st.path, st.road_z, st.normal, st.half
    b.add(g.ribbon(path, road_z + 0.03, half, half, across=5), "road", 0)
    for s in (-1, 1):
        off = s * (st.sw_in + st.sw_out) / 2
        b.add(
            g.ribbon(path + off * normal, road_z + 0.08, p.sidewalk_width_m / 2, p.sidewalk_width_m / 2), "sidewalk", 0
        )
        # curb stones along the road edge: one box per path segment
        p0, p1 = path[:-1] + s * half * normal[:-1], path[1:] + s * half * normal[1:]
        mid = (p0 + p1) / 2
        seg = np.linalg.norm(p1 - p0, axis=1)
        yaw = exact.arctan2(p1[:, 1] - p0[:, 1], p1[:, 0] - p0[:, 0])
        zc = (road_z[:-1] + road_z[1:]) / 2
        b.add(
            g.boxes(np.c_[mid, zc + 0.06], np.c_[seg + 0.02, np.full(len(seg), 0.15), np.full(len(seg), 0.16)], yaw),
            "sidewalk",
            0,
        )


@dataclass
class _Lot:
    """One lot: its frontage pose (``x``, ``y``: the middle of its street line, m; ``yaw``: lot +y into the lot,
    rad) and width ``lw`` (m). :meth:`put` adds a mesh given in lot coordinates."""

    st: _Street
    x: float
    y: float
    yaw: float
    lw: float

    def put(self, m, label, iid=None, lx=0.0, ly=0.0, lyaw=0.0, dz=0.0):
        """Add ``m`` given in lot coordinates (x along the street, y into the lot)."""
        st = self.st
        c, sn = exact.cos(self.yaw), exact.sin(self.yaw)
        wx, wy = self.x + c * lx - sn * ly, self.y + sn * lx + c * ly
        zz = float(st.terrain.height(np.array(wx), np.array(wy))) + dz
        placed = place(m, wx, wy, zz, self.yaw + lyaw)
        if (
            label in ("trunk", "foliage") and abs(float(st.terrain.lateral(wx, wy))) < st.half + 8.0
        ):  # it can reach the street
            placed = st.trim(placed, wx)
        return st.b.add(placed, label, iid)


def _lots(st: _Street, counts: dict) -> None:
    """The lots along both sides, ``lot_width_m`` wide, each with its house, garden, boundaries and trees."""
    p, rng = st.p, st.rng
    for s in (-1, 1):
        xl = rng.uniform(0.0, 6.0)
        while xl < p.length_m - 10.0:
            lw = rng.uniform(*p.lot_width_m)
            xm = min(xl + lw / 2, p.length_m - 1.0)
            x, y, yaw = _lot_pose(st.path, st.tangent, st.normal, int(round(xm)), s, st.front)
            lot = _Lot(st, x, y, yaw, lw)
            counts["n_lots"] += 1
            setback, walls, hx, dx = _house(lot, counts)
            _garden(lot, setback, walls, hx)
            _boundaries(lot, setback, dx, counts)
            _yard_trees(lot, setback, walls, counts)
            xl += lw


def _house(lot: _Lot, counts: dict):
    """The house, facing the street, and its driveway (to the garage side, maybe with a car on it).
    Returns (setback m, the walls mesh, the house's and the driveway's lot x m)."""
    st, lw = lot.st, lot.lw
    p, rng = st.p, st.rng
    setback = rng.uniform(*p.house_setback_m)
    walls, roof = house(rng, width_m=min(rng.uniform(9.0, 15.0), lw - 9.0))
    hw = walls.bounds[1, 0] - walls.bounds[0, 0]
    hx = (
        rng.uniform(-lw / 2 + 1.5 - walls.bounds[0, 0], lw / 2 - 1.5 - walls.bounds[1, 0])
        if lw - hw > 3.0
        else -(walls.bounds[0, 0] + walls.bounds[1, 0]) / 2
    )
    iid = st.b.new_instance()
    lot.put(walls, "building", iid, hx, setback)
    lot.put(roof, "roof", iid, hx, setback)
    counts["n_houses"] += 1
    # driveway to the garage side (+x of the house), with a car on it
    has_garage = walls.bounds[1, 0] > -walls.bounds[0, 0] + 3.0
    dx = hx + walls.bounds[1, 0] - (3.2 if has_garage else -1.8)  # to the garage, else beside the house
    dx = float(np.clip(dx, -lw / 2 + 2.0, lw / 2 - 2.0))
    drive_len = setback + (st.front - st.half)
    lot.put(_lohi([-1.6, 0.0, -0.3], [1.6, drive_len, 0.1]), "road", 0, dx, -(st.front - st.half))
    if rng.random() < p.driveway_car_prob:
        lot.put(
            make_car(rng),
            "car",
            None,
            dx,
            setback * rng.uniform(0.3, 0.55),
            np.pi / 2 * (1 if rng.random() < 0.5 else -1),
            0.1,
        )
        counts["n_parked_cars"] += 1
    return setback, walls, hx, dx


def _garden(lot: _Lot, setback: float, walls, hx: float) -> None:
    """A garden bed and foundation bushes along the front of the house (``walls`` at lot x ``hx``)."""
    rng = lot.st.rng
    hw = walls.bounds[1, 0] - walls.bounds[0, 0]
    x0h, x1h = hx + walls.bounds[0, 0], hx + min(walls.bounds[1, 0], hw / 2)
    lot.put(_lohi([x0h, setback - 1.6, -0.2], [x1h, setback - 0.1, 0.06]), "ground", 0)
    nb = int(rng.integers(2, 6))
    for bx in rng.uniform(x0h + 0.5, x1h - 0.5, nb):
        m, _ = bush(rng, (0.0, 0.0, 0.0), radius_m=rng.uniform(0.4, 0.9))
        lot.put(m, "bush", None, bx, setback - 0.9, 0.0, 0.02)


def _boundaries(lot: _Lot, setback: float, dx: float, counts: dict) -> None:
    """A front hedge (with a gap for the driveway at lot x ``dx``) or a picket fence, and board fences around the
    back yard."""
    p, rng, lw = lot.st.p, lot.st.rng, lot.lw
    r = rng.random()
    if r < p.hedge_prob:
        hh = rng.uniform(0.8, 1.9)
        for a0, a1 in ((-lw / 2 + 0.3, dx - 2.0), (dx + 2.0, lw / 2 - 0.3)):
            if a1 - a0 > 1.5:
                lot.put(hedge(rng, a1 - a0, height_m=hh, thickness_m=rng.uniform(0.6, 1.0)), "hedge", None, a0, 0.6)
                counts["n_hedges"] += 1
    elif r < p.hedge_prob + 0.25:
        for a0, a1 in ((-lw / 2 + 0.3, dx - 2.0), (dx + 2.0, lw / 2 - 0.3)):
            if a1 - a0 > 1.0:
                lot.put(picket_fence(rng, a1 - a0, height_m=rng.uniform(0.8, 1.2)), "fence", None, a0, 0.4)
                counts["n_fences"] += 1
    if rng.random() < p.fence_prob:
        fh = rng.uniform(1.4, 2.0)
        yb = setback + 6.0
        lot.put(board_fence(rng, p.lot_depth_m - yb, height_m=fh), "fence", None, lw / 2 - 0.1, yb, np.pi / 2)
        lot.put(board_fence(rng, lw, height_m=fh), "fence", None, -lw / 2, p.lot_depth_m - 0.2)
        counts["n_fences"] += 2


def _yard_trees(lot: _Lot, setback: float, walls, counts: dict) -> None:
    """An ornamental tree in the front yard (low crown, within the sensor's view from the street), then
    ``trees_per_lot`` yard trees: the back yard mostly, sometimes one in front."""
    st, lw = lot.st, lot.lw
    p, rng, b = st.p, st.rng, st.b
    if rng.random() < p.ornamental_tree_prob:
        h = rng.uniform(3.0, 6.5)
        trunk, foliage = deciduous_tree(
            rng,
            (0, 0, 0),
            height_m=h,
            crown_radius_m=h * rng.uniform(0.3, 0.42),
            crown_base_frac=rng.uniform(0.2, 0.35),
            trunk_radius_m=0.05 + 0.012 * h,
            n_branches=int(rng.integers(5, 8)),
            n_leaves=int(rng.uniform(400, 700)),
            leaf_size_m=0.22,
            cluster_spread_m=0.35,
        )
        iid = b.new_instance()
        tx, ty = rng.uniform(-lw / 2 + 2, lw / 2 - 2), rng.uniform(2.5, max(2.6, setback - 3.0))
        lot.put(trunk, "trunk", iid, tx, ty)
        lot.put(foliage, "foliage", iid, tx, ty)
        counts["n_trees"] += 1
    nt = int(rng.integers(p.trees_per_lot[0], p.trees_per_lot[1] + 1))
    for k in range(nt):
        front_yard = k == 0 and rng.random() < 0.4
        tx = rng.uniform(-lw / 2 + 2, lw / 2 - 2)
        y0, y1 = (2.0, setback - 3.0) if front_yard else (setback + walls.bounds[1, 1] + 2.5, p.lot_depth_m - 2.0)
        if y1 <= y0:  # no room in that yard
            continue
        ty = rng.uniform(y0, y1)
        h = rng.uniform(8.0, 20.0)
        if rng.random() < p.conifer_fraction:
            trunk, foliage = conifer_tree(
                rng,
                (0, 0, 0),
                height_m=h,
                crown_radius_m=h * rng.uniform(0.16, 0.24),
                crown_base_frac=rng.uniform(0.03, 0.15),
                trunk_radius_m=h * 0.016,
                n_leaves=int(rng.uniform(800, 1100)),
                leaf_size_m=0.26,
            )
        else:
            trunk, foliage = deciduous_tree(
                rng,
                (0, 0, 0),
                height_m=h,
                crown_radius_m=h * rng.uniform(0.25, 0.35),
                crown_base_frac=rng.uniform(0.2, 0.4),
                trunk_radius_m=h * 0.018,
                n_branches=int(rng.integers(7, 12)),
                n_leaves=int(rng.uniform(900, 1300)),
                leaf_size_m=0.3,
            )
        iid = b.new_instance()
        lot.put(trunk, "trunk", iid, tx, ty)
        lot.put(foliage, "foliage", iid, tx, ty)
        counts["n_trees"] += 1


def _verges(st: _Street, counts: dict) -> None:
    """Per side: street trees on the verge every ``street_tree_spacing_m``, then cars parked at the kerb."""
    p, rng, b, path, normal, road_z = st.p, st.rng, st.b, st.path, st.normal, st.road_z
    for s in (-1, 1):
        for xq in np.arange(rng.uniform(2, p.street_tree_spacing_m), p.length_m - 1, p.street_tree_spacing_m):
            i = int(round(xq))
            q = path[i] + s * (st.half + p.verge_m / 2) * normal[i]
            h = rng.uniform(9.0, 16.0)
            trunk, foliage = deciduous_tree(
                rng,
                (q[0], q[1], road_z[i]),
                height_m=h,
                crown_radius_m=h * rng.uniform(0.25, 0.33),
                crown_base_frac=rng.uniform(0.2, 0.35),
                trunk_radius_m=h * 0.017,
                n_branches=int(rng.integers(7, 11)),
                n_leaves=int(rng.uniform(900, 1200)),
                leaf_size_m=0.3,
            )
            iid = b.new_instance()
            b.add(st.trim(trunk, q[0]), "trunk", iid)
            b.add(st.trim(foliage, q[0]), "foliage", iid)
            counts["n_trees"] += 1
        for xq in np.arange(4.0, p.length_m - 4.0, 7.0):
            if rng.random() >= p.street_parking_prob:
                continue
            i = int(round(xq))
            q = path[i] + s * (st.half - 1.1) * normal[i]
            yaw = exact.arctan2(st.tangent[i, 1], st.tangent[i, 0]) + (0.0 if s < 0 else np.pi)
            b.add(place(make_car(rng), q[0], q[1], road_z[i] + 0.03, yaw), "car")
            counts["n_parked_cars"] += 1


def _actors(st: _Street) -> float:
    """Cars in the opposite lane (+y of the centre line, towards -x) and walkers on the sidewalks; the street runs on
    straight beyond the scene for them. Returns the lanes' offset from the centre line, m."""
    p, rng, b, path, tangent, px, road_z = st.p, st.rng, st.b, st.path, st.tangent, st.px, st.road_z
    ext = 12.0 * p.actor_duration_s + 60.0  # the street runs on straight beyond the scene for the actors
    ext_path = np.r_[[path[0] - ext * tangent[0]], path, [path[-1] + ext * tangent[-1]]]
    total = g.polyline_arclength(ext_path)[-1]
    lane = 1.6
    for k in range(p.n_moving_cars):
        v = rng.uniform(7.0, 12.0)
        start = rng.uniform(ext - 30.0, min(ext + p.length_m, total - v * p.actor_duration_s - 1.0))
        traj = drive_along(
            ext_path[::-1],
            v,
            p.actor_duration_s,
            mount_height_m=0.03,
            start_s=start,
            lateral_offset_m=-lane,
            rate_hz=5.0,
            smoothing_m=2.0,
            ground_height_fn=lambda xy: np.interp(xy[:, 0], px, road_z),
            follow_slope=False,
        )
        b.add_actor(make_car(rng), traj, "car", name=f"car{k}")
    for k in range(p.n_pedestrians):
        s = -1 if rng.random() < 0.5 else 1
        v = rng.uniform(0.9, 1.5)
        forward = rng.random() < 0.5
        line = ext_path if forward else ext_path[::-1]
        off = (st.sw_in + st.sw_out) / 2 * s * (1 if forward else -1)  # reversing the line swaps left and right
        start = rng.uniform(ext, ext + p.length_m - v * p.actor_duration_s * 0.5)
        traj = drive_along(
            line,
            v,
            p.actor_duration_s,
            mount_height_m=0.08,
            start_s=start,
            lateral_offset_m=off,
            rate_hz=2.0,
            smoothing_m=2.0,
            ground_height_fn=lambda xy: np.interp(xy[:, 0], px, road_z),
            follow_slope=False,
        )
        b.add_actor(make_person(rng), traj, "pedestrian", name=f"pedestrian{k}")
    return lane
