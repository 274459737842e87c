"""Procedural object set shaped like ModelNet40 categories, with real parametric variation per seed.

Each category is a small builder that draws its proportions and its style (leg count and shape,
backrest kind, body type, ...) from a numpy Generator and assembles trimesh primitives in metres.
:func:`make_object` then normalises the result:

* z up, x forward (the front of a chair, sofa, monitor, car or person faces +x);
* the axis-aligned bounding box is centred at the origin (x, y and z);
* scaled so the farthest vertex is at distance 1: the object fits the unit sphere, touching it;
* it rests on the plane ``z = mesh.bounds[0, 2]`` (negative): place it on a floor at height h by
  translating it up by ``h - mesh.bounds[0, 2]``.

``make_object(name, rng, normalize=False)`` returns the same object at its real size in metres,
bounding box centred in x and y, resting on z = 0 (the scene generators use this for cars and
pedestrians). Meshes are unions of closed parts ("watertight-ish"), a few hundred to a few
thousand triangles each.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from . import geometry as g

from voxbench import exact

__all__ = ["OBJECT_CLASSES", "make_object", "UnknownObjectError"]


class UnknownObjectError(KeyError):
    """An object category that the procedural set does not have."""

    def __str__(self) -> str:  # KeyError would print the message with quotes
        return str(self.args[0])


# --------------------------------------------------------------------------- small helpers


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _bar(p0, p1, r, sections: int = 8, r1=None) -> trimesh.Trimesh:
    """One (tapered) cylinder from p0 to p1."""
    return g.frustums(
        np.asarray(p0, float)[None], np.asarray(p1, float)[None], [r], [r if r1 is None else r1], sections
    )


def _bars(p0, p1, r, sections: int = 8, r1=None) -> trimesh.Trimesh:
    p0 = np.asarray(p0, float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(r, float), (len(p0),))
    return g.frustums(p0, np.asarray(p1, float).reshape(-1, 3), r, r if r1 is None else r1, sections)


def _ry(angle: float) -> np.ndarray:
    return g.rotation_axis_angle((0.0, 1.0, 0.0), angle)


def _rx(angle: float) -> np.ndarray:
    return g.rotation_axis_angle((1.0, 0.0, 0.0), angle)


def _obox(center, extents, rotation) -> trimesh.Trimesh:
    return g.oriented_boxes(
        np.asarray(center, float)[None], np.asarray(extents, float)[None], np.asarray(rotation)[None]
    )


def _disc(center_xy, z0, z1, r, sections: int = 24) -> trimesh.Trimesh:
    c = np.asarray(center_xy, float)
    return _bar((c[0], c[1], z0), (c[0], c[1], z1), r, sections)


def _scaled(m: trimesh.Trimesh, sx=1.0, sy=1.0, sz=1.0, offset=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return g.mesh(np.asarray(m.vertices) * (sx, sy, sz) + np.asarray(offset, float), np.asarray(m.faces))


def _shell_profile(r_of_z: np.ndarray, z: np.ndarray, wall: float, bottom: float) -> np.ndarray:
    """A closed (r, z) profile of a hollow vessel: outer wall up, inner wall down, bottom of ``bottom``."""
    inner = np.maximum(r_of_z - wall, 0.005)
    zi = np.clip(z, bottom, None)
    outer_pts = np.stack([r_of_z, z], 1)
    inner_pts = np.stack([inner, zi], 1)[::-1]
    inner_pts = inner_pts[inner_pts[:, 1] >= bottom]
    return np.concatenate([[[0.0, z[0]]], outer_pts, inner_pts, [[0.0, bottom]]])


def _leaves_around(rng, centers: np.ndarray, n_per: int, spread_m: float, size_m) -> trimesh.Trimesh:
    c = np.repeat(np.asarray(centers, float).reshape(-1, 3), n_per, axis=0)
    pts = c + rng.normal(0, spread_m, c.shape)
    sz = np.broadcast_to(np.asarray(size_m, float), (len(pts),)) if np.ndim(size_m) else np.full(len(pts), size_m)
    return g.triangle_soup(rng, pts, sz * rng.uniform(0.7, 1.3, len(pts)), shape="quad")


# --------------------------------------------------------------------------- furniture


def _chair(rng):
    w, d, h, t = _u(rng, 0.40, 0.56), _u(rng, 0.40, 0.55), _u(rng, 0.40, 0.50), _u(rng, 0.025, 0.07)
    parts = [g.box((-d / 2, -w / 2, h - t), (d / 2, w / 2, h))]
    style = _pick(rng, ("four", "four", "four", "pedestal", "sled"))
    inset = _u(rng, 0.02, 0.05)
    sx, sy = d / 2 - inset, w / 2 - inset
    if style == "four":
        r = _u(rng, 0.014, 0.03)
        splay = _u(rng, 0.0, 0.06)
        sections = _pick(rng, (4, 10))
        top = np.array([[sx, sy], [sx, -sy], [-sx, sy], [-sx, -sy]])
        bot = top + np.sign(top) * splay
        parts.append(_bars(np.c_[bot, np.zeros(4)], np.c_[top, np.full(4, h - t)], r, sections, r * _u(rng, 0.7, 1.0)))
        if rng.random() < 0.5:  # rungs
            zr = _u(rng, 0.12, 0.22)
            a = np.array([[sx, sy], [-sx, sy], [sx, -sy], [sx, sy]])
            b = np.array([[sx, -sy], [-sx, -sy], [-sx, -sy], [-sx, sy]])
            parts.append(_bars(np.c_[a, np.full(4, zr)], np.c_[b, np.full(4, zr)], r * 0.6, 6))
    elif style == "pedestal":
        zc = _u(rng, 0.06, 0.1)
        parts.append(_bar((0, 0, zc), (0, 0, h - t), _u(rng, 0.02, 0.035), 10))
        n = _pick(rng, (4, 5, 5))
        ang = np.arange(n) * 2 * np.pi / n + rng.uniform(0, np.pi)
        reach = _u(rng, 0.25, 0.32)
        ends = np.c_[reach * exact.cos(ang), reach * exact.sin(ang), np.full(n, 0.04)]
        parts.append(_bars(np.tile([0, 0, zc], (n, 1)), ends, 0.02, 6))
        parts.append(g.spheres(ends - [0, 0, 0.015], 0.025, subdivisions=1))
    else:  # sled: a U-shaped runner on each side
        r = _u(rng, 0.01, 0.016)
        for s in (-1, 1):
            y = s * sy
            pts = np.array([[sx, y, h - t], [sx, y, r], [-sx, y, r], [-sx, y, h - t]])
            parts.append(_bars(pts[:-1], pts[1:], r, 6))
    # backrest at -x
    hb, tilt, tb = _u(rng, 0.3, 0.5), _u(rng, 0.0, 0.28), _u(rng, 0.02, 0.05)
    rot = _ry(-tilt)
    base = np.array([-d / 2 + tb / 2, 0.0, h])
    if rng.random() < 0.5:  # solid panel
        parts.append(_obox(base + exact.matmul(rot, [0, 0, hb / 2]), (tb, w * _u(rng, 0.85, 1.0), hb), rot))
    else:  # posts, top rail and slats
        n_slats = int(rng.integers(2, 6))
        post_top = base + exact.matmul(rot, [0, 0, hb])
        for s in (-1, 1):
            parts.append(_bar(base + [0, s * sy, 0], post_top + [0, s * sy, 0], 0.015, 6))
        parts.append(_obox(base + exact.matmul(rot, [0, 0, hb * 0.88]), (tb, 2 * sy + 0.03, hb * 0.2), rot))
        ys = np.linspace(-sy, sy, n_slats + 2)[1:-1]
        c = base + exact.matmul(rot, [0, 0, hb * 0.42])
        parts.append(
            g.oriented_boxes(
                np.c_[np.full(n_slats, c[0]), ys, np.full(n_slats, c[2])],
                np.tile([tb * 0.6, 0.025, hb * 0.75], (n_slats, 1)),
                np.tile(rot, (n_slats, 1, 1)),
            )
        )
    if rng.random() < 0.35:  # armrests
        za = h + _u(rng, 0.18, 0.25)
        for s in (-1, 1):
            parts.append(_bar((sx * 0.6, s * sy, h), (sx * 0.6, s * sy, za), 0.015, 6))
            parts.append(g.box((-d / 2, s * sy - 0.03, za), (sx * 0.9, s * sy + 0.03, za + 0.03)))
    return g.concatenate(parts)


def _table(rng):
    h, t = _u(rng, 0.68, 0.78), _u(rng, 0.02, 0.06)
    round_top = rng.random() < 0.3
    if round_top:
        r = _u(rng, 0.35, 0.65)
        L = W = 2 * r
        parts = [_disc((0, 0), h - t, h, r, 32)]
    else:
        L, W = _u(rng, 0.8, 2.0), _u(rng, 0.6, 1.0)
        parts = [g.box((-L / 2, -W / 2, h - t), (L / 2, W / 2, h))]
    style = _pick(rng, ("four", "four", "pedestal", "trestle"))
    if style == "four" or (style == "trestle" and round_top):
        n = 3 if round_top and rng.random() < 0.4 else 4
        inset = _u(rng, 0.04, 0.12)
        if round_top:
            ang = np.arange(n) * 2 * np.pi / n + np.pi / 4
            xy = 0.75 * (L / 2 - inset) * np.c_[exact.cos(ang), exact.sin(ang)]
        else:
            xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [L / 2 - inset, W / 2 - inset]
        r = _u(rng, 0.02, 0.045)
        parts.append(
            _bars(np.c_[xy, np.zeros(n)], np.c_[xy, np.full(n, h - t)], r, _pick(rng, (4, 10)), r * _u(rng, 0.6, 1))
        )
        if not round_top and rng.random() < 0.6:  # apron
            ah = _u(rng, 0.06, 0.12)
            ax, ay = L / 2 - inset, W / 2 - inset
            parts.append(g.box((-ax, ay - 0.02, h - t - ah), (ax, ay, h - t)))
            parts.append(g.box((-ax, -ay, h - t - ah), (ax, -ay + 0.02, h - t)))
            parts.append(g.box((ax - 0.02, -ay, h - t - ah), (ax, ay, h - t)))
            parts.append(g.box((-ax, -ay, h - t - ah), (-ax + 0.02, ay, h - t)))
        if not round_top and rng.random() < 0.3:  # lower shelf
            zs = _u(rng, 0.12, 0.25)
            parts.append(g.box((-L / 2 + inset, -W / 2 + inset, zs), (L / 2 - inset, W / 2 - inset, zs + 0.02)))
    elif style == "pedestal":
        parts.append(_bar((0, 0, 0.03), (0, 0, h - t), _u(rng, 0.04, 0.09), 12))
        if rng.random() < 0.5:
            parts.append(_disc((0, 0), 0, 0.03, _u(rng, 0.2, 0.35), 24))
        else:
            reach = _u(rng, 0.25, 0.4)
            parts.append(g.box((-reach, -0.04, 0), (reach, 0.04, 0.05)))
            parts.append(g.box((-0.04, -reach, 0), (0.04, reach, 0.05)))
    else:  # trestle: two end panels and a stretcher
        px = L / 2 - _u(rng, 0.1, 0.25)
        pt = _u(rng, 0.04, 0.08)
        for s in (-1, 1):
            parts.append(g.box((s * px - pt / 2, -W / 2 + 0.08, 0), (s * px + pt / 2, W / 2 - 0.08, h - t)))
        parts.append(g.box((-px, -0.03, 0.25), (px, 0.03, 0.35)))
    return g.concatenate(parts)


def _sofa(rng):
    W, D = _u(rng, 1.5, 2.4), _u(rng, 0.8, 1.0)  # W along y, D along x
    zs, zb = _u(rng, 0.38, 0.46), _u(rng, 0.7, 0.95)
    leg = _u(rng, 0.0, 0.12) if rng.random() < 0.6 else 0.0
    arms = _pick(rng, ("none", "low", "high", "high"))
    aw = 0.0 if arms == "none" else _u(rng, 0.1, 0.25)
    za = zs + (_u(rng, 0.05, 0.12) if arms == "low" else _u(rng, 0.18, 0.3))
    parts = [g.box((-D / 2, -W / 2 + aw, leg), (D / 2, W / 2 - aw, zs - 0.12))]  # base
    n_cush = int(rng.integers(1, 4))
    ys = np.linspace(-W / 2 + aw, W / 2 - aw, n_cush + 1)
    back_t = _u(rng, 0.15, 0.25)
    cx = 0.5 * (D / 2 + (-D / 2 + back_t))
    parts.append(
        g.boxes(
            np.c_[np.full(n_cush, cx), 0.5 * (ys[1:] + ys[:-1]), np.full(n_cush, zs - 0.06)],
            np.c_[np.full(n_cush, D - back_t), np.diff(ys) - 0.01, np.full(n_cush, 0.12)],
        )
    )
    tilt = _u(rng, 0.0, 0.2)
    rot = _ry(-tilt)
    base = np.array([-D / 2 + back_t / 2, 0.0, leg])
    parts.append(_obox(base + exact.matmul(rot, [0, 0, (zb - leg) / 2]), (back_t, W - 2 * aw + 0.02, zb - leg), rot))
    if arms != "none":
        for s in (-1, 1):
            parts.append(
                g.box(
                    (-D / 2, s * (W / 2) - (aw if s > 0 else 0), leg), (D / 2, s * (W / 2) + (aw if s < 0 else 0), za)
                )
            )
    if leg > 0.02:
        xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [D / 2 - 0.06, W / 2 - 0.06]
        parts.append(_bars(np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, leg + 0.01)], 0.025, 6))
    if rng.random() < 0.5:  # back cushions / pillows
        n = int(rng.integers(2, 4))
        yc = np.linspace(-W / 2 + aw, W / 2 - aw, n + 2)[1:-1]
        parts.append(
            g.spheres(
                np.c_[np.full(n, -D / 2 + back_t + 0.08), yc, np.full(n, zs + 0.18)],
                np.tile([0.07, 0.2, 0.17], (n, 1)),
                1,
            )
        )
    return g.concatenate(parts)


def _bench(rng):
    L, D, h = _u(rng, 1.1, 2.0), _u(rng, 0.35, 0.5), _u(rng, 0.4, 0.48)  # L along y
    parts = []
    if rng.random() < 0.6:  # slats
        n = int(rng.integers(3, 7))
        xs = np.linspace(-D / 2, D / 2, n + 1)
        gap = _u(rng, 0.005, 0.02)
        parts.append(
            g.boxes(
                np.c_[0.5 * (xs[1:] + xs[:-1]), np.zeros(n), np.full(n, h - 0.02)],
                np.c_[np.diff(xs) - gap, np.full(n, L), np.full(n, 0.04)],
            )
        )
    else:
        parts.append(g.box((-D / 2, -L / 2, h - 0.06), (D / 2, L / 2, h)))
    ey = L / 2 - _u(rng, 0.05, 0.2)
    if rng.random() < 0.5:  # end frames
        ft = _u(rng, 0.04, 0.08)
        for s in (-1, 1):
            parts.append(g.box((-D / 2 + 0.02, s * ey - ft / 2, 0), (D / 2 - 0.02, s * ey + ft / 2, h - 0.04)))
    else:
        xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [D / 2 - 0.04, ey]
        parts.append(_bars(np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, h - 0.03)], _u(rng, 0.02, 0.04), 4))
    if rng.random() < 0.55:  # backrest
        hb, tilt = _u(rng, 0.3, 0.45), _u(rng, 0.1, 0.3)
        rot = _ry(-tilt)
        n = int(rng.integers(2, 4))
        base = np.array([-D / 2 + 0.02, 0.0, h])
        c = np.array([base + exact.matmul(rot, [0, 0, 0.05 + (k + 0.5) * hb / n]) for k in range(n)])
        parts.append(g.oriented_boxes(c, np.tile([0.03, L, hb / n * 0.7], (n, 1)), np.tile(rot, (n, 1, 1))))
        for s in (-1, 1):
            parts.append(
                _bar(base + [0, s * ey, -0.05], base + exact.matmul(rot, [0, 0, hb + 0.05]) + [0, s * ey, 0], 0.025, 4)
            )
    return g.concatenate(parts)


def _bed(rng):
    L, W = _u(rng, 1.9, 2.2), _pick(rng, (_u(rng, 0.9, 1.0), _u(rng, 1.35, 1.9)))  # L along x
    zf, tm = _u(rng, 0.2, 0.4), _u(rng, 0.15, 0.3)
    parts = [
        g.box((-L / 2, -W / 2, zf - 0.1), (L / 2, W / 2, zf)),
        g.box((-L / 2 + 0.03, -W / 2 + 0.03, zf), (L / 2 - 0.03, W / 2 - 0.03, zf + tm)),
    ]
    xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [L / 2 - 0.05, W / 2 - 0.05]
    parts.append(_bars(np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, zf - 0.1)], 0.03, _pick(rng, (4, 8))))
    hh = _u(rng, 0.8, 1.3)
    parts.append(g.box((-L / 2 - 0.06, -W / 2 - 0.02, 0), (-L / 2, W / 2 + 0.02, hh)))
    if rng.random() < 0.5:
        parts.append(g.box((L / 2, -W / 2 - 0.02, 0), (L / 2 + 0.05, W / 2 + 0.02, zf + _u(rng, 0.1, 0.4))))
    n = 1 if W < 1.2 else 2
    yc = np.linspace(-W / 2, W / 2, n + 2)[1:-1]
    parts.append(
        g.spheres(
            np.c_[np.full(n, -L / 2 + 0.3), yc, np.full(n, zf + tm + 0.05)],
            np.tile([0.18, W / (2.4 * n), 0.07], (n, 1)),
            1,
        )
    )
    return g.concatenate(parts)


def _case(rng, W, D, H, legs: float, drawers: int, knobs: bool = True):
    """A box cabinet (W along y, D along x, front at +x) on legs with drawer fronts in relief."""
    parts = [g.box((-D / 2, -W / 2, legs), (D / 2, W / 2, H))]
    if legs > 0:
        xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [D / 2 - 0.03, W / 2 - 0.03]
        parts.append(_bars(np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, legs + 0.01)], 0.02, _pick(rng, (4, 8))))
    if drawers:
        zs = np.linspace(legs + 0.03, H - 0.03, drawers + 1)
        cols = 1 if W < 0.9 or rng.random() < 0.5 else 2
        yb = np.linspace(-W / 2 + 0.03, W / 2 - 0.03, cols + 1)
        zc, yc = np.meshgrid(0.5 * (zs[1:] + zs[:-1]), 0.5 * (yb[1:] + yb[:-1]))
        n = zc.size
        parts.append(
            g.boxes(
                np.c_[np.full(n, D / 2 + 0.008), yc.ravel(), zc.ravel()],
                np.c_[np.full(n, 0.016), np.full(n, np.diff(yb)[0] - 0.02), np.full(n, np.diff(zs)[0] - 0.02)],
            )
        )
        if knobs:
            parts.append(g.spheres(np.c_[np.full(n, D / 2 + 0.03), yc.ravel(), zc.ravel()], 0.015, 0))
    return parts


def _dresser(rng):
    W, D, H = _u(rng, 0.8, 1.6), _u(rng, 0.4, 0.55), _u(rng, 0.7, 1.2)
    return g.concatenate(_case(rng, W, D, H, _u(rng, 0.0, 0.15), int(rng.integers(3, 6))))


def _night_stand(rng):
    W, D, H = _u(rng, 0.4, 0.6), _u(rng, 0.35, 0.45), _u(rng, 0.45, 0.7)
    parts = _case(rng, W, D, H, _u(rng, 0.05, 0.2), int(rng.integers(1, 4)))
    if rng.random() < 0.4:  # open shelf look: a recessed top overhang
        parts.append(g.box((-D / 2 - 0.02, -W / 2 - 0.02, H), (D / 2 + 0.02, W / 2 + 0.02, H + 0.025)))
    return g.concatenate(parts)


def _wardrobe(rng):
    W, D, H = _u(rng, 0.8, 2.0), _u(rng, 0.5, 0.65), _u(rng, 1.7, 2.3)
    legs = _u(rng, 0.0, 0.12)
    parts = [g.box((-D / 2, -W / 2, legs), (D / 2, W / 2, H))]
    if legs > 0.02:
        xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [D / 2 - 0.04, W / 2 - 0.04]
        parts.append(_bars(np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, legs + 0.01)], 0.025, 4))
    n = int(rng.integers(2, 5))
    yb = np.linspace(-W / 2 + 0.01, W / 2 - 0.01, n + 1)
    zc = 0.5 * (legs + H)
    parts.append(
        g.boxes(
            np.c_[np.full(n, D / 2 + 0.01), 0.5 * (yb[1:] + yb[:-1]), np.full(n, zc)],
            np.c_[np.full(n, 0.02), np.diff(yb) - 0.012, np.full(n, H - legs - 0.04)],
        )
    )
    parts.append(
        _bars(
            np.c_[np.full(n, D / 2 + 0.04), yb[1:] - 0.06, np.full(n, zc - 0.15)],
            np.c_[np.full(n, D / 2 + 0.04), yb[1:] - 0.06, np.full(n, zc + 0.15)],
            0.012,
            6,
        )
    )
    if rng.random() < 0.5:  # crown moulding
        parts.append(g.box((-D / 2 - 0.03, -W / 2 - 0.03, H), (D / 2 + 0.03, W / 2 + 0.03, H + 0.06)))
    return g.concatenate(parts)


def _bookshelf(rng):
    W, D, H = _u(rng, 0.6, 1.3), _u(rng, 0.25, 0.4), _u(rng, 0.9, 2.1)  # open front at +x
    t = _u(rng, 0.015, 0.03)
    parts = [
        g.box((-D / 2, -W / 2, 0), (D / 2, -W / 2 + t, H)),
        g.box((-D / 2, W / 2 - t, 0), (D / 2, W / 2, H)),
        g.box((-D / 2, -W / 2, H - t), (D / 2, W / 2, H)),
        g.box((-D / 2, -W / 2, 0), (D / 2, W / 2, _u(rng, 0.03, 0.1))),
        g.box((-D / 2, -W / 2, 0), (-D / 2 + t / 2, W / 2, H)),
    ]
    n_shelves = max(2, int(round(H / _u(rng, 0.28, 0.4))))
    zs = np.linspace(parts[3].bounds[1, 2], H - t, n_shelves + 1)
    inner = W - 2 * t
    parts.append(
        g.boxes(
            np.c_[np.zeros(n_shelves - 1), np.zeros(n_shelves - 1), zs[1:-1]],
            np.c_[np.full(n_shelves - 1, D), np.full(n_shelves - 1, inner), np.full(n_shelves - 1, t)],
        )
    )
    # books: vectorised per shelf, random widths filled from the left up to a random fraction
    centres, sizes = [], []
    for k in range(n_shelves):
        gap = zs[k + 1] - zs[k] - t
        widths = rng.uniform(0.02, 0.06, 40)
        fill = _u(rng, 0.3, 0.95) * inner
        cum = np.cumsum(widths)
        keep = cum < fill
        w = widths[keep]
        if len(w) == 0:
            continue
        y = -inner / 2 + cum[keep] - w / 2
        hgt = gap * rng.uniform(0.55, 0.92, len(w))
        dep = D * rng.uniform(0.6, 0.9, len(w))
        centres.append(np.c_[-D / 2 + dep / 2 + 0.01, y, zs[k] + t / 2 + hgt / 2])
        sizes.append(np.c_[dep, w - 0.002, hgt])
    if centres:
        parts.append(g.boxes(np.concatenate(centres), np.concatenate(sizes)))
    return g.concatenate(parts)


def _desk(rng):
    L, W, h = _u(rng, 1.0, 1.8), _u(rng, 0.55, 0.8), _u(rng, 0.72, 0.77)  # L along y, front at +x
    t = _u(rng, 0.025, 0.04)
    parts = [g.box((-W / 2, -L / 2, h - t), (W / 2, L / 2, h))]
    style = _pick(rng, ("pedestals", "one_pedestal", "legs"))
    pw = _u(rng, 0.35, 0.45)
    if style in ("pedestals", "one_pedestal"):
        sides = (-1, 1) if style == "pedestals" else (int(_pick(rng, (-1, 1))),)
        for s in sides:
            y0, y1 = sorted((s * L / 2, s * (L / 2 - pw)))
            cab = _case(rng, y1 - y0, W - 0.04, h - t, 0.0, int(rng.integers(2, 4)))
            parts += [_scaled(m, offset=(0, 0.5 * (y0 + y1), 0)) for m in cab]
        if style == "one_pedestal":
            s = -sides[0]
            parts.append(g.box((-W / 2 + 0.02, s * L / 2 - 0.025, 0), (W / 2 - 0.02, s * L / 2 + 0.025, h - t)))
    else:
        xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [W / 2 - 0.04, L / 2 - 0.04]
        parts.append(_bars(np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, h - t)], 0.025, _pick(rng, (4, 10))))
    parts.append(
        g.box((-W / 2 + 0.02, -L / 2 + 0.05, h - t - _u(rng, 0.25, 0.45)), (-W / 2 + 0.04, L / 2 - 0.05, h - t))
    )  # modesty panel
    return g.concatenate(parts)


def _door(rng):
    W, H, T = _u(rng, 0.75, 1.0), _u(rng, 1.95, 2.2), _u(rng, 0.035, 0.05)  # in the y-z plane, facing +x
    parts = [g.box((-T / 2, -W / 2, 0), (T / 2, W / 2, H))]
    fw = _u(rng, 0.05, 0.1)
    parts += [
        g.box((-T, -W / 2 - fw, 0), (T, -W / 2, H + fw)),
        g.box((-T, W / 2, 0), (T, W / 2 + fw, H + fw)),
        g.box((-T, -W / 2, H), (T, W / 2, H + fw)),
    ]
    rows, cols = int(rng.integers(1, 4)), int(rng.integers(1, 3))
    zb = np.linspace(0.12, H - 0.12, rows + 1)
    yb = np.linspace(-W / 2 + 0.1, W / 2 - 0.1, cols + 1)
    zc, yc = np.meshgrid(0.5 * (zb[1:] + zb[:-1]), 0.5 * (yb[1:] + yb[:-1]))
    n = zc.size
    for s in (-1, 1):
        parts.append(
            g.boxes(
                np.c_[np.full(n, s * (T / 2 + 0.006)), yc.ravel(), zc.ravel()],
                np.c_[np.full(n, 0.012), np.full(n, np.diff(yb)[0] - 0.08), np.full(n, np.diff(zb)[0] - 0.08)],
            )
        )
    yh = W / 2 - 0.08
    parts.append(_bar((-T / 2 - 0.06, yh, 1.0), (T / 2 + 0.06, yh, 1.0), 0.01, 6))
    parts.append(_bar((T / 2 + 0.06, yh, 1.0), (T / 2 + 0.06, yh - 0.12, 1.0), 0.01, 6))
    return g.concatenate(parts)


def _stairs(rng):
    n = int(rng.integers(3, 11))
    rise, run, W = _u(rng, 0.15, 0.2), _u(rng, 0.25, 0.32), _u(rng, 0.8, 1.6)  # climbing towards +x
    k = np.arange(n)
    # solid steps: step k spans z in [0, (k+1) rise]
    parts = [
        g.boxes(
            np.c_[(k + 0.5) * run, np.zeros(n), (k + 1) * rise / 2],
            np.c_[np.full(n, run), np.full(n, W), (k + 1) * rise],
        )
    ]
    if rng.random() < 0.6:  # railing on one or both sides
        for s in (-1, 1) if rng.random() < 0.5 else (1,):
            y = s * (W / 2 - 0.04)
            top = (k + 1) * rise + 0.9
            parts.append(
                _bars(
                    np.c_[(k + 0.5) * run, np.full(n, y), (k + 1) * rise],
                    np.c_[(k + 0.5) * run, np.full(n, y), top],
                    0.015,
                    6,
                )
            )
            parts.append(_bar((0.5 * run, y, top[0]), ((n - 0.5) * run, y, top[-1]), 0.025, 8))
    return g.concatenate(parts)


# --------------------------------------------------------------------------- household items


def _bottle(rng):
    R, H = _u(rng, 0.03, 0.05), _u(rng, 0.18, 0.34)
    body = H * _u(rng, 0.45, 0.7)
    shoulder = H * _u(rng, 0.08, 0.22)
    rn = R * _u(rng, 0.25, 0.45)
    p = _u(rng, 0.4, 2.5)
    u = np.linspace(0, 1, 8)
    sh = np.c_[rn + (R - rn) * exact.power(exact.cos(u * np.pi / 2), p), body + u * shoulder]
    lip = rn * _u(rng, 1.05, 1.3)
    taper = _u(rng, 0.85, 1.0)
    prof = np.concatenate(
        [
            [[0, 0], [R * 0.92, 0], [R * taper, 0.012], [R, body * 0.5]],
            sh,
            [[rn, H - 0.015], [lip, H - 0.012], [lip, H], [0, H]],
        ]
    )
    m = g.revolve(prof, 20)
    if rng.random() < 0.3:  # flattened flask
        m = _scaled(m, sy=_u(rng, 0.5, 0.8))
    return m


def _cup(rng):
    R, H = _u(rng, 0.035, 0.05), _u(rng, 0.07, 0.12)
    flare = _u(rng, 1.0, 1.3)
    z = np.linspace(0, H, 6)
    r = R * (1 + (flare - 1) * z / H)
    parts = [g.revolve(_shell_profile(r, z, 0.005, 0.008), 20)]
    if rng.random() < 0.8:  # handle: a half ring of short bars
        a = np.linspace(-np.pi / 2, np.pi / 2, 7)
        hr = _u(rng, 0.025, 0.04)
        zc = H * 0.55
        pts = np.c_[R * flare * 0.95 + hr * exact.cos(a) * 0.9, np.zeros(7), zc + hr * exact.sin(a)]
        parts.append(_bars(pts[:-1], pts[1:], 0.006, 6))
    return g.concatenate(parts)


def _bowl(rng):
    R, H = _u(rng, 0.07, 0.16), _u(rng, 0.04, 0.1)
    p = _u(rng, 0.35, 0.8)
    z = np.linspace(0, H, 8)
    r = R * (0.35 + 0.65 * exact.power(z / H, p))
    parts = [g.revolve(_shell_profile(r, z, 0.006, 0.01), 24)]
    if rng.random() < 0.5:  # foot ring
        parts.append(_disc((0, 0), -0.01, 0.002, R * 0.3, 20))
    return g.concatenate(parts)


def _vase(rng):
    H, R = _u(rng, 0.2, 0.6), _u(rng, 0.05, 0.14)
    z = np.linspace(0, H, 14)
    k = rng.uniform(0.5, 2.0, 3)
    ph = rng.uniform(0, 2 * np.pi, 3)
    a = rng.uniform(0.05, 0.3, 3)
    bulge = 1 + (a[:, None] * exact.sin(np.outer(k, np.pi * z / H) + ph[:, None])).sum(0)
    neck = 1 - _u(rng, 0.2, 0.6) * np.clip((z / H - 0.6) / 0.4, 0, 1) ** 2
    r = np.clip(R * bulge * neck, 0.02, None)
    return g.revolve(_shell_profile(r, z, 0.006, 0.012), 24)


def _flower_pot(rng):
    H, R = _u(rng, 0.12, 0.35), _u(rng, 0.07, 0.2)
    flare = _u(rng, 1.1, 1.45)
    z = np.array([0, H * 0.85, H * 0.86, H])
    r = R * np.array([1.0, flare * 0.97, flare * 1.06, flare * 1.06])
    parts = [g.revolve(_shell_profile(r, z, 0.012, 0.02), 24), _disc((0, 0), 0.01, H * 0.8, R * flare * 0.9, 20)]
    if rng.random() < 0.7:  # a small plant in it
        n = int(rng.integers(3, 8))
        ang = rng.uniform(0, 2 * np.pi, n)
        tip = np.c_[R * 0.8 * exact.cos(ang), R * 0.8 * exact.sin(ang), H + rng.uniform(0.05, 0.25, n)]
        parts.append(_bars(np.tile([0, 0, H * 0.8], (n, 1)), tip, 0.004, 4))
        parts.append(_leaves_around(rng, tip, 12, 0.03, 0.04))
    return g.concatenate(parts)


def _plant(rng):
    pot_h, pot_r = _u(rng, 0.15, 0.35), _u(rng, 0.1, 0.2)
    parts = [
        g.revolve(
            np.array(
                [
                    [0, 0],
                    [pot_r * 0.8, 0],
                    [pot_r, pot_h],
                    [pot_r * 1.05, pot_h],
                    [pot_r * 1.05, pot_h + 0.02],
                    [0, pot_h + 0.02],
                ]
            ),
            20,
        )
    ]
    style = _pick(rng, ("bushy", "tall", "fronds"))
    n = int(rng.integers(4, 10))
    ang = rng.uniform(0, 2 * np.pi, n)
    base = np.tile([0.0, 0.0, pot_h], (n, 1))
    if style == "tall":
        height = _u(rng, 0.6, 1.4)
        trunk_top = np.array([0, 0, pot_h + height * 0.6])
        parts.append(_bar(base[0], trunk_top, 0.015, 6))
        tips = trunk_top + np.c_[exact.cos(ang), exact.sin(ang), rng.uniform(0.5, 1.5, n)] * height * 0.3
        parts.append(_bars(np.tile(trunk_top, (n, 1)), tips, 0.006, 4))
        parts.append(_leaves_around(rng, tips, int(rng.integers(15, 35)), height * 0.08, _u(rng, 0.04, 0.09)))
    else:
        reach = _u(rng, 0.2, 0.5)
        lift = _u(rng, 0.2, 0.8)
        mid = base + np.c_[exact.cos(ang) * reach * 0.4, exact.sin(ang) * reach * 0.4, rng.uniform(0.5, 1.0, n) * lift]
        tips = (
            base
            + np.c_[
                exact.cos(ang) * reach,
                exact.sin(ang) * reach,
                rng.uniform(0.3, 1.0, n) * lift * (0.6 if style == "fronds" else 1.1),
            ]
        )
        parts.append(_bars(np.r_[base, mid], np.r_[mid, tips], 0.006, 4))
        if style == "fronds":  # leaves lined along each stem
            t = rng.uniform(0.2, 1.0, (n, 20))
            pts = mid[:, None, :] + t[..., None] * (tips - mid)[:, None, :]
            pts = pts.reshape(-1, 3) + rng.normal(0, 0.02, (n * 20, 3))
            parts.append(g.triangle_soup(rng, pts, _u(rng, 0.05, 0.1), shape="quad"))
        else:
            parts.append(
                _leaves_around(rng, np.r_[mid, tips], int(rng.integers(10, 25)), reach * 0.15, _u(rng, 0.04, 0.08))
            )
    return g.concatenate(parts)


def _lamp(rng):
    style = _pick(rng, ("floor", "desk", "table"))
    parts = []
    if style == "floor":
        H = _u(rng, 1.3, 1.8)
        parts.append(_disc((0, 0), 0, 0.03, _u(rng, 0.12, 0.2), 20))
        parts.append(_bar((0, 0, 0.03), (0, 0, H - 0.2), 0.012, 8))
        top = np.array([0, 0, H - 0.25])
        rb, rt, hs = _u(rng, 0.15, 0.25), _u(rng, 0.08, 0.16), _u(rng, 0.2, 0.32)
    elif style == "table":
        H = _u(rng, 0.4, 0.7)
        parts.append(
            g.revolve(
                np.array(
                    [[0, 0], [0.08, 0], [_u(rng, 0.05, 0.1), H * 0.4], [0.015, H * 0.6], [0.01, H - 0.1], [0, H - 0.1]]
                ),
                20,
            )
        )
        top = np.array([0, 0, H - 0.15])
        rb, rt, hs = _u(rng, 0.1, 0.2), _u(rng, 0.06, 0.12), _u(rng, 0.14, 0.25)
    else:  # desk lamp with an elbow and a downward shade
        parts.append(_disc((0, 0), 0, 0.025, _u(rng, 0.07, 0.11), 20))
        a1, a2 = _u(rng, 0.1, 0.6), _u(rng, 0.8, 1.6)
        l1, l2 = _u(rng, 0.25, 0.4), _u(rng, 0.2, 0.35)
        p0 = np.array([0, 0, 0.025])
        p1 = p0 + l1 * np.array([exact.sin(a1), 0, exact.cos(a1)])
        p2 = p1 + l2 * np.array([exact.sin(a2), 0, exact.cos(a2)])
        parts.append(_bars(np.r_[[p0], [p1]], np.r_[[p1], [p2]], 0.008, 6))
        parts.append(g.spheres(p1[None], 0.015, 1))
        parts.append(_bar(p2 + [0.0, 0, 0.02], p2 - [0.0, 0, 0.1], _u(rng, 0.02, 0.04), 16, _u(rng, 0.06, 0.1)))
        return g.concatenate(parts)
    parts.append(_bar(top, top + [0, 0, hs], rb, 24, rt))
    return g.concatenate(parts)


def _monitor(rng):
    w = _u(rng, 0.4, 0.75)
    h = w * _u(rng, 0.56, 0.78)
    t = _u(rng, 0.015, 0.05)
    zs = _u(rng, 0.08, 0.2)
    parts = [g.box((-t / 2, -w / 2, zs), (t / 2, w / 2, zs + h))]
    if rng.random() < 0.3:  # CRT-like back
        d = _u(rng, 0.2, 0.4)
        back = np.array(
            [[-t / 2, y, z] for y in (-w / 2 + 0.02, w / 2 - 0.02) for z in (zs + 0.02, zs + h - 0.02)]
            + [[-t / 2 - d, y, z] for y in (-w / 4, w / 4) for z in (zs + h * 0.25, zs + h * 0.75)]
        )
        parts.append(g.convex(back))
    if rng.random() < 0.6:  # bezel in relief
        parts.append(g.box((t / 2, -w / 2, zs), (t / 2 + 0.008, w / 2, zs + 0.03)))
    neck_x = -t / 2 - 0.03
    parts.append(g.box((neck_x - 0.02, -0.03, 0.01), (neck_x + 0.02, 0.03, zs + h * 0.5)))
    if rng.random() < 0.5:
        parts.append(_disc((neck_x, 0), 0, 0.015, _u(rng, 0.09, 0.14), 20))
    else:
        bw = _u(rng, 0.18, 0.3)
        parts.append(g.box((neck_x - 0.1, -bw / 2, 0), (neck_x + 0.1, bw / 2, 0.015)))
    return g.concatenate(parts)


def _laptop(rng):
    W, D, T = _u(rng, 0.3, 0.4), _u(rng, 0.21, 0.28), _u(rng, 0.014, 0.025)  # W along y; hinge at -x
    opening = _u(rng, 1.6, 2.3)  # lid angle from the base, radians
    parts = [g.box((-D / 2, -W / 2, 0), (D / 2, W / 2, T))]
    rot = _ry(np.pi / 2 - opening)  # rotate the upright lid back by (opening - 90 deg)
    hinge = np.array([-D / 2, 0.0, T])
    lid_t = T * 0.5
    parts.append(_obox(hinge + exact.matmul(rot, [lid_t / 2, 0, D / 2 * 0.98]), (lid_t, W, D * 0.98), rot))
    # keyboard in relief
    rows, cols = 5, int(rng.integers(11, 15))
    xk = np.linspace(-D / 2 + 0.03, D / 2 - 0.09, rows)
    yk = np.linspace(-W / 2 + 0.03, W / 2 - 0.03, cols)
    X, Y = np.meshgrid(xk, yk)
    n = X.size
    parts.append(
        g.boxes(
            np.c_[X.ravel(), Y.ravel(), np.full(n, T + 0.002)], np.tile([0.014, (W - 0.06) / cols * 0.8, 0.004], (n, 1))
        )
    )
    return g.concatenate(parts)


def _keyboard(rng):
    rows, cols = int(rng.integers(5, 7)), int(rng.integers(12, 19))
    pitch = _u(rng, 0.017, 0.02)
    W, D = cols * pitch + 0.03, rows * pitch + 0.03  # W along y
    T = _u(rng, 0.012, 0.025)
    tilt = _u(rng, 0.0, 0.08)
    parts = [
        g.convex(
            np.array(
                [
                    [x, y, z]
                    for x in (-D / 2, D / 2)
                    for y in (-W / 2, W / 2)
                    for z in (0, T + (tilt * D if x < 0 else 0))
                ]
            )
        )
    ]
    xk = (np.arange(rows) - (rows - 1) / 2) * pitch
    yk = (np.arange(cols) - (cols - 1) / 2) * pitch
    X, Y = np.meshgrid(xk, yk)
    n = X.size
    ztop = T + tilt * D * (D / 2 - X.ravel()) / D
    parts.append(
        g.boxes(np.c_[X.ravel(), Y.ravel(), ztop + 0.004], np.tile([pitch * 0.82, pitch * 0.82, 0.008], (n, 1)))
    )
    if rng.random() < 0.6:  # space bar
        parts.append(g.box((xk[0] - pitch * 1.4, -pitch * 3, T), (xk[0] - pitch * 0.6, pitch * 3, T + 0.01)))
    return g.concatenate(parts)


def _toilet(rng):
    L, W, h = _u(rng, 0.45, 0.6), _u(rng, 0.34, 0.42), _u(rng, 0.38, 0.44)  # front at +x
    z = np.linspace(0.0, h, 7)
    r = 0.5 * W * (0.55 + 0.45 * exact.power(exact.sin(np.clip(z / h, 0, 1) * np.pi / 2), 0.7))
    bowl = g.revolve(_shell_profile(r, z, 0.02, h * 0.55), 24)
    parts = [_scaled(bowl, sx=L / W, offset=(0.06, 0, 0))]
    parts.append(_scaled(_disc((0, 0), h, h + 0.025, W / 2, 24), sx=L / W, offset=(0.06, 0, 0)))  # seat / lid
    tw, th, td = W * _u(rng, 0.9, 1.2), _u(rng, 0.3, 0.45), _u(rng, 0.15, 0.22)
    xb = -L / 2 + 0.06  # back of the bowl
    parts.append(g.box((xb - td + 0.04, -tw / 2, h - 0.05), (xb + 0.04, tw / 2, h - 0.05 + th)))  # tank
    pw = W * _u(rng, 0.22, 0.3)
    z0 = 0.0 if rng.random() < 0.7 else h * 0.3  # floor-standing or wall-hung
    parts.append(g.box((xb - 0.02, -pw, z0), (xb + 0.15, pw, h)))  # rear block joining bowl and tank
    return g.concatenate(parts)


def _bathtub(rng):
    L, W, H = _u(rng, 1.4, 1.85), _u(rng, 0.65, 0.85), _u(rng, 0.45, 0.62)
    t = _u(rng, 0.04, 0.1)
    if rng.random() < 0.55:  # built-in rectangular: bottom and four walls around the basin
        parts = [
            g.box((-L / 2, -W / 2, 0), (L / 2, W / 2, 0.12)),
            g.box((-L / 2, -W / 2, 0), (-L / 2 + t, W / 2, H)),
            g.box((L / 2 - t, -W / 2, 0), (L / 2, W / 2, H)),
            g.box((-L / 2, -W / 2, 0), (L / 2, -W / 2 + t, H)),
            g.box((-L / 2, W / 2 - t, 0), (L / 2, W / 2, H)),
        ]
        if rng.random() < 0.5:  # sloped back rest inside
            parts.append(_obox((-L / 2 + t + 0.12, 0, 0.3), (0.05, W - 2 * t, 0.45), _ry(-0.5)))
        return g.concatenate(parts)
    # freestanding oval: a revolved shell stretched along x, on four feet
    foot = _u(rng, 0.05, 0.12)
    z = np.linspace(0, H - foot, 8)
    r = 0.5 * W * (0.7 + 0.3 * exact.sin(np.clip(z / (H - foot), 0, 1) * np.pi / 2))
    shell = g.revolve(_shell_profile(r, z, t * 0.5, 0.05), 32)
    parts = [_scaled(shell, sx=L / W, offset=(0, 0, foot))]
    xy = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [L * 0.3, W * 0.25]
    parts.append(g.spheres(np.c_[xy, np.full(4, foot * 0.6)], foot * 0.6, 1))
    return g.concatenate(parts)


def _tent(rng):
    L, W, H = _u(rng, 1.8, 3.0), _u(rng, 1.2, 2.5), _u(rng, 1.0, 1.8)
    if rng.random() < 0.5:  # A-frame ridge tent
        over = _u(rng, 0.0, 0.2)
        pts = np.array(
            [
                [-L / 2, -W / 2, 0],
                [L / 2, -W / 2, 0],
                [-L / 2, W / 2, 0],
                [L / 2, W / 2, 0],
                [-L / 2 - over, 0, H],
                [L / 2 + over, 0, H],
            ]
        )
        parts = [g.convex(pts)]
    else:  # dome: a revolved quarter ellipse stretched to L x W
        a = np.linspace(0, np.pi / 2, 9)
        prof = np.r_[[[0, 0]], np.c_[exact.cos(a), exact.sin(a) * H][:-1], [[0, H]]]
        parts = [_scaled(g.revolve(prof, 24), sx=L / 2, sy=W / 2)]
    # guy pegs and a door flap in relief
    parts.append(
        _bars(
            np.array([[L / 2 + 0.3, 0, 0.0], [-L / 2 - 0.3, 0, 0]]),
            np.array([[L / 2 + 0.3, 0, 0.15], [-L / 2 - 0.3, 0, 0.15]]),
            0.01,
            4,
        )
    )
    return g.concatenate(parts)


def _guitar(rng):
    electric = rng.random() < 0.35
    T = _u(rng, 0.035, 0.05) if electric else _u(rng, 0.08, 0.12)  # thickness along x (face +x)
    lr, ur = _u(rng, 0.17, 0.21), _u(rng, 0.12, 0.15)
    zl = lr
    zu = zl + lr * _u(rng, 0.9, 1.2) + ur * 0.3
    parts = [_bar((-T / 2, 0, zl), (T / 2, 0, zl), lr, 28), _bar((-T / 2, 0, zu), (T / 2, 0, zu), ur, 24)]
    if electric:  # a horn
        parts.append(_bar((-T / 2, ur * 0.9, zu + ur * 0.6), (T / 2, ur * 0.9, zu + ur * 0.6), ur * 0.35, 12))
    neck_l = _u(rng, 0.45, 0.55)
    z0 = zu + ur * 0.7
    parts.append(g.box((0.0, -0.025, z0 - 0.05), (T / 2 * 0.9 if not electric else T / 2, 0.025, z0 + neck_l)))
    head_a = _u(rng, 0.0, 0.25)
    rot = _ry(-head_a)
    parts.append(_obox(np.array([0.01, 0, z0 + neck_l]) + exact.matmul(rot, [0, 0, 0.09]), (0.02, 0.08, 0.18), rot))
    if not electric:  # bridge
        parts.append(g.box((T / 2, -0.06, zl - lr * 0.45), (T / 2 + 0.01, 0.06, zl - lr * 0.35)))
    return g.concatenate(parts)


def _stool(rng):
    h = _u(rng, 0.42, 0.8)
    round_seat = rng.random() < 0.7
    rs, ts = _u(rng, 0.14, 0.22), _u(rng, 0.025, 0.06)
    parts = [_disc((0, 0), h - ts, h, rs, 24) if round_seat else g.box((-rs, -rs, h - ts), (rs, rs, h))]
    if rng.random() < 0.25:  # swivel
        parts.append(_bar((0, 0, 0.03), (0, 0, h - ts), 0.025, 10))
        parts.append(_disc((0, 0), 0, 0.03, rs * _u(rng, 1.0, 1.5), 24))
        return g.concatenate(parts)
    n = _pick(rng, (3, 4, 4))
    ang = np.arange(n) * 2 * np.pi / n + rng.uniform(0, np.pi)
    top_r, bot_r = rs * 0.7, rs * _u(rng, 0.8, 1.4)
    top = np.c_[top_r * exact.cos(ang), top_r * exact.sin(ang), np.full(n, h - ts)]
    bot = np.c_[bot_r * exact.cos(ang), bot_r * exact.sin(ang), np.zeros(n)]
    r = _u(rng, 0.012, 0.025)
    parts.append(_bars(bot, top, r, _pick(rng, (4, 8))))
    if rng.random() < 0.6:  # foot rest ring of rungs
        f = _u(rng, 0.25, 0.45)
        ring = bot + f * (top - bot)
        parts.append(_bars(ring, np.roll(ring, 1, axis=0), r * 0.7, 6))
    return g.concatenate(parts)


# --------------------------------------------------------------------------- people and vehicles


def _person(rng, height_m: float | None = None, stride_rad: float | None = None):
    H = _u(rng, 1.5, 1.95) if height_m is None else float(height_m)
    build = _u(rng, 0.88, 1.18)
    sw, hw = 0.115 * H * build, 0.06 * H * build  # half shoulder / hip widths
    limb = 0.028 * H * build
    thigh, shin = 0.245 * H, 0.245 * H
    upper, fore = 0.17 * H, 0.16 * H
    phi = _u(rng, 0.0, 0.45) if stride_rad is None else float(stride_rad)  # walking stride half-angle
    bend = _u(rng, 0.0, 0.5)
    hip_z = 0.53 * H
    legs, ankles = [], []
    for side, a in ((1, phi), (-1, -phi)):
        hip = np.array([0.0, side * hw, hip_z])
        knee = hip + exact.matmul(_ry(a), [0, 0, -thigh])
        ankle = knee + exact.matmul(_ry(a - (bend if a < 0 else 0.3 * bend)), [0, 0, -shin])
        legs.append((hip, knee, limb * 1.6, limb * 1.15))
        legs.append((knee, ankle, limb * 1.15, limb * 0.75))
        ankles.append(ankle)
    drop = min(a[2] for a in ankles) - 0.07  # lower the body so the lowest ankle is at foot height
    parts = []
    p0 = np.array([leg[0] for leg in legs])
    p1 = np.array([leg[1] for leg in legs])
    parts.append(g.frustums(p0, p1, [leg[2] for leg in legs], [leg[3] for leg in legs], 8))
    ank = np.array(ankles)
    parts.append(g.boxes(ank + [0.06, 0, -0.035], np.tile([0.26, 0.09 * build, 0.07], (2, 1))))
    # torso: convex hull of an ellipse at the hips and one at the chest
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    hips = np.c_[0.1 * H * build * 0.55 * exact.cos(t), (hw + limb) * exact.sin(t), np.full(12, hip_z - 0.02)]
    chest_z = 0.8 * H
    chest = np.c_[0.07 * H * build * exact.cos(t), sw * exact.sin(t), np.full(12, chest_z)]
    waist = np.c_[0.06 * H * build * exact.cos(t), hw * 1.05 * exact.sin(t), np.full(12, 0.63 * H)]
    parts.append(g.convex(np.r_[hips, waist, chest]))
    parts.append(_bar((0, 0, chest_z), (0, 0, 0.87 * H), 0.025 * H, 8, 0.022 * H))
    parts.append(g.spheres(np.array([[0.01 * H, 0, 0.93 * H]]), np.array([[0.055 * H, 0.047 * H, 0.066 * H]]), 2))
    # arms swing against the legs, with some abduction and an elbow bend
    swing = phi * _u(rng, 0.5, 1.0)
    arms = []
    for side, a in ((1, -swing), (-1, swing)):
        ab = _u(rng, 0.05, 0.3)
        sh = np.array([0.0, side * sw, 0.805 * H])
        rot = exact.matmul(_rx(side * -ab), _ry(a))
        el = sh + exact.matmul(rot, [0, 0, -upper])
        wr = el + exact.matmul(exact.matmul(rot, _ry(-_u(rng, 0.0, 0.7))), [0, 0, -fore])
        arms += [(sh, el, limb * 0.95, limb * 0.8), (el, wr, limb * 0.8, limb * 0.6)]
    parts.append(
        g.frustums(
            np.array([a[0] for a in arms]),
            np.array([a[1] for a in arms]),
            [a[2] for a in arms],
            [a[3] for a in arms],
            8,
        )
    )
    parts.append(g.spheres(np.array([arms[1][1], arms[3][1]]), limb * 0.75, 1))
    if rng.random() < 0.3:  # a backpack
        parts.append(
            g.box((-0.07 * H * build - 0.15, -sw * 0.7, 0.6 * H), (-0.07 * H * build + 0.02, sw * 0.7, 0.79 * H))
        )
    m = g.concatenate(parts)
    v = np.asarray(m.vertices) - [0, 0, drop]
    return g.mesh(v, m.faces)


def _car(rng, kind: str | None = None):
    kind = _pick(rng, ("sedan", "sedan", "hatchback", "suv", "van", "pickup")) if kind is None else kind
    L = {"sedan": (4.3, 5.0), "hatchback": (3.7, 4.3), "suv": (4.4, 5.0), "van": (4.6, 5.4), "pickup": (5.0, 5.6)}[kind]
    L = _u(rng, *L)
    W = _u(rng, 1.65, 1.95)
    c = _u(rng, 0.14, 0.2) if kind in ("sedan", "hatchback") else _u(rng, 0.2, 0.3)
    rw = _u(rng, 0.3, 0.36) if kind in ("sedan", "hatchback") else _u(rng, 0.35, 0.42)
    belt = c + (_u(rng, 0.55, 0.7) if kind in ("sedan", "hatchback") else _u(rng, 0.7, 0.9))
    roof = {
        "sedan": (1.38, 1.5),
        "hatchback": (1.42, 1.55),
        "suv": (1.65, 1.85),
        "van": (1.85, 2.1),
        "pickup": (1.75, 1.9),
    }[kind]
    roof = _u(rng, *roof)
    bev = _u(rng, 0.08, 0.2)
    hw = W / 2
    # lower body: convex hull of a bevelled side profile, slightly narrower at the belt line
    prof = np.array(
        [
            [-L / 2, c + bev],
            [-L / 2 + bev, c],
            [L / 2 - bev * 1.5, c],
            [L / 2, c + bev * 1.5],
            [L / 2 - 0.05, belt - 0.05],
            [L / 2 - 0.25, belt],
            [-L / 2 + 0.1, belt],
            [-L / 2, belt - 0.1],
        ]
    )
    body = np.r_[
        np.c_[prof[:, 0], np.full(len(prof), -hw), prof[:, 1]], np.c_[prof[:, 0], np.full(len(prof), hw), prof[:, 1]]
    ]
    body[:, 1] *= np.where(body[:, 2] > belt - 0.15, 0.97, 1.0)
    parts = [g.convex(body)]
    # cabin (greenhouse): a trapezoid prism narrower at the roof
    hood = {"sedan": (1.0, 1.3), "hatchback": (0.8, 1.0), "suv": (0.9, 1.1), "van": (0.4, 0.7), "pickup": (1.0, 1.3)}[
        kind
    ]
    xf_base = L / 2 - _u(rng, *hood)
    rake_f = _u(rng, 0.5, 0.9) if kind != "van" else _u(rng, 0.3, 0.6)
    if kind == "sedan":
        xr_base = -L / 2 + _u(rng, 0.6, 0.9)
        rake_r = _u(rng, 0.5, 0.8)
    elif kind == "pickup":
        xr_base = xf_base - _u(rng, 1.6, 2.1)
        rake_r = 0.1
    else:
        xr_base = -L / 2 + 0.1
        rake_r = _u(rng, 0.1, 0.35)
    rh = hw - _u(rng, 0.1, 0.2)
    cab = np.array(
        [
            [xf_base, -hw * 0.97, belt],
            [xf_base, hw * 0.97, belt],
            [xr_base, -hw * 0.97, belt],
            [xr_base, hw * 0.97, belt],
            [xf_base - rake_f, -rh, roof],
            [xf_base - rake_f, rh, roof],
            [xr_base + rake_r, -rh, roof],
            [xr_base + rake_r, rh, roof],
        ]
    )
    parts.append(g.convex(cab))
    if kind == "pickup":  # the bed: floor and walls behind the cabin
        t = 0.05
        zb = belt + _u(rng, 0.0, 0.1)
        parts += [
            g.box((-L / 2, -hw, belt - 0.1), (xr_base, -hw + t, zb)),
            g.box((-L / 2, hw - t, belt - 0.1), (xr_base, hw, zb)),
            g.box((-L / 2, -hw, belt - 0.1), (-L / 2 + t, hw, zb)),
        ]
    # wheels: cylinders along y, slightly proud of the body
    over_f, over_r = _u(rng, 0.75, 1.0), _u(rng, 0.7, 1.1)
    xw = np.array([L / 2 - over_f, L / 2 - over_f, -L / 2 + over_r, -L / 2 + over_r])
    sy = np.array([1, -1, 1, -1])
    tire = _u(rng, 0.18, 0.26)
    parts.append(
        g.frustums(np.c_[xw, sy * (hw - tire), np.full(4, rw)], np.c_[xw, sy * (hw + 0.02), np.full(4, rw)], rw, rw, 14)
    )
    # mirrors
    parts.append(
        g.boxes(
            np.array([[xf_base - 0.1, hw + 0.08, belt + 0.1], [xf_base - 0.1, -hw - 0.08, belt + 0.1]]),
            np.tile([0.12, 0.16, 0.1], (2, 1)),
        )
    )
    if rng.random() < 0.2 and kind in ("suv", "van"):  # roof box / rails
        parts.append(g.box((xr_base + 0.5, -rh * 0.7, roof), (xf_base - rake_f - 0.2, rh * 0.7, roof + 0.25)))
    return g.concatenate(parts)


def _airplane(rng):
    L = 1.0
    R = L * _u(rng, 0.035, 0.06)
    nose, tail = _u(rng, 0.08, 0.16), _u(rng, 0.2, 0.3)
    z = np.r_[np.linspace(0, nose, 5), [L - tail], np.linspace(L - tail, L, 4)[1:]]
    r = np.r_[R * np.sqrt(np.linspace(0.02, 1, 5)), [R], R * np.linspace(1, 0.25, 4)[1:]]
    prof = np.r_[[[0, 0]], np.c_[r, z], [[0, L]]]
    fus = g.revolve(prof, 16)
    # lay the fuselage along x (nose at +x)
    rot = _ry(-np.pi / 2)
    fus = g.transform(fus, np.block([[rot, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    fus = _scaled(fus, offset=(L / 2, 0, 0))
    span = _u(rng, 0.8, 1.2)
    sweep = _u(rng, 0.0, 0.3)
    chord = _u(rng, 0.12, 0.22)
    xw = _u(rng, -0.05, 0.1)
    zt = _u(rng, -0.6, 0.6) * R  # low / mid / high wing
    dihedral = _u(rng, 0.0, 0.08)
    th = 0.012
    wing = []
    for s in (-1, 1):
        tip_y = s * span / 2
        pts = np.array(
            [
                [xw + chord / 2, 0, zt],
                [xw - chord / 2, 0, zt],
                [xw + chord / 4 - sweep, tip_y, zt + dihedral * span / 2],
                [xw - chord / 4 - sweep * 1.0 - chord * 0.1, tip_y, zt + dihedral * span / 2],
            ]
        )
        wing.append(g.convex(np.r_[pts, pts + [0, 0, th]]))
    parts = [fus] + wing
    ts = span * _u(rng, 0.28, 0.4)
    xt = -L / 2 + 0.08
    for s in (-1, 1):
        pts = np.array(
            [
                [xt + 0.08, 0, 0],
                [xt - 0.04, 0, 0],
                [xt - 0.02 - sweep * 0.3, s * ts / 2, 0.01],
                [xt - 0.08 - sweep * 0.3, s * ts / 2, 0.01],
            ]
        )
        parts.append(g.convex(np.r_[pts, pts + [0, 0, 0.008]]))
    fh = _u(rng, 0.1, 0.18)
    pts = np.array(
        [[xt + 0.1, 0, 0], [xt - 0.05, 0, 0], [xt - 0.02 - sweep * 0.4, 0, fh], [xt - 0.09 - sweep * 0.4, 0, fh]]
    )
    parts.append(g.convex(np.r_[pts - [0, 0.004, 0], pts + [0, 0.004, 0]]))
    if rng.random() < 0.7:  # engines under the wings
        n = _pick(rng, (1, 2))
        for k in range(n):
            y = span / 2 * (0.3 + 0.3 * k)
            for s in (-1, 1):
                yy = s * y
                x0 = xw + chord / 2 - sweep * (y / (span / 2)) + 0.05
                parts.append(_bar((x0, yy, zt - 0.03), (x0 - 0.12, yy, zt - 0.03), R * 0.45, 12))
    return g.concatenate(parts)


def _cone(rng):
    style = _pick(rng, ("traffic", "solid", "truncated"))
    if style == "traffic":
        H = _u(rng, 0.3, 0.9)
        b = H * _u(rng, 0.45, 0.6)
        parts = [
            g.box((-b / 2, -b / 2, 0), (b / 2, b / 2, 0.03)),
            _bar((0, 0, 0.03), (0, 0, H), b * 0.38, 24, b * 0.06),
        ]
        for f in rng.uniform(0.35, 0.8, int(rng.integers(0, 3))):  # reflective bands in relief
            r_at = b * 0.38 + (b * 0.06 - b * 0.38) * f
            parts.append(
                _bar((0, 0, 0.03 + f * (H - 0.03) - 0.02), (0, 0, 0.03 + f * (H - 0.03) + 0.02), r_at + 0.004, 24)
            )
        return g.concatenate(parts)
    R = _u(rng, 0.2, 0.5)
    H = _u(rng, 0.5, 1.5)
    rt = 0.0 if style == "solid" else R * _u(rng, 0.15, 0.5)
    return g.revolve(
        np.array([[0, 0], [R, 0], [max(rt, 1e-3) if rt else 0.0, H], [0, H]])
        if rt
        else np.array([[0, 0], [R, 0], [0, H]]),
        int(rng.integers(16, 33)),
    )


_BUILDERS: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "airplane": _airplane,
    "bathtub": _bathtub,
    "bed": _bed,
    "bench": _bench,
    "bookshelf": _bookshelf,
    "bottle": _bottle,
    "bowl": _bowl,
    "car": _car,
    "chair": _chair,
    "cone": _cone,
    "cup": _cup,
    "desk": _desk,
    "door": _door,
    "dresser": _dresser,
    "flower_pot": _flower_pot,
    "guitar": _guitar,
    "keyboard": _keyboard,
    "lamp": _lamp,
    "laptop": _laptop,
    "monitor": _monitor,
    "night_stand": _night_stand,
    "person": _person,
    "plant": _plant,
    "sofa": _sofa,
    "stairs": _stairs,
    "stool": _stool,
    "table": _table,
    "tent": _tent,
    "toilet": _toilet,
    "vase": _vase,
    "wardrobe": _wardrobe,
}

OBJECT_CLASSES: tuple[str, ...] = tuple(_BUILDERS)


def make_object(name: str, rng: np.random.Generator, *, normalize: bool = True) -> trimesh.Trimesh:
    """A procedural object of ModelNet40 category ``name``, its shape drawn from ``rng``.

    name: one of :data:`OBJECT_CLASSES`; rng: numpy Generator (the same state gives the same vertices).
    normalize=True (default): bounding box centred at the origin, scaled to fit the unit sphere
    (farthest vertex at radius 1), z up, x forward; it rests on ``z = mesh.bounds[0, 2]``.
    normalize=False: real size in metres, bounding box centred in x and y, resting on z = 0.
    Raises :class:`UnknownObjectError` (a ``KeyError``) listing the known names.
    """
    try:
        builder = _BUILDERS[name]
    except KeyError:
        raise UnknownObjectError(f"unknown object class {name!r}; known: {', '.join(OBJECT_CLASSES)}") from None
    m = builder(rng)
    if normalize:
        return g.normalize_to_unit_sphere(m)
    v = np.asarray(m.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return g.mesh(v - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], m.faces)


def make_car(rng: np.random.Generator, kind: str | None = None) -> trimesh.Trimesh:
    """A car at real size (metres), x forward, bounding box centred in x-y, wheels on z = 0.

    kind: ``"sedan"``, ``"hatchback"``, ``"suv"``, ``"van"``, ``"pickup"`` or None (drawn from rng).
    """
    return _at_rest(_car(rng, kind))


def make_person(
    rng: np.random.Generator, height_m: float | None = None, stride_rad: float | None = None
) -> trimesh.Trimesh:
    """A person at real size (metres), facing +x, centred in x-y, feet on z = 0.

    height_m: body height (None: drawn in [1.5, 1.95]); stride_rad: leg half-angle of the walking pose.
    """
    return _at_rest(_person(rng, height_m, stride_rad))


def _at_rest(m: trimesh.Trimesh) -> trimesh.Trimesh:
    v = np.asarray(m.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return g.mesh(v - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], m.faces)
