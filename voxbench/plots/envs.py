"""rgb_array frames of the environments, drawn with matplotlib's Agg canvas (no display needed)."""

from __future__ import annotations

import numpy as np

#: Frame size in pixels (square): inches * dpi.
FIGURE_INCHES = 4.0
FIGURE_DPI = 80


def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(FIGURE_INCHES, FIGURE_INCHES), dpi=FIGURE_DPI)
    FigureCanvasAgg(fig)
    return fig


def figure_to_rgb(fig) -> np.ndarray:
    """Draw ``fig`` on its Agg canvas -> (H, W, 3) uint8 RGB array (a copy)."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3]).copy()


def render_voxel(points_ref, points_new, U, eigvals, L, estimate=None, t_true=None, title: str = "") -> np.ndarray:
    """One voxel task in its voxel-local frame -> (320, 320, 3) uint8.

    points_ref, points_new: (N, 3) float, voxel-local frame, m (blue, orange).
    U: (3, 3) eigenvector columns; eigvals: (3,) m^2; L: (3,) bool. Each axis k is drawn
    through the origin with half-length ``3 sqrt(eigvals[k])``: solid black when compact,
    dotted grey when masked out. estimate, t_true: (3,) m or None, drawn as arrows from the
    new cloud's mean (green: the estimate, red: the truth).
    """
    fig = _figure()
    ax = fig.add_subplot(projection="3d")
    pr, pn = np.asarray(points_ref, float), np.asarray(points_new, float)
    ax.scatter(pr[:, 0], pr[:, 1], pr[:, 2], s=3, c="tab:blue", label="keyframe")
    ax.scatter(pn[:, 0], pn[:, 1], pn[:, 2], s=3, c="tab:orange", label="new")
    U, ev, L = np.asarray(U, float), np.sqrt(np.maximum(np.asarray(eigvals, float), 0.0)), np.asarray(L, bool)
    for k in range(3):
        a = 3.0 * ev[k] * U[:, k]
        style = dict(color="black", lw=2) if L[k] else dict(color="0.6", lw=1, ls=":")
        ax.plot([-a[0], a[0]], [-a[1], a[1]], [-a[2], a[2]], **style)
    start = pn.mean(axis=0)
    for vec, color, name in ((estimate, "tab:green", "estimate"), (t_true, "tab:red", "truth")):
        if vec is not None and np.all(np.isfinite(vec)):
            ax.quiver(*start, *np.asarray(vec, float), color=color, lw=2, arrow_length_ratio=0.2, label=name)
    both = np.concatenate([pr, pn])
    half = max(float(np.max(np.abs(both))) if both.size else 1.0, 1e-3)
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_zlim(-half, half)
    ax.set_xlabel("x m")
    ax.set_ylabel("y m")
    ax.set_zlabel("z m")
    ax.legend(loc="upper left", fontsize=6)
    if title:
        ax.set_title(title, fontsize=8)
    return figure_to_rgb(fig)


def render_scan(center, d2d_full, kept, rejected, t_estimate=None, t_true=None, title: str = "") -> np.ndarray:
    """A scan pair seen from above (keyframe frame) -> (320, 320, 3) uint8.

    center: (V, 3) voxel centres, m; d2d_full: (V, 3) D2D estimates, m, drawn as arrows;
    kept / rejected: (V,) bool (green / red). Arrows are drawn 20 times their length. t_estimate, t_true: (3,) m or None, the
    scan-level translation (estimate and truth), drawn as arrows from the sensor origin.
    """
    fig = _figure()
    fig.subplots_adjust(left=0.16, bottom=0.13, right=0.96, top=0.92)
    ax = fig.add_subplot()
    c, d = np.asarray(center, float), np.asarray(d2d_full, float)
    for sel, color, name in (
        (np.asarray(kept, bool), "tab:green", "kept"),
        (np.asarray(rejected, bool), "tab:red", "rejected"),
    ):
        if sel.any():
            ax.scatter(c[sel, 0], c[sel, 1], s=6, c=color, label=name)
            ax.quiver(
                c[sel, 0],
                c[sel, 1],
                d[sel, 0],
                d[sel, 1],
                color=color,
                angles="xy",
                scale_units="xy",
                scale=0.05,
                width=0.003,
            )
    ax.plot([0], [0], marker="^", color="black")
    for vec, color, name in ((t_estimate, "tab:blue", "estimate x20"), (t_true, "black", "truth x20")):
        if vec is not None and np.all(np.isfinite(vec)):
            ax.quiver(0, 0, vec[0], vec[1], color=color, angles="xy", scale_units="xy", scale=0.05, label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x m (forward)")
    ax.set_ylabel("y m (left)")
    ax.legend(loc="upper right", fontsize=6)
    if title:
        ax.set_title(title, fontsize=8)
    return figure_to_rgb(fig)
