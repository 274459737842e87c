"""The small helpers every object builder shares: uniform draws and picks, bars, boxes, discs,
rotations, scaled copies, vessel profiles and leaf clusters (trimesh primitives in metres).
"""

from __future__ import annotations

import numpy as np
import trimesh

from .. import geometry as g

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
