"""City scenes: a main street with cross streets, buildings with facade relief, sidewalks, street furniture and traffic.

:func:`make_city` lays out a straight main street along x (the ego road: ``Scene.path``), cross
streets every block, blocks of buildings on both sides whose street facades have recessed
windows (piers and spandrel bands), balconies, shop awnings and cornices; raised sidewalks with
curbs; street lights, signs and traffic lights; street trees; parked cars; and moving cars and
pedestrians as :class:`~voxbench.scenes.base.Actor` s following their lanes and sidewalks.

Traffic keeps to the right: lanes with y < 0 run towards +x, lanes with y > 0 towards -x. The ego
vehicle (``info["ego_lateral_offset_m"]``) drives in the inner +x lane (next to the centre line);
no actor uses that lane.
World frame: x along the main street (0 .. ``length_m``), y across (centred on the street), z up.

One concern, the city family: its parts (buildings, street furniture) and the named stages
``make_city`` runs (street, roads, blocks, buildings, lights, signs, trees, parked cars, moving cars,
pedestrians).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import trimesh

from . import geometry as g
from .geometry import place
from .base import Scene, SceneBuilder, SceneParam
from .landscape import deciduous_tree
from .objects import make_car, make_person
from .trajectories import drive_along

from voxbench import exact

__all__ = ["make_city", "building", "place", "street_light", "sign_post", "traffic_light"]


def _boxes_lohi(lo: np.ndarray, hi: np.ndarray) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float).reshape(-1, 3), np.asarray(hi, float).reshape(-1, 3)
    return g.boxes((lo + hi) / 2, hi - lo)


def building(
    rng: np.random.Generator,
    width_m: float,
    depth_m: float,
    height_m: float,
    *,
    style: str | None = None,
    ground_floor_m: float | None = None,
    floor_m: float | None = None,
    relief: bool = True,
) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """One building in its local frame: returns (walls and facade, roof) meshes.

    Local frame: footprint x in [-width/2, width/2], y in [0, depth], the street facade in the
    plane y = 0 facing -y, ground at z = 0. style: ``"grid"`` (piers and spandrel bands: punched,
    recessed windows), ``"ribbon"`` (bands only: horizontal window strips), ``"balcony"`` (grid plus
    balconies with parapets), ``"glass"`` (a curtain wall with thin mullions) or None (drawn).
    relief=False gives a plain box (for buildings seen only from behind).
    """
    style = style or ("grid", "grid", "ribbon", "balcony", "balcony", "glass")[int(rng.integers(6))]
    w, d, H = float(width_m), float(depth_m), float(height_m)
    gf = rng.uniform(3.8, 5.0) if ground_floor_m is None else ground_floor_m
    fh = rng.uniform(3.0, 3.6) if floor_m is None else floor_m
    recess = rng.uniform(0.25, 0.5) if style != "glass" else 0.0
    walls, roof = [], []
    core = _boxes_lohi([[-w / 2, recess, 0.0]], [[w / 2, d, H]])
    top, sides = g.split_by_normal(core, 0.5)
    walls.append(sides)
    roof.append(top)
    if relief:
        n_floors = max(0, int((H - gf - 0.5) // fh))
        zf = gf + fh * np.arange(n_floors)  # floor levels above the ground floor
        if style in ("grid", "balcony", "ribbon"):
            bh = rng.uniform(0.6, 1.1)
            # spandrel bands under each upper floor's windows and at the ground floor head
            zb = np.r_[gf - 0.6, zf + fh - bh] if n_floors else np.array([gf - 0.6])
            zb = zb[zb + bh < H - 0.2]
            nb = len(zb)
            walls.append(
                _boxes_lohi(
                    np.c_[np.full(nb, -w / 2), np.zeros(nb), zb],
                    np.c_[np.full(nb, w / 2), np.full(nb, recess), zb + bh],
                )
            )
            bay = rng.uniform(2.4, 4.0)
            n_bays = max(1, int(round(w / bay)))
            pw = rng.uniform(0.35, 0.8) if style != "ribbon" else 0.6
            xp = np.linspace(-w / 2 + pw / 2, w / 2 - pw / 2, n_bays + 1)
            if style == "ribbon":
                xp = xp[[0, -1]]
            z0 = 0.0 if style == "ribbon" else gf - 0.6  # shop fronts: wide ground-floor openings
            walls.append(
                _boxes_lohi(
                    np.c_[xp - pw / 2, np.zeros(len(xp)), np.full(len(xp), z0)],
                    np.c_[xp + pw / 2, np.full(len(xp), recess), np.full(len(xp), H)],
                )
            )
            if style != "ribbon":  # ground-floor columns between shop windows, fewer of them
                xg = xp[:: max(1, int(rng.integers(2, 4)))]
                walls.append(
                    _boxes_lohi(
                        np.c_[xg - 0.3, np.zeros(len(xg)), np.zeros(len(xg))],
                        np.c_[xg + 0.3, np.full(len(xg), recess), np.full(len(xg), gf - 0.6)],
                    )
                )
            if style == "balcony" and n_floors:
                fl, bays = np.meshgrid(np.arange(n_floors), np.arange(n_bays))
                keep = rng.random(fl.shape) < rng.uniform(0.35, 0.8)
                fl, bays = fl[keep], bays[keep]
                if len(fl):
                    x0 = xp[bays] + pw / 2 + 0.1
                    x1 = xp[bays + 1] - pw / 2 - 0.1
                    zb0 = zf[fl]
                    bd = rng.uniform(1.0, 1.6)
                    k = len(fl)
                    slab = _boxes_lohi(np.c_[x0, np.full(k, -bd), zb0], np.c_[x1, np.full(k, recess), zb0 + 0.2])
                    front = _boxes_lohi(
                        np.c_[x0, np.full(k, -bd), zb0 + 0.2], np.c_[x1, np.full(k, -bd + 0.06), zb0 + 1.1]
                    )
                    left = _boxes_lohi(np.c_[x0, np.full(k, -bd), zb0 + 0.2], np.c_[x0 + 0.06, np.zeros(k), zb0 + 1.1])
                    right = _boxes_lohi(np.c_[x1 - 0.06, np.full(k, -bd), zb0 + 0.2], np.c_[x1, np.zeros(k), zb0 + 1.1])
                    walls += [slab, front, left, right]
        else:  # glass curtain wall: thin mullions and transoms proud of the wall
            mx = np.arange(-w / 2, w / 2 + 1e-6, rng.uniform(1.2, 1.8))
            walls.append(
                _boxes_lohi(
                    np.c_[mx - 0.05, np.full(len(mx), -0.12), np.zeros(len(mx))],
                    np.c_[mx + 0.05, np.zeros(len(mx)), np.full(len(mx), H)],
                )
            )
            zt = np.r_[gf, zf + fh][:-1] if n_floors else np.array([gf])
            zt = zt[zt < H - 0.3]
            walls.append(
                _boxes_lohi(
                    np.c_[np.full(len(zt), -w / 2), np.full(len(zt), -0.12), zt - 0.1],
                    np.c_[np.full(len(zt), w / 2), np.zeros(len(zt)), zt + 0.1],
                )
            )
        if rng.random() < 0.35 and style != "glass":  # shop awning over the ground floor
            aw = rng.uniform(1.2, 2.0)
            walls.append(
                g.oriented_boxes(
                    np.array([[0.0, -aw / 2, gf - 0.9]]),
                    np.array([[w * rng.uniform(0.5, 0.95), aw, 0.08]]),
                    g.rotation_axis_angle((1, 0, 0), -0.3)[None],
                )
            )
        # cornice and parapet around the roof
        cz = rng.uniform(0.0, 0.4)
        walls.append(_boxes_lohi([[-w / 2 - cz, -cz, H - 0.4]], [[w / 2 + cz, recess + 0.3, H + 0.6]]))
        walls.append(
            _boxes_lohi(
                [[-w / 2, d - 0.3, H], [-w / 2, recess, H], [w / 2 - 0.3, recess, H]],
                [[w / 2, d, H + 0.6], [-w / 2 + 0.3, d, H + 0.6], [w / 2, d, H + 0.6]],
            )
        )
    # rooftop units
    n_units = int(rng.integers(0, 4))
    if n_units:
        c = np.c_[
            rng.uniform(-w / 2 + 2, w / 2 - 2, n_units), rng.uniform(recess + 2, d - 2, n_units), np.zeros(n_units)
        ]
        e = np.c_[rng.uniform(1.0, 3.5, n_units), rng.uniform(1.0, 3.5, n_units), rng.uniform(1.0, 2.5, n_units)]
        c[:, 2] = H + e[:, 2] / 2
        roof.append(g.boxes(c, e))
    return g.concatenate(walls), g.concatenate(roof)


def street_light(rng: np.random.Generator, height_m: float = 8.0, arm_m: float = 2.0) -> trimesh.Trimesh:
    """A street light in its local frame (base at the origin, arm towards +x): tapered pole, arm, lamp head."""
    h = height_m * rng.uniform(0.9, 1.1)
    parts = [
        g.frustums([[0, 0, 0]], [[0, 0, h]], [0.13], [0.07], sections=8),
        g.frustums([[0, 0, h - 0.3]], [[arm_m, 0, h]], [0.05], [0.04], sections=6),
        g.boxes([[arm_m + 0.25, 0, h - 0.05]], [[0.7, 0.3, 0.18]]),
    ]
    return g.concatenate(parts)


def sign_post(rng: np.random.Generator) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A traffic sign in its local frame (plate facing +x): returns (pole, sign plate)."""
    h = rng.uniform(2.4, 3.2)
    pole = g.frustums([[0, 0, 0]], [[0, 0, h]], [0.04], [0.04], sections=6)
    kind = int(rng.integers(3))
    if kind == 0:  # round
        plate = g.frustums([[0.05, 0, h - 0.35]], [[0.08, 0, h - 0.35]], [0.33], [0.33], sections=16)
    elif kind == 1:  # square / rectangular
        plate = g.boxes([[0.065, 0, h - 0.35]], [[0.03, rng.uniform(0.5, 0.9), rng.uniform(0.5, 0.8)]])
    else:  # triangle-ish: a thin box rotated 45 degrees about x
        plate = g.oriented_boxes(
            [[0.065, 0, h - 0.4]], [[0.03, 0.55, 0.55]], g.rotation_axis_angle((1, 0, 0), np.pi / 4)[None]
        )
    return pole, plate


def traffic_light(rng: np.random.Generator, reach_m: float = 0.0) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A traffic light in its local frame (heads facing +x, optional mast arm along +y): returns (pole, signal heads)."""
    h = rng.uniform(3.8, 4.6)
    pole = [g.frustums([[0, 0, 0]], [[0, 0, h]], [0.1], [0.08], sections=8)]
    heads = [g.boxes([[0.2, 0, h - 0.9]], [[0.3, 0.35, 1.0]])]
    if reach_m > 0:
        pole.append(g.frustums([[0, 0, h - 0.2]], [[0, reach_m, h]], [0.07], [0.05], sections=6))
        heads.append(g.boxes([[0.2, reach_m * 0.8, h - 0.6]], [[0.3, 0.35, 1.0]]))
    return g.concatenate(pole), g.concatenate(heads)


def _tiles(x0, x1, y0, y1, z, step) -> trimesh.Trimesh:
    """A flat rectangle [x0, x1] x [y0, y1] at height z split into cells of about ``step`` metres."""
    nx = max(2, int(np.ceil((x1 - x0) / step)) + 1)
    ny = max(2, int(np.ceil((y1 - y0) / step)) + 1)
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    return g.height_field(xs, ys, np.full((ny, nx), float(z)))


# What a recipe's ``[scene] params`` may set, with units and ranges (type: the default's; see SceneParam).
PARAMS: dict[str, SceneParam] = {
    "length_m": SceneParam("m", 20.0, 5000.0),
    "block_length_m": SceneParam("m", 10.0, 500.0),
    "block_depth_m": SceneParam("m", 5.0, 500.0),
    "lanes_per_direction": SceneParam("count", 1, 8),
    "lane_width_m": SceneParam("m", 2.0, 6.0),
    "parking_lane_m": SceneParam("m", 0.0, 6.0),
    "cross_street_width_m": SceneParam("m", 2.0, 60.0),
    "sidewalk_width_m": SceneParam("m", 0.0, 20.0),
    "curb_height_m": SceneParam("m", 0.0, 1.0),
    "building_height_m": SceneParam("m", 2.0, 300.0),
    "building_width_m": SceneParam("m", 2.0, 200.0),
    "building_depth_m": SceneParam("m", 2.0, 200.0),
    "light_spacing_m": SceneParam("m", 1.0, 500.0),
    "tree_spacing_m": SceneParam("m", 1.0, 500.0),
    "parking_occupancy": SceneParam("1", 0.0, 1.0),
    "n_moving_cars": SceneParam("count", 0, 1000),
    "car_speed_mps": SceneParam("m/s", 0.0, 60.0),
    "n_pedestrians": SceneParam("count", 0, 10000),
    "n_standing_pedestrians": SceneParam("count", 0, 10000),
    "walk_speed_mps": SceneParam("m/s", 0.0, 10.0),
    "actor_duration_s": SceneParam("s", 1.0, 3600.0),
    "surface_noise_m": SceneParam("m", 0.0, 1.0),
    "clearance_height_m": SceneParam("m", 1.0, 50.0),
}


def make_city(
    seed: int,
    *,
    length_m: float = 240.0,
    block_length_m=(55.0, 85.0),
    block_depth_m: float = 45.0,
    lanes_per_direction: int = 2,
    lane_width_m: float = 3.25,
    parking_lane_m: float = 2.3,
    cross_street_width_m: float = 11.0,
    sidewalk_width_m: float = 4.0,
    curb_height_m: float = 0.15,
    building_height_m=(8.0, 36.0),
    building_width_m=(8.0, 24.0),
    building_depth_m=(12.0, 22.0),
    light_spacing_m: float = 28.0,
    tree_spacing_m: float = 14.0,
    parking_occupancy: float = 0.6,
    n_moving_cars: int = 10,
    car_speed_mps=(4.0, 12.0),
    n_pedestrians: int = 24,
    n_standing_pedestrians: int = 6,
    walk_speed_mps=(0.9, 1.6),
    actor_duration_s: float = 60.0,
    surface_noise_m: float = 0.0,
    clearance_height_m: float = 4.5,
) -> Scene:
    """A city street scene.

    seed: everything is drawn from ``numpy.random.default_rng(seed)``.
    length_m: main street length along x; block_length_m: (min, max) block length between cross
    streets; block_depth_m: depth of the blocks beside the street (sets the scene's width);
    lanes_per_direction, lane_width_m, parking_lane_m: main street cross-section (parking on both
    sides); cross_street_width_m; sidewalk_width_m, curb_height_m; building_height_m,
    building_width_m, building_depth_m: (min, max) per building; light_spacing_m, tree_spacing_m:
    along each sidewalk; parking_occupancy: share of parking slots taken; n_moving_cars and
    car_speed_mps: actors in the lanes other than the ego lane; n_pedestrians and walk_speed_mps:
    walking actors on the sidewalks; n_standing_pedestrians: static people; actor_duration_s:
    how long actors move (they hold their last pose after); surface_noise_m: vertex jitter of the
    ground surfaces; clearance_height_m: street trees are trimmed out of the box over the travel lanes
    up to this height. Classes: road, sidewalk, building, roof, pole, sign, car, pedestrian, trunk,
    foliage, ground. ``Scene.path``: main street centre line (P, 2) every metre.
    """
    params = {k: v for k, v in locals().items() if k != "seed"}
    st = _street(seed, params)
    _roads(st)
    lots = _blocks(st)
    counts = {"n_buildings": _buildings(st, lots)}
    _street_lights(st)
    counts["n_signs"] = _signs(st)
    counts["n_trees"] = _street_trees(st)
    counts["n_parked_cars"] = _parked_cars(st)
    _moving_cars(st)
    _pedestrians(st)
    px = np.arange(0.0, length_m + 1e-9, 1.0)
    path = np.c_[px, np.zeros_like(px)]
    info = {
        "generator": "city",
        "seed": int(seed),
        "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()},
        "path_z": np.zeros(len(px)).tolist(),
        "ego_lateral_offset_m": -0.5 * lane_width_m,
        "speed_mps": [3.0, 7.0],
        "start_s": 0.2 * length_m,
        "cross_streets_x_m": st.xc.tolist(),
        "n_buildings": counts["n_buildings"],
        "n_trees": counts["n_trees"],
        "n_signs": counts["n_signs"],
        "n_parked_cars": counts["n_parked_cars"],
        "n_moving_cars": n_moving_cars,
        "n_pedestrians": n_pedestrians,
    }
    return st.b.build(path=path, info=info)


# --------------------------------------------------------------------------- the stages of make_city
# Each stage draws from the street's one Generator in the order make_city calls them (the order fixes
# the scene of a seed).


@dataclass
class _Street:
    """What the stages of :func:`make_city` share: its keywords ``p``, the Generator, the builder, the main
    street's cross-section (``curb``: the curb line |y|, ``back``: the scene's half width, ``z_sw``: the sidewalk
    height, ``hc``: half a cross street's width, m) and ``xc``: the cross streets' centres along x (m)."""

    p: SimpleNamespace
    rng: np.random.Generator
    b: SceneBuilder
    curb: float
    back: float
    hc: float
    z_sw: float
    xc: np.ndarray

    def near_cross(self, xq, margin):
        """(K,) bool: whether positions ``xq`` (K,) along x are within ``hc + margin`` of a cross street."""
        xc = self.xc
        return (
            np.any(np.abs(np.asarray(xq)[:, None] - xc[None, :]) < self.hc + margin, axis=1)
            if len(xc)
            else np.zeros(len(xq), bool)
        )


def _street(seed: int, params: dict) -> _Street:
    """The Generator of ``seed``, the cross-section, and the cross streets: centres from a random offset, one block
    apart (the first draws)."""
    p = SimpleNamespace(**params)
    rng = np.random.default_rng(seed)
    curb = p.lanes_per_direction * p.lane_width_m + p.parking_lane_m  # curb line |y|: the road's half width
    back = curb + p.sidewalk_width_m + p.block_depth_m  # scene half width
    xc, x = [], rng.uniform(15.0, 40.0)
    while x < p.length_m - 15.0:
        xc.append(x)
        x += rng.uniform(*p.block_length_m) + p.cross_street_width_m
    return _Street(p, rng, SceneBuilder("city"), curb, back, p.cross_street_width_m / 2, p.curb_height_m, np.array(xc))


def _roads(st: _Street) -> None:
    """Road surfaces: the main street and the cross streets (tiled so that no triangle is huge)."""
    p, curb, back, hc = st.p, st.curb, st.back, st.hc
    roads = [_tiles(0.0, p.length_m, -curb, curb, 0.0, 6.0)]
    for c in st.xc:
        for s in (-1, 1):
            y0, y1 = sorted((s * curb, s * back))
            roads.append(_tiles(c - hc, c + hc, y0, y1, 0.0, 6.0))
    st.b.add(g.displace(g.concatenate(roads), st.rng, p.surface_noise_m), "road", 0)


def _blocks(st: _Street) -> list[tuple[float, float, int]]:
    """Blocks between the cross streets (and the scene ends): sidewalks along the main and the cross streets, the
    courts behind them. Returns the frontage runs ``(x0, x1, side)`` the buildings stand on."""
    p, curb, back, hc, z_sw = st.p, st.curb, st.back, st.hc, st.z_sw
    edges = np.r_[0.0, np.ravel(np.c_[st.xc - hc, st.xc + hc]), p.length_m]
    spans = edges.reshape(-1, 2)
    sidewalks, courts = [], []
    lots = []  # (x0, x1, side) frontage runs for buildings
    for xa, xb in spans:
        if xb - xa < 2.0:
            continue
        for s in (-1, 1):
            ya, yb = s * curb, s * back
            lo, hi = min(ya, yb), max(ya, yb)
            # sidewalk along the main street and along the cross streets (not at the scene ends)
            y_in = ya + s * p.sidewalk_width_m
            sidewalks.append(([xa, min(ya, y_in), 0.0], [xb, max(ya, y_in), z_sw]))
            xa_in = xa + (p.sidewalk_width_m if xa > 0.0 else 0.0)
            xb_in = xb - (p.sidewalk_width_m if xb < p.length_m else 0.0)
            if xa > 0.0:
                sidewalks.append(([xa, lo, 0.0], [xa + p.sidewalk_width_m, hi, z_sw]))
            if xb < p.length_m:
                sidewalks.append(([xb - p.sidewalk_width_m, lo, 0.0], [xb, hi, z_sw]))
            courts.append(_tiles(xa_in, xb_in, min(y_in, yb), max(y_in, yb), z_sw, 8.0))
            lots.append((xa_in, xb_in, s))
    sw = np.array(sidewalks, dtype=np.float64)
    st.b.add(_boxes_lohi(sw[:, 0], sw[:, 1]), "sidewalk", 0)
    st.b.add(g.displace(g.concatenate(courts), st.rng, p.surface_noise_m), "ground", 0)
    return lots


def _buildings(st: _Street, lots) -> int:
    """Buildings: a front row along the main street (facade relief), a plain back row behind; returns their number."""
    p, rng, b, z_sw = st.p, st.rng, st.b, st.z_sw
    n_buildings = 0
    for xa, xb, s in lots:
        y_face = s * (st.curb + p.sidewalk_width_m)
        x = xa + rng.uniform(0.0, 2.0)
        while x < xb - 6.0:
            w = min(rng.uniform(*p.building_width_m), xb - x)
            if w < 6.0:
                break
            d = rng.uniform(*p.building_depth_m)
            h = float(np.clip(rng.lognormal(exact.log(15.0), 0.45), *p.building_height_m))
            setback = rng.uniform(0.0, 0.8) if rng.random() < 0.7 else rng.uniform(1.0, 4.0)
            walls, roof = building(rng, w, d, h)
            yaw = 0.0 if s > 0 else np.pi  # facade at local y = 0 faces -y locally: towards the street
            iid = b.new_instance()
            b.add(place(walls, x + w / 2, y_face + s * setback, z_sw, yaw), "building", iid)
            b.add(place(roof, x + w / 2, y_face + s * setback, z_sw, yaw), "roof", iid)
            n_buildings += 1
            # back row: deeper in the block, plain walls
            d2 = rng.uniform(10.0, 18.0)
            y_back = y_face + s * (setback + d + rng.uniform(3.0, 8.0))
            if abs(y_back) + d2 < st.back - 1.0:
                walls2, roof2 = building(
                    rng,
                    w * rng.uniform(0.7, 1.0),
                    d2,
                    float(np.clip(h * rng.uniform(0.7, 1.6), *p.building_height_m)),
                    relief=False,
                )
                iid = b.new_instance()
                b.add(place(walls2, x + w / 2, y_back, z_sw, yaw), "building", iid)
                b.add(place(roof2, x + w / 2, y_back, z_sw, yaw), "roof", iid)
                n_buildings += 1
            x += w + (rng.uniform(1.5, 4.0) if rng.random() < 0.25 else 0.0)
    return n_buildings


def _street_lights(st: _Street) -> None:
    """Street lights along both curbs every ``light_spacing_m``, arms over the road, none at a crossing."""
    p, rng = st.p, st.rng
    for s in (-1, 1):
        xl = np.arange(rng.uniform(5, p.light_spacing_m), p.length_m, p.light_spacing_m)
        xl = xl[~st.near_cross(xl, 2.0)]
        for xq in xl:
            st.b.add(place(street_light(rng), xq, s * (st.curb + 0.6), st.z_sw, -s * np.pi / 2), "pole")


def _signs(st: _Street) -> int:
    """Signs and traffic lights at the corners of each intersection; returns their number."""
    rng, b = st.rng, st.b
    n_signs = 0
    for c in st.xc:
        for sx in (-1, 1):
            for s in (-1, 1):
                px, py = c + sx * (st.hc + 1.0), s * (st.curb + 0.8)
                if rng.random() < 0.6:
                    pole, heads = traffic_light(rng, reach_m=rng.uniform(2.0, 5.0) if rng.random() < 0.5 else 0.0)
                else:
                    pole, heads = sign_post(rng)
                yaw = 0.0 if s < 0 else np.pi  # a mast arm (local +y) reaches over the road
                iid = b.new_instance()
                b.add(place(pole, px, py, st.z_sw, yaw), "pole", iid)
                b.add(place(heads, px, py, st.z_sw, yaw), "sign", iid)
                n_signs += 1
    return n_signs


def _street_trees(st: _Street) -> int:
    """Street trees between the lights, trimmed out of the travel lanes' clearance box; returns their number."""
    p, rng, b = st.p, st.rng, st.b
    n_trees = 0
    travel_half = p.lanes_per_direction * p.lane_width_m
    clear_path, clear_z = np.array([[-1.0, 0.0], [p.length_m + 1.0, 0.0]]), np.zeros(2)
    for s in (-1, 1):
        xt = np.arange(rng.uniform(3, p.tree_spacing_m), p.length_m, p.tree_spacing_m) + rng.uniform(-1.0, 1.0)
        xt = xt[~st.near_cross(xt, 3.0)]
        for xq in xt:
            h = rng.uniform(6.0, 11.0)
            trunk, foliage = deciduous_tree(
                rng,
                (xq, s * (st.curb + 1.4), st.z_sw),
                height_m=h,
                crown_radius_m=h * rng.uniform(0.25, 0.33),
                crown_base_frac=rng.uniform(0.35, 0.5),
                trunk_radius_m=0.12 + 0.01 * h,
                n_branches=int(rng.integers(6, 10)),
                n_leaves=int(rng.uniform(600, 900)),
                leaf_size_m=0.28,
            )
            iid = b.new_instance()
            b.add(g.drop_faces_in_corridor(trunk, clear_path, clear_z, travel_half, p.clearance_height_m), "trunk", iid)
            b.add(
                g.drop_faces_in_corridor(foliage, clear_path, clear_z, travel_half, p.clearance_height_m),
                "foliage",
                iid,
            )
            n_trees += 1
    return n_trees


def _parked_cars(st: _Street) -> int:
    """Parked cars in the parking lanes (``parking_occupancy`` of the slots), facing their side's traffic; returns
    their number."""
    p, rng = st.p, st.rng
    n_parked = 0
    for s in (-1, 1):
        slots = np.arange(3.0, p.length_m - 3.0, 6.2)
        slots = slots[~st.near_cross(slots, 4.0)]
        taken = slots[rng.random(len(slots)) < p.parking_occupancy]
        for xq in taken:
            car = make_car(rng)
            yaw = (0.0 if s < 0 else np.pi) + rng.normal(0, 0.02)
            st.b.add(
                place(
                    car,
                    xq + rng.uniform(-0.4, 0.4),
                    s * (st.curb - p.parking_lane_m / 2 - rng.uniform(-0.1, 0.15)),
                    0.0,
                    yaw,
                ),
                "car",
            )
            n_parked += 1
    return n_parked


def _lane_extension_m(p: SimpleNamespace) -> float:
    """How far the actors' lanes and walks run on beyond the scene, m (they stay on them for the actors' duration)."""
    return max(400.0, max(p.car_speed_mps) * p.actor_duration_s + 60.0)


def _moving_cars(st: _Street) -> None:
    """Moving cars: every lane but the ego lane (the inner +x lane), at constant speed."""
    p, rng = st.p, st.rng
    ext = _lane_extension_m(p)
    lanes = [(-(i + 0.5) * p.lane_width_m, +1) for i in range(1, p.lanes_per_direction)] + [
        ((i + 0.5) * p.lane_width_m, -1) for i in range(p.lanes_per_direction)
    ]
    for k in range(p.n_moving_cars):
        y, direction = lanes[k % len(lanes)]
        line = np.array([[-ext, y], [p.length_m + ext, y]])
        if direction < 0:
            line = line[::-1]
        v = rng.uniform(*p.car_speed_mps)
        start = rng.uniform(ext - 60.0, ext + p.length_m)  # somewhere along the street (or just before it)
        traj = drive_along(line, v, p.actor_duration_s, mount_height_m=0.0, start_s=start, rate_hz=2.0, smoothing_m=0.0)
        st.b.add_actor(make_car(rng), traj, "car", name=f"car{k}")


def _pedestrians(st: _Street) -> None:
    """Pedestrians walking along the sidewalks (over the cross streets' crossings too), and standing ones."""
    p, rng, b, curb, z_sw = st.p, st.rng, st.b, st.curb, st.z_sw
    ext = _lane_extension_m(p)

    def walk_height(xy):
        return np.where(st.near_cross(xy[:, 0], 0.0), 0.0, z_sw)

    for k in range(p.n_pedestrians):
        s = -1 if rng.random() < 0.5 else 1
        y = s * (curb + rng.uniform(0.8, p.sidewalk_width_m - 0.6))
        line = np.array([[-ext, y], [p.length_m + ext, y]])
        if rng.random() < 0.5:
            line = line[::-1]
        v = rng.uniform(*p.walk_speed_mps)
        start = rng.uniform(ext, ext + p.length_m - v * p.actor_duration_s * 0.5)
        traj = drive_along(
            line,
            v,
            p.actor_duration_s,
            mount_height_m=0.0,
            start_s=start,
            rate_hz=2.0,
            smoothing_m=0.0,
            ground_height_fn=walk_height,
            follow_slope=False,
        )
        b.add_actor(make_person(rng), traj, "pedestrian", name=f"pedestrian{k}")
    for k in range(p.n_standing_pedestrians):
        s = -1 if rng.random() < 0.5 else 1
        xq = rng.uniform(0, p.length_m)
        if st.near_cross(np.array([xq]), 0.5)[0]:
            xq += p.cross_street_width_m + 2.0
        b.add(
            place(
                make_person(rng, stride_rad=rng.uniform(0, 0.1)),
                xq,
                s * (curb + rng.uniform(0.8, p.sidewalk_width_m - 0.5)),
                z_sw,
                rng.uniform(0, 2 * np.pi),
            ),
            "pedestrian",
        )
