"""Table II's pictures: RMS forward error per method with its interval, for a table (:func:`plot_summary`) and
along a sweep (:func:`plot_sweep`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd


#: Table II's method families, in the order the figure groups them, each with its colour map (the variant is the
#: shade): the floor, the D2D rows without and with the DNN filter, the consensus rows, the peers, odometry, the
#: oracle.
METHOD_FAMILIES: tuple[tuple[str, str], ...] = (
    ("floor", "Greys"),
    ("D2D", "Blues"),
    ("D2D + DNN", "Purples"),
    ("D2D consensus", "Greens"),
    ("peers (GICP, VGICP)", "Oranges"),
    ("odometry (KISS-ICP)", "copper"),
    ("oracle", "Reds"),
)


def method_family(method: str) -> str:
    """The family of a Table II method name (:data:`METHOD_FAMILIES`); a submission's row joins "D2D + DNN"."""
    if method.startswith("T_init"):
        return "floor"
    if "oracle" in method:
        return "oracle"
    if method.lower().startswith("kiss-icp") or method.startswith("KISS-ICP"):
        return "odometry (KISS-ICP)"
    if method.startswith("small_gicp"):
        return "peers (GICP, VGICP)"
    if "consensus" in method:
        return "D2D consensus"
    if "DNN" in method or method.startswith("submission: "):
        return "D2D + DNN"
    return "D2D"


def family_colours(methods: list[str]) -> dict[str, tuple]:
    """{method: RGBA}: each family's colour map, its variants spread over the map's darker two thirds."""
    from matplotlib import colormaps

    out = {}
    for family, cmap in METHOD_FAMILIES:
        members = [m for m in methods if method_family(m) == family]
        for k, m in enumerate(members):
            out[m] = colormaps[cmap](0.85 - 0.5 * k / max(len(members) - 1, 1))
    return out


def plot_summary(summary: pd.DataFrame, path) -> Path:
    """RMS forward error (cm, log scale) per method and dataset with its bootstrap interval; PNG at ``path``.

    The methods are grouped by family (:data:`METHOD_FAMILIES`), one colour map a family and a shade a variant, with
    a gap between families; the legend, by family, lies outside the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = summary[summary["frames"] > 0]
    datasets = list(dict.fromkeys(s["dataset"]))
    order = {family: k for k, (family, _) in enumerate(METHOD_FAMILIES)}
    methods = sorted(dict.fromkeys(s["method"]), key=lambda m: order[method_family(m)])  # stable: table order within
    colours = family_colours(methods)
    # bar positions within a dataset's group: one slot a method, half a slot between families
    slots, x = [], 0.0
    for k, m in enumerate(methods):
        if k and method_family(m) != method_family(methods[k - 1]):
            x += 0.5
        slots.append(x)
        x += 1.0
    span = max(x, 1.0)
    width = 0.85 / span
    offsets = (np.array(slots) - (span - 1) / 2) * width
    fig, ax = plt.subplots(figsize=(max(7.0, 2.2 * len(datasets) + 2), 4.8))
    for i, method in enumerate(methods):
        m = s[s["method"] == method].set_index("dataset").reindex(datasets)
        value = 100 * m["rms_forward_m"].to_numpy(dtype=float)
        err = np.abs(
            np.vstack(
                [
                    value - 100 * m["rms_forward_m_low"].to_numpy(dtype=float),
                    100 * m["rms_forward_m_high"].to_numpy(dtype=float) - value,
                ]
            )
        )
        ax.bar(
            np.arange(len(datasets)) + offsets[i],
            value,
            width,
            yerr=err,
            capsize=1.5,
            color=colours[method],
            edgecolor="0.2",
            linewidth=0.3,
            error_kw={"elinewidth": 0.6},
            label=method,
        )
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(datasets)), datasets)
    ax.set(ylabel="RMS forward error (cm)", title="Scan registration (Table II analog), 95% interval over frames")
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles, labels, fontsize=6.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_sweep(df: pd.DataFrame, path, x_label: str) -> Path:
    """One PNG at ``path``: RMS forward error (cm, log scale) of a :func:`run_sweep` frame against the swept
    value, one line per method, the 95 % bootstrap interval as error bars; ``x_label`` labels the x axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(df) == 0:
        raise ValueError("plot_sweep: the sweep frame is empty")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    methods = list(dict.fromkeys(df["method"]))
    span = float(df["value"].max() - df["value"].min()) or 1.0
    for i, method in enumerate(methods):
        g = df[df["method"] == method].sort_values("value")
        y = 100 * g["rms_forward_m"].to_numpy(dtype=float)
        err = np.abs(
            np.vstack(
                [
                    y - 100 * g["rms_forward_m_low"].to_numpy(dtype=float),
                    100 * g["rms_forward_m_high"].to_numpy(dtype=float) - y,
                ]
            )
        )
        x = g["value"].to_numpy(dtype=float) + (i - (len(methods) - 1) / 2) * 0.012 * span  # side by side
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=method)
    ax.set_yscale("log")
    ax.set(
        xlabel=x_label,
        ylabel="RMS forward error (cm)",
        title=f"{df['parameter'].iloc[0]} sweep: 95% interval over frames",
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
