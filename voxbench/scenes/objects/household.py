"""The household-item builders: vessels (bottle, cup, bowl, vase, flower pot), plants, lamps,
screens and keyboards, bathroom fixtures, tents, guitars and stools.
"""

from __future__ import annotations

import numpy as np

from .. import geometry as g

from voxbench import exact

from .parts import _bar, _bars, _disc, _leaves_around, _obox, _pick, _ry, _scaled, _shell_profile, _u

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
