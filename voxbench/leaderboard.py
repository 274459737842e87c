"""``voxbench leaderboard`` and ``voxbench evaluate``: the suite's tables and plots, rebuilt from predictions.

The leaderboard generates (or reuses) the datasets of ``generators/``, trains or loads the
baselines, predicts every test split, and writes ``leaderboard/README.md`` (a Table I
analog of per-voxel RMS, an ROC table overall and per cause, a Table II analog of
scan-level forward error with voxel rejection), ``results.csv`` and PNG plots. Submitted
predictions in ``leaderboard/submissions/<name>/`` are re-scored, never trusted.
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

import voxbench
from voxbench import evaluation as ev
from voxbench.data import open_dataset
from voxbench.estimators import Prediction, load, predict_split

ROOT = Path(__file__).resolve().parents[1]
GENERATORS = ROOT / "generators"
BASELINES = ROOT / "baselines"
SUITE: tuple[str, ...] = ("modelnet40-uniform", "modelnet40-lidar", "forest", "city", "residential")
SCENES: tuple[str, ...] = ("forest", "city", "residential")
# Table I rows (translation estimators); the oracle is shown apart from the ranking.
TRANSLATION_ROWS: tuple[str, ...] = ("mean_d2d", "mean_d2d_sampled", "prior", "pointnet")
DETECTOR_ROWS: tuple[str, ...] = ("hybrid_filter", "sigma2")
# The paper's Table I (cm): per-voxel RMS of the DNN and of D2D.
PAPER_TABLE_I = {"modelnet40-uniform": (5.48, 3.61), "modelnet40-lidar": (5.82, 15.29), "kitti": (9.79, 14.04)}
# The paper's Table II (cm): RMS forward error, no rejection / 2-sigma / 2-sigma + DNN.
PAPER_TABLE_II = {"city": (1.47, 1.32, 1.34), "forest": (5.09, 4.63, 4.45), "residential": (3.70, 2.75, 2.60)}
SUBMISSION_FILES = ("record.json", "predictions.npz")


class SubmissionError(ValueError):
    """A submission that cannot be scored; the message says why."""


# --------------------------------------------------------------------------------------
# datasets and baselines
# --------------------------------------------------------------------------------------


def ensure_dataset(recipe_path: Path, *, workers: int = 1, progress: bool = True) -> Path:
    """The dataset of a recipe, generated unless an up-to-date file exists.

    A file made from a different recipe text (an edited recipe) is regenerated.
    """
    from voxbench.generate import default_output, generate
    from voxbench.recipes import load_recipe

    recipe = load_recipe(recipe_path)
    path = default_output(recipe)
    if path.exists():
        with open_dataset(path) as ds:
            if ds.metadata.get("recipe") == recipe.text:
                return path
    summary = generate(recipe, path, workers=workers, overwrite=True, progress=progress)
    print(summary.format())
    return path


def base_name(dataset_name: str) -> str:
    """``forest-mini`` -> ``forest``: the full recipe whose checkpoints serve its mini variant."""
    return dataset_name[: -len("-mini")] if dataset_name.endswith("-mini") else dataset_name


def pointnet_weights(dataset_name: str, variant: str = "small") -> Path:
    """Where the committed PointNet checkpoint for a dataset (and its mini variant) lives."""
    return BASELINES / "pointnet" / "weights" / f"{base_name(dataset_name)}-{variant}.pt"


def trained_pointnet(ds, dataset_name: str, *, quick: bool, seed: int = 0, progress: bool = True):
    """The PointNet for a dataset: its committed checkpoint, else trained here on the train split.

    Returns (estimator, provenance text).
    """
    weights = pointnet_weights(dataset_name)
    net = load(BASELINES / "pointnet")
    if weights.is_file():
        net.load_weights(weights)
        return net, f"checkpoint `{weights.relative_to(ROOT)}`"
    epochs = 8 if quick else None
    start = time.perf_counter()
    val = ds["val"] if "val" in ds.splits else None
    net.fit(ds["train"], seed=seed, val=val, epochs=epochs, progress=progress)
    return net, f"trained here for {net.card.get('epochs', epochs)} epochs in {time.perf_counter() - start:.0f} s (no checkpoint)"


def hybrid_from(pointnet, ds, *, seed: int = 0):
    """The hybrid DNN filter around a trained PointNet, its threshold picked on the val split."""
    module = _baseline_module("hybrid_filter")
    est = module.HybridFilter(pointnet)
    split = ds["val"] if "val" in ds.splits else ds["train"]
    scores = predict_split(est, split).bias_score
    labels = np.asarray(split.arrays(["bias_label"])["bias_label"], dtype=bool)
    if labels.all() or not labels.any():
        return est  # one class only: keep the default threshold
    est.threshold_m = module.pick_threshold(scores, labels, est.target_fpr)
    return est


def _baseline_module(name: str):
    from voxbench.estimators import baseline_module

    return baseline_module(BASELINES / name)


# --------------------------------------------------------------------------------------
# scoring one dataset
# --------------------------------------------------------------------------------------


@dataclass
class DatasetResults:
    """Everything the leaderboard shows for one dataset."""

    name: str
    dataset_id: str
    content_hash: str
    n_test: int
    biased_share: float
    translation: dict = field(default_factory=dict)  # estimator -> metrics dict
    detection: dict = field(default_factory=dict)  # detector -> metrics dict
    by_cause: pd.DataFrame | None = None
    registration: dict = field(default_factory=dict)  # filter -> metrics dict
    provenance: dict = field(default_factory=dict)  # estimator -> text
    curves: dict = field(default_factory=dict)  # detector -> (fpr, tpr)
    arrays: dict = field(default_factory=dict)  # for plots


def _truth(split) -> dict:
    return split.arrays(["t_true", "U", "L", "bias_label", "err_full_compact", "d2d_full", "frame"])


def score_dataset(name: str, path: Path, *, quick: bool, progress: bool = True) -> DatasetResults:
    """Predict the test split with every baseline and compute the tables' metrics."""
    with open_dataset(path) as ds:
        test = ds["test"]
        truth = _truth(test)
        res = DatasetResults(name, ds.metadata["dataset_id"], ds.content_hash, len(test), float(truth["bias_label"].mean()))
        preds: dict[str, Prediction] = {}
        preds["mean_d2d"] = predict_split(load(BASELINES / "mean_d2d"), test)
        preds["mean_d2d_sampled"] = predict_split(load(BASELINES / "mean_d2d", source="d2d_sampled"), test)
        prior = load(BASELINES / "prior")
        prior.fit(ds["train"], seed=0)
        preds["prior"] = predict_split(prior, test)
        pointnet, res.provenance["pointnet"] = trained_pointnet(ds, name, quick=quick, progress=progress)
        preds["pointnet"] = predict_split(pointnet, test)
        hybrid = hybrid_from(pointnet, ds)
        res.provenance["hybrid_filter"] = f"threshold {hybrid.threshold_m:.3f} m picked for {hybrid.target_fpr:.0%} false alarms on val"
        preds["hybrid_filter"] = Prediction(translation=None, bias_score=predict_split(hybrid, test).bias_score)
        oracle = _baseline_module("oracle").Oracle.from_split(test)
        preds["oracle"] = predict_split(oracle, test)
        if name in SCENES or base_name(name) in SCENES:
            preds["sigma2"] = predict_split(load(BASELINES / "sigma2"), test)
        for est_name, p in preds.items():
            if p.translation is not None:
                res.translation[est_name] = ev.Evaluator("translation").eval({"translation": p.translation, **truth})
            if p.bias_score is not None and est_name in DETECTOR_ROWS:
                try:
                    res.detection[est_name] = ev.Evaluator("detection").eval({"bias_score": p.bias_score, "bias_label": truth["bias_label"]})
                    roc = ev.roc_table(p.bias_score, truth["bias_label"])
                    res.curves[est_name] = (roc["fpr"].to_numpy(), roc["tpr"].to_numpy())
                except ValueError as exc:  # one class only (e.g. a tiny unbiased split)
                    res.detection[est_name] = {"note": str(exc)}
        meta = test.to_dataframe()
        class_names = ds.metadata.get("class_names") or []
        if class_names and "class_id" in meta:
            meta["class_id"] = [class_names[i] if 0 <= i < len(class_names) else str(i) for i in meta["class_id"]]
        res.by_cause = ev.group_metrics(meta, preds["pointnet"].translation, truth["t_true"], truth["U"], truth["L"],
                                        bias_score=preds["hybrid_filter"].bias_score, bias_label=truth["bias_label"])
        res.arrays = {"truth": truth, "preds": preds, "hybrid": hybrid}
        if "sigma2" in preds:
            res.registration = register_scene(test, hybrid, truth)
    return res


def oracle_filter(labels: np.ndarray, frame: np.ndarray, voxel: np.ndarray):
    """A voxel filter that keeps exactly the voxels whose bias label is False (an upper bound)."""
    lookup = {(int(f), int(v)): bool(b) for f, v, b in zip(frame, voxel, labels)}

    def keep(voxels, solution) -> np.ndarray:
        b = voxels.batch
        return np.array([not lookup[(int(f), int(v))] for f, v in zip(b.frame, b.voxel)], dtype=bool)

    return keep


def register_scene(test, hybrid, truth: dict) -> dict:
    """Table II for one scene split: scan-level D2D with no rejection, 2-sigma, 2-sigma + DNN, oracle."""
    from voxbench.registration import combine_filters, register_frames, sigma2_filter

    batch = test.batch(np.arange(len(test)))
    frames = test.frames()
    voxel = np.asarray(batch.voxel)
    filters = {
        "no rejection": None,
        "2-sigma": sigma2_filter,
        "2-sigma + DNN": combine_filters(sigma2_filter, hybrid.as_voxel_filter()),
        "oracle": oracle_filter(truth["bias_label"], truth["frame"], voxel),
    }
    out = {}
    for label, filt in filters.items():
        sol = register_frames(batch, voxel_filter=filt)
        T_true = frames["T_correction"][sol.frame]
        metrics = ev.trajectory_metrics(sol.T, T_true, sol.covariance)
        metrics["rejected_share"] = float(1 - sol.n_kept.sum() / len(batch))
        metrics["forward_error_m"] = (sol.T[:, 0, 3] - T_true[:, 0, 3]).tolist()
        out[label] = metrics
    return out


# --------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------


def _cm(v) -> float:
    return round(100 * float(v), 2)


def results_frame(results: list[DatasetResults], submissions: list[dict]) -> pd.DataFrame:
    """One tidy row per (dataset, estimator, metric): the content of results.csv."""
    rows = []
    for r in results:
        for kind, table in (("translation", r.translation), ("detection", r.detection), ("registration", r.registration)):
            for est, metrics in table.items():
                for metric, value in metrics.items():
                    if isinstance(value, (int, float, np.floating, np.integer)):
                        rows.append({"dataset": r.name, "dataset_id": r.dataset_id, "content_hash": r.content_hash,
                                     "kind": kind, "estimator": est, "metric": metric, "value": float(value)})
    for s in submissions:
        if s.get("metrics"):
            for metric, value in s["metrics"].items():
                if isinstance(value, (int, float)):
                    rows.append({"dataset": s["dataset"], "dataset_id": s["dataset_id"], "content_hash": s["content_hash"],
                                 "kind": "submission", "estimator": s["name"], "metric": metric, "value": float(value)})
    return pd.DataFrame(rows)


def table_i(results: list[DatasetResults], submissions: list[dict], key: str) -> pd.DataFrame:
    """Per-voxel RMS (cm), estimators x datasets; ``key`` is ``rms_full_m`` or ``rms_compact_m``."""
    names = list(TRANSLATION_ROWS) + sorted({s["name"] for s in submissions if s.get("metrics")}) + ["oracle"]
    table = pd.DataFrame(index=names, columns=[r.name for r in results], dtype=float)
    for r in results:
        for est in names:
            if est in r.translation:
                table.loc[est, r.name] = _cm(r.translation[est][key])
        for s in submissions:
            if s.get("metrics") and s["dataset"] == r.name and key in s["metrics"]:
                table.loc[s["name"], r.name] = _cm(s["metrics"][key])
    table.index = [f"{n} (not ranked)" if n == "oracle" else n for n in table.index]
    return table.dropna(how="all")


def roc_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """AUC, AP, TPR at 1%/5% FPR and the 5%-false-alarm trade-off, per dataset and detector."""
    rows = []
    for r in results:
        for det, m in r.detection.items():
            if "note" in m:
                rows.append({"dataset": r.name, "detector": det, "note": m["note"]})
                continue
            rows.append({"dataset": r.name, "detector": det, "biased share": round(r.biased_share, 3),
                         "AUC": round(m["auc"], 3), "AP": round(m["ap"], 3),
                         "TPR@1%FPR": round(m["tpr_at_fpr_0.01"], 3), "TPR@5%FPR": round(m["tpr_at_fpr_0.05"], 3),
                         "threshold@5%FA (cm)": _cm(m["threshold_at_fa_0.05"]),
                         "missed@5%FA": round(m["missed_detection_at_fa_0.05"], 3)})
    return pd.DataFrame(rows)


def cause_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """The hybrid filter's AUC and the PointNet's compact RMS per cause group."""
    frames = []
    for r in results:
        if r.by_cause is None or not len(r.by_cause):
            continue
        df = r.by_cause.copy()
        df.insert(0, "dataset", r.name)
        frames.append(df)
    if not frames:
        return pd.DataFrame()
    df = pd.concat(frames, ignore_index=True)
    df["biased_share"] = df["n_biased"] / df["n"]
    keep = [c for c in ("dataset", "grouping", "level", "n", "biased_share", "auc", "rms_compact_m") if c in df]
    df = df[keep]
    if "rms_compact_m" in df:
        df["rms_compact_m"] = (100 * df["rms_compact_m"]).round(2)
        df = df.rename(columns={"rms_compact_m": "PointNet RMS compact (cm)"})
    return df.round(3)


def table_ii(results: list[DatasetResults]) -> pd.DataFrame:
    """RMS forward translation error (cm) per scene and voxel filter, with NEES and the 2-sigma share."""
    rows = []
    for r in results:
        for filt, m in r.registration.items():
            rows.append({"scene": r.name, "filter": filt, "RMS forward (cm)": _cm(m["rms_forward_m"]),
                         "RMS translation (cm)": _cm(m["rms_translation_m"]),
                         "rejected": f"{100 * m['rejected_share']:.1f}%",
                         "mean NEES (6 dof)": round(m.get("mean_nees", np.nan), 2),
                         "inside 2-sigma (x)": round(m.get("share_within_bound_x", np.nan), 3)})
    return pd.DataFrame(rows)


def _md(df: pd.DataFrame, index: bool = False) -> str:
    return df.to_markdown(index=index, floatfmt=".2f") if len(df) else "(none)"
