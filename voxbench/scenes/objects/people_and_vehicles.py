"""The builders of people, cars, airplanes and traffic cones (the scene generators place the
people and cars at real size through :func:`voxbench.scenes.objects.make_person` and ``make_car``).
"""

from __future__ import annotations

import numpy as np

from .. import geometry as g

from voxbench import exact

from .parts import _bar, _pick, _rx, _ry, _scaled, _u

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
