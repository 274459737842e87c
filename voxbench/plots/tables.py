"""Table II's pictures: RMS forward error per method with its interval, for a table (:func:`plot_summary`) and
along a sweep (:func:`plot_sweep`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd


def plot_summary(summary: pd.DataFrame, path) -> Path:
    """RMS forward error (cm, log scale) per method and dataset with its bootstrap interval; PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = summary[summary["frames"] > 0]
    datasets = list(dict.fromkeys(s["dataset"]))
    methods = list(dict.fromkeys(s["method"]))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(datasets) + 2), 4.5))
    width = 0.8 / max(len(methods), 1)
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
            np.arange(len(datasets)) + (i - (len(methods) - 1) / 2) * width,
            value,
            width,
            yerr=err,
            capsize=2,
            label=method,
        )
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(datasets)), datasets)
    ax.set(ylabel="RMS forward error (cm)", title="Scan registration (Table II analog), 95% interval over frames")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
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
