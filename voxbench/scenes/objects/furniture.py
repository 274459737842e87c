"""The furniture builders: chairs, tables, sofas, benches, beds, cabinets (dresser, night stand,
wardrobe), bookshelves, desks, doors and stairs.
"""

from __future__ import annotations

import numpy as np

from .. import geometry as g

from voxbench import exact

from .parts import _bar, _bars, _disc, _obox, _pick, _ry, _scaled, _u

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
