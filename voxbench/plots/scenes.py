"""Pictures of scans and scenes (matplotlib, Agg): top-down views and range images coloured by semantic class.

:func:`render_scan` draws one simulated :class:`~voxbench.sim.lidar.Scan` three ways: top-down
(x-y in the sensor frame), a side elevation (x-z), and its range image (ring x azimuth) coloured
by semantic class, with the measured range as a second range image.
:func:`render_scene_topdown` draws a scene's triangles from above with its road path and actors;
:func:`render_camera` ray-casts a shaded pinhole-camera picture of a scene (to look at the geometry).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from voxbench.scenes.base import SEMANTIC_CLASSES, Scene  # noqa: E402

__all__ = ["SEMANTIC_COLORS", "semantic_colors", "range_image", "render_scan", "render_scene_topdown", "render_camera"]

# One RGB colour per semantic class (index = class id), chosen to tell neighbours apart.
SEMANTIC_COLORS: np.ndarray = np.array(
    [
        (0.55, 0.55, 0.55),  # unlabeled
        (0.60, 0.45, 0.30),  # ground
        (0.25, 0.25, 0.28),  # road
        (0.70, 0.62, 0.80),  # sidewalk
        (0.90, 0.55, 0.20),  # building
        (0.75, 0.20, 0.15),  # roof
        (0.45, 0.25, 0.10),  # trunk
        (0.15, 0.65, 0.15),  # foliage
        (0.55, 0.80, 0.25),  # bush
        (0.05, 0.40, 0.20),  # hedge
        (0.60, 0.90, 0.55),  # lawn
        (0.50, 0.50, 0.65),  # rock
        (0.95, 0.85, 0.10),  # pole
        (1.00, 0.30, 0.60),  # sign
        (0.60, 0.35, 0.60),  # fence
        (0.10, 0.45, 0.95),  # car
        (0.95, 0.10, 0.10),  # pedestrian
        (0.10, 0.85, 0.85),  # object
    ]
)
assert len(SEMANTIC_COLORS) == len(SEMANTIC_CLASSES)


def semantic_colors(semantic: np.ndarray) -> np.ndarray:
    """RGB colours (P, 3) float in [0, 1] for semantic class ids ``semantic (P,)`` (unknown ids grey)."""
    s = np.asarray(semantic, dtype=np.int64)
    s = np.where((s >= 0) & (s < len(SEMANTIC_COLORS)), s, 0)
    return SEMANTIC_COLORS[s]


def _legend(ax, ids, loc="upper right", **kw) -> None:
    handles = [Patch(color=SEMANTIC_COLORS[i], label=SEMANTIC_CLASSES[i]) for i in sorted(set(int(i) for i in ids))]
    if handles:
        ax.legend(handles=handles, loc=loc, fontsize=7, framealpha=0.85, **kw)


def range_image(scan) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The scan as (L, C) range images, rows by elevation (highest first), columns by azimuth (+pi ... -pi, front in the middle).

    Returns ``semantic (L, C) int16`` (-1 where no return), ``range_m (L, C) float32`` (NaN where no return),
    ``elevation_deg (L,)`` of the rows and ``azimuth_deg (C,)`` of the columns.
    """
    sensor = scan.sensor
    n_l, n_c = int(sensor.n_lasers), int(sensor.columns_per_turn)
    elev = np.asarray(sensor.elevations_rad, dtype=np.float64)
    col_az = np.asarray(sensor.column_azimuths_rad(), dtype=np.float64)
    row_of_ring = np.empty(n_l, dtype=np.int64)
    row_of_ring[np.argsort(-elev, kind="stable")] = np.arange(n_l)
    col_order = np.argsort(-col_az, kind="stable")
    pos_of_col = np.empty(n_c, dtype=np.int64)
    pos_of_col[col_order] = np.arange(n_c)
    sem = np.full((n_l, n_c), -1, dtype=np.int16)
    rng_img = np.full((n_l, n_c), np.nan, dtype=np.float32)
    if hasattr(scan, "column"):
        col = np.asarray(scan.column, dtype=np.int64)
    else:  # nearest column by azimuth
        step = 2 * np.pi / n_c
        col = np.rint((np.asarray(scan.azimuth_rad) - col_az[0]) / step).astype(np.int64) % n_c
    r = row_of_ring[np.asarray(scan.ring, dtype=np.int64)]
    c = pos_of_col[col]
    sem[r, c] = np.asarray(scan.semantic, dtype=np.int16)
    rng_img[r, c] = np.asarray(scan.range_m, dtype=np.float32)
    return sem, rng_img, np.rad2deg(elev[np.argsort(-elev, kind="stable")]), np.rad2deg(col_az[col_order])


def render_scan(
    scan, path, *, title: str | None = None, topdown_extent_m: float | None = None, max_points: int = 150_000
) -> Path:
    """Write a PNG picture of one scan to ``path``; returns the path.

    scan: a :class:`voxbench.sim.lidar.Scan` (uses ``points (P, 3)`` sensor frame, ``semantic``,
    ``ring``, ``column``, ``range_m``, ``sensor``). Panels: top-down x-y scatter (sensor at the
    origin, x forward to the right, y left up the page), side elevation x-z, and range images
    (ring x azimuth, front in the middle) by semantic class and by range, with a legend.
    topdown_extent_m: half-width of the top-down window (None: the points' extent, at most 80 m).
    max_points: points drawn in the scatter plots (a deterministic subsample beyond that).
    """
    path = Path(path)
    pts = np.asarray(scan.points, dtype=np.float64)
    sem = np.asarray(scan.semantic)
    n = len(pts)
    idx = np.arange(n) if n <= max_points else np.linspace(0, n - 1, max_points).astype(np.int64)
    p, s = pts[idx], sem[idx]
    colors = semantic_colors(s)
    ext = topdown_extent_m
    if ext is None:
        ext = float(min(80.0, np.percentile(np.abs(p[:, :2]), 99))) if n else 10.0
    fig = plt.figure(figsize=(16, 12), dpi=110)
    gs = fig.add_gridspec(3, 2, height_ratios=[2.2, 0.8, 0.8], width_ratios=[1.0, 1.0], hspace=0.25, wspace=0.12)
    ax = fig.add_subplot(gs[0, 0])
    order = np.argsort(p[:, 2])  # draw low points first so tops show from above
    ax.scatter(p[order, 0], p[order, 1], c=colors[order], s=0.4, linewidths=0, rasterized=True)
    ax.plot([0], [0], marker=(3, 0, -90), color="k", markersize=10)
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, ext)
    ax.set_aspect("equal")
    ax.set_xlabel("x forward [m]")
    ax.set_ylabel("y left [m]")
    ax.set_title(f"top-down, {n} returns")
    _legend(ax, np.unique(sem))
    ax2 = fig.add_subplot(gs[0, 1])
    side = np.abs(p[:, 1]) < ext / 2
    o2 = np.argsort(-np.abs(p[side, 1]))  # nearer the x-z plane drawn last
    ps, cs = p[side][o2], colors[side][o2]
    ax2.scatter(ps[:, 0], ps[:, 2], c=cs, s=0.4, linewidths=0, rasterized=True)
    ax2.set_xlim(-ext, ext)
    zlo = float(np.percentile(p[:, 2], 0.5)) if n else -2
    zhi = float(np.percentile(p[:, 2], 99.9)) if n else 2
    ax2.set_ylim(zlo - 1, max(zhi + 1, zlo + 2 * ext * 0.35))
    ax2.set_aspect("equal")
    ax2.set_xlabel("x forward [m]")
    ax2.set_ylabel("z up [m]")
    ax2.set_title(f"side view (|y| < {ext / 2:.0f} m)")
    sem_img, rng_img, elev_deg, az_deg = range_image(scan)
    rgb = np.ones(sem_img.shape + (3,)) * 0.97
    hit = sem_img >= 0
    rgb[hit] = semantic_colors(sem_img[hit])
    extent = (az_deg[0], az_deg[-1], elev_deg[-1], elev_deg[0])
    ax3 = fig.add_subplot(gs[1, :])
    ax3.imshow(rgb, aspect="auto", interpolation="nearest", extent=extent)
    ax3.set_ylabel("elevation [deg]")
    ax3.set_title(f"range image by class ({sem_img.shape[0]} rings x {sem_img.shape[1]} columns, white: no return)")
    _legend(ax3, np.unique(sem_img[hit]), loc="upper left", ncol=9)
    ax4 = fig.add_subplot(gs[2, :])
    im = ax4.imshow(
        np.log10(np.clip(rng_img, 0.5, None)), aspect="auto", interpolation="nearest", extent=extent, cmap="turbo"
    )
    ax4.set_xlabel("azimuth [deg] (left ... front ... right)")
    ax4.set_ylabel("elevation [deg]")
    ax4.set_title("range image by range")
    cb = fig.colorbar(im, ax=ax4, fraction=0.02, pad=0.01)
    ticks = np.array([1, 3, 10, 30, 100])
    cb.set_ticks(np.log10(ticks))
    cb.set_ticklabels([f"{t} m" for t in ticks])
    fig.suptitle(title or f"scan at t0 = {getattr(scan, 't0', 0.0):.2f} s ({getattr(scan.sensor, 'name', 'lidar')})")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def render_scene_topdown(
    scene: Scene, path, *, title: str | None = None, max_triangles: int = 400_000, time_s: float = 0.0
) -> Path:
    """Write a PNG of ``scene`` seen from above: its triangles filled by semantic class (higher ones drawn over
    lower ones), the road path, and the actors at ``time_s`` (arrows along their heading). Returns the path.
    """
    from matplotlib.collections import PolyCollection

    path = Path(path)
    tri = np.asarray(scene.mesh.vertices)[np.asarray(scene.mesh.faces)]
    sem = np.asarray(scene.triangle_semantic)
    n = len(tri)
    idx = np.arange(n) if n <= max_triangles else np.linspace(0, n - 1, max_triangles).astype(np.int64)
    t, s = tri[idx], sem[idx]
    order = np.argsort(t[:, :, 2].max(axis=1), kind="stable")
    lo, hi = tri[:, :, :2].reshape(-1, 2).min(axis=0), tri[:, :, :2].reshape(-1, 2).max(axis=0)
    span = hi - lo
    w = 14.0
    fig, ax = plt.subplots(figsize=(w, max(4.0, w * span[1] / max(span[0], 1e-9)) + 1), dpi=110)
    pc = PolyCollection(t[order, :, :2], facecolors=semantic_colors(s[order]), edgecolors="none", rasterized=True)
    ax.add_collection(pc)
    if scene.path is not None:
        ax.plot(scene.path[:, 0], scene.path[:, 1], "w--", lw=0.8)
    ids = set(np.unique(sem).tolist())
    if scene.actors:
        poses = np.stack([a.trajectory.pose_at(np.array([time_s]))[0] for a in scene.actors])
        col = semantic_colors(np.array([a.semantic_id for a in scene.actors]))
        ax.quiver(
            poses[:, 0, 3],
            poses[:, 1, 3],
            poses[:, 0, 0],
            poses[:, 1, 0],
            color=col,
            scale=60,
            width=0.002,
            edgecolor="k",
            linewidth=0.3,
        )
        ids |= {a.semantic_id for a in scene.actors}
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{scene.name}: {len(scene.mesh.faces)} triangles, {len(scene.actors)} actors")
    _legend(ax, ids, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def render_camera(
    scene: Scene,
    path,
    *,
    eye,
    look_at,
    fov_deg: float = 60.0,
    size=(960, 540),
    time_s: float = 0.0,
    title: str | None = None,
    threads: int | None = None,
) -> Path:
    """Write a PNG of ``scene`` seen by a pinhole camera at ``eye (3,)`` looking at ``look_at (3,)`` (world, metres).

    Pixels are ray-cast with the simulator's Embree caster (actors at ``time_s``), coloured by
    semantic class and shaded by the hit normal (Lambert plus ambient); misses are sky.
    fov_deg: horizontal field of view; size: (width, height) pixels. Returns the path.
    """
    from voxbench.sim.raycast import SceneRaycaster

    path = Path(path)
    eye = np.asarray(eye, dtype=np.float64)
    fwd = np.asarray(look_at, dtype=np.float64) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= max(np.linalg.norm(right), 1e-12)
    up = np.cross(right, fwd)
    w, h = int(size[0]), int(size[1])
    half = np.tan(np.deg2rad(fov_deg) / 2)
    u = (np.arange(w) + 0.5) / w * 2 - 1
    v = ((np.arange(h) + 0.5) / h * 2 - 1) * h / w
    uu, vv = np.meshgrid(u * half, -v * half)
    d = fwd + uu[..., None] * right + vv[..., None] * up
    d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)
    hits = SceneRaycaster.for_scene(scene).cast(np.broadcast_to(eye, d.shape), d, time_s, threads=threads)
    hit = hits.triangle >= 0
    light = np.array([0.35, 0.25, 0.9])
    light /= np.linalg.norm(light)
    n = hits.normal[hit]
    n = np.where((np.einsum("ij,ij->i", n, d[hit]) > 0)[:, None], -n, n)  # face the camera
    shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
    fog = np.exp(-hits.distance[hit] / 250.0)[:, None]
    sky = np.array([0.80, 0.88, 0.97])
    img = np.tile(sky, (len(d), 1))
    img[hit] = fog * semantic_colors(hits.semantic[hit]) * shade[:, None] + (1 - fog) * sky
    fig, ax = plt.subplots(figsize=(w / 100, h / 100 + 0.4), dpi=100)
    ax.imshow(img.reshape(h, w, 3), interpolation="nearest")
    ax.set_axis_off()
    ax.set_title(title or f"{scene.name} from {np.round(eye, 1).tolist()}", fontsize=9)
    _legend(ax, np.unique(hits.semantic[hit]), loc="lower left", ncol=6)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
