"""The leaderboard's figures: ROC curves, the monitor statistic against the true D2D error
(the paper's Fig. 5), error histograms, and a scan pair with the flagged voxels (Fig. 7)."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

SIGMA2_COLOUR = "#e8b500"  # yellow, as in the paper's Fig. 7
DNN_COLOUR = "#7b2cbf"  # purple


def _grid(n: int, size: float = 3.6):
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(size * cols, size * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes.flat


def roc_curves(results, path: Path) -> Path:
    """One panel per dataset: the ROC curve of each bias detector, with its AUC."""
    with_curves = [r for r in results if r.curves]
    fig, axes = _grid(max(1, len(with_curves)))
    for ax, r in zip(axes, with_curves):
        for det, (fpr, tpr) in r.curves.items():
            auc = r.detection[det].get("auc", np.nan)
            submitted = det.startswith("submission: ")  # dashed and thicker: not a baseline
            ax.plot(
                fpr, tpr, label=f"{det} (AUC {auc:.2f})", ls="--" if submitted else "-", lw=2.0 if submitted else 1.5
            )
        ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
        ax.axvline(0.05, color="0.5", lw=0.6, ls=":")
        ax.set(
            title=f"{r.name} ({100 * r.biased_share:.0f}% biased)",
            xlabel="false-alarm rate",
            ylabel="detection rate",
            xlim=(0, 1),
            ylim=(0, 1.01),
        )
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


MAX_SCATTER_POINTS = 20_000


def _subsample(n: int, seed: int = 0) -> np.ndarray:
    """At most MAX_SCATTER_POINTS indices of n, the same every run (for readable, fast scatters)."""
    if n <= MAX_SCATTER_POINTS:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, MAX_SCATTER_POINTS, replace=False))


def monitor_vs_error(results, path: Path, threshold_m: float = 0.05) -> Path:
    """The monitor statistic |L U^T (x_DNN - d2d_full)| against the true compact D2D error (Fig. 5)."""
    fig, axes = _grid(len(results))
    for ax, r in zip(axes, results):
        truth, score = r.arrays["truth"], r.arrays["preds"]["hybrid_filter"].bias_score
        err = np.linalg.norm(truth["err_full_compact"], axis=1)
        biased = truth["bias_label"]
        keep = _subsample(len(err))
        err, score, biased = err[keep], score[keep], biased[keep]
        ax.scatter(100 * err[~biased], 100 * score[~biased], s=3, alpha=0.4, label="unbiased", color="tab:blue")
        ax.scatter(100 * err[biased], 100 * score[biased], s=3, alpha=0.4, label="biased", color="tab:red")
        hi = max(1.0, float(np.percentile(100 * np.concatenate([err, score]), 99.5)))
        ax.plot([0, hi], [0, hi], color="0.6", lw=0.8)
        ax.axvline(100 * threshold_m, color="0.3", lw=0.8, ls=":")
        ax.axhline(100 * r.arrays["hybrid"].threshold_m, color=DNN_COLOUR, lw=0.8, ls="--", label="alert limit T")
        rho = np.corrcoef(err, score)[0, 1] if len(err) > 2 else np.nan
        ax.set(
            title=f"{r.name} (r = {rho:.2f})",
            xlabel="true D2D error, compact (cm)",
            ylabel="monitor statistic (cm)",
            xlim=(0, hi),
            ylim=(0, hi),
        )
        ax.legend(loc="upper left", fontsize=7, markerscale=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def error_histograms(results, path: Path, estimators=("mean_d2d", "pointnet", "prior")) -> Path:
    """Histograms of the per-voxel compact error norm of the main estimators, per dataset."""
    from voxbench.d2d import compact_norm

    fig, axes = _grid(len(results))
    for ax, r in zip(axes, results):
        truth = r.arrays["truth"]
        errors = {
            e: 100 * compact_norm(r.arrays["preds"][e].translation - truth["t_true"], truth["U"], truth["L"])
            for e in estimators
            if e in r.arrays["preds"]
        }
        hi = max(1.0, float(np.percentile(np.concatenate(list(errors.values())), 99)))
        bins = np.linspace(0, hi, 40)
        for e, v in errors.items():
            ax.hist(v, bins=bins, histtype="step", lw=1.4, label=f"{e} (RMS {np.sqrt(np.mean(v**2)):.1f} cm)")
        ax.set(title=r.name, xlabel="compact error |L U^T e| (cm)", ylabel="voxels")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


class FlaggedFrame(NamedTuple):
    """What :func:`flagged_voxels` draws, computed by its caller (the leaderboard solves the frame and runs the filters):
    name: the dataset's; frame: the test frame's id; batch: its voxels' TaskBatch (V voxels); keep_sigma, keep_dnn:
    (V,) bool the voxels 2-sigma and the DNN kept at the preliminary solution; biased: (V,) bool the bias label."""

    name: str
    frame: int
    batch: object
    keep_sigma: np.ndarray
    keep_dnn: np.ndarray
    biased: np.ndarray


def flagged_voxels(flagged: FlaggedFrame, path: Path) -> Path:
    """A keyframe seen from above with the voxels flagged by 2-sigma (yellow) and by the DNN (purple)."""
    batch, keep_sigma, keep_dnn, f = flagged.batch, flagged.keep_sigma, flagged.keep_dnn, flagged.frame
    fig, ax = plt.subplots(figsize=(9, 9))
    pts = (batch.points_ref + batch.mean_ref[:, None, :]).reshape(-1, 3)
    ax.scatter(pts[:, 0], pts[:, 1], s=0.3, color="0.55", label="keyframe (sampled points)")
    new = (batch.points_new + batch.mean_ref[:, None, :]).reshape(-1, 3)
    ax.scatter(new[:, 0], new[:, 1], s=0.3, color="tab:cyan", alpha=0.5, label="new scan")
    m = batch.mean_ref
    flagged_by = (
        ("2-sigma only", ~keep_sigma & keep_dnn, SIGMA2_COLOUR),
        ("DNN only", keep_sigma & ~keep_dnn, DNN_COLOUR),
        ("both", ~keep_sigma & ~keep_dnn, "black"),
    )
    for label, which, colour in flagged_by:
        ax.scatter(
            m[which, 0],
            m[which, 1],
            s=40,
            facecolor="none",
            edgecolor=colour,
            lw=1.5,
            label=f"{label} ({int(which.sum())})",
        )
    biased = flagged.biased
    ax.scatter(
        m[biased, 0], m[biased, 1], s=6, marker="x", color="tab:red", label=f"truly biased ({int(biased.sum())})"
    )
    ax.scatter([0], [0], marker="^", s=80, color="black")
    ax.set_aspect("equal")
    ax.set(title=f"{flagged.name}: test frame {f}, {len(m)} voxels", xlabel="x forward (m)", ylabel="y left (m)")
    lim = np.percentile(np.abs(m[:, :2]), 98) + 5
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim))
    ax.legend(loc="upper right", fontsize=8, markerscale=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
