"""``voxbench leaderboard`` and ``voxbench evaluate``: the suite's tables and plots, rebuilt from predictions.

The leaderboard generates (or reuses) the datasets of ``generators/``, trains or loads the
baselines, predicts every test split, and writes ``leaderboard/README.md`` (a Table I
analog of per-voxel RMS, an ROC table overall and per cause, a Table II analog of
scan-level registration on the scene recipes' test scan pairs, regenerated and checked:
D2D with voxel rejection beside the peer methods, and the static control's NEES;
:mod:`voxbench.scan_table`), ``results.csv``, ``scan_table.csv`` and PNG plots. Submitted
predictions in ``leaderboard/submissions/<name>/`` are re-scored, never trusted; a submission
that cannot be scored is listed with its reason in the README and ``rejected_submissions.csv``.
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
from voxbench.estimators import Prediction, load, predict_split, predict_split_checked, value_problem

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
# The paper's findings on the object datasets, by dataset family: (letter, claim, PAPER_TABLE_I key, holds(low, high)).
# The ratio tested is RMS(D2D) / RMS(DNN) with its class-bootstrap interval: (a) holds unless the
# interval lies above 1 (the DNN clearly better), (b) holds when it lies above 1.
FINDINGS = {
    "modelnet-uniform": ("a", "on uniform samples D2D is about as good as or better than the DNN", "modelnet40-uniform",
                         lambda low, high: low <= 1.0),
    "modelnet-lidar": ("b", "on shadowed objects the DNN beats D2D", "modelnet40-lidar", lambda low, high: low > 1.0),
}
FINDING_RULES = {"a": "the interval's lower end is at most 1", "b": "the interval's lower end is above 1"}
# The D2D estimates and error axes of the ratio (x, y, z: keyframe frame, z up).
RATIO_D2D = {"mean_d2d_sampled": "D2D from the same N points", "mean_d2d": "D2D from all points"}
RATIO_AXES = {"norm": [0, 1, 2], "horizontal": [0, 1]}
BOOTSTRAP_SEED = 0
# The paper's Table II (cm): RMS forward error, no rejection / 2-sigma / 2-sigma + DNN.
PAPER_TABLE_II = {"city": (1.47, 1.32, 1.34), "forest": (5.09, 4.63, 4.45), "residential": (3.70, 2.75, 2.60)}
# Table II's control: a static scene (no moving actor, ego compensation) where an honest covariance gives NEES
# near its degrees of freedom; its DNN filter is the network of the scene it is a static copy of.
CONTROL = "control-static"
CONTROL_NETWORK = {"control-static": "city"}
HONEST_NEES = (3.0, 12.0)  # the control's mean NEES (6 dof) of a covariance called honest
QUICK_SCAN_FRAMES = 6  # Table II frames per recipe in the quick run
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
    """``forest-mini`` -> ``forest``: the full recipe a mini variant shrinks (its family of tables)."""
    return dataset_name[: -len("-mini")] if dataset_name.endswith("-mini") else dataset_name


def _card_summary(card: dict) -> str:
    if not card:
        return ""
    return (f": trained on {card.get('dataset_id')} ({str(card.get('content_hash', ''))[:12]}), "
            f"{card.get('epochs_run')} epochs (best {card.get('best_epoch')}), {card.get('wall_time_s', 0) / 60:.1f} min, "
            f"val compact RMS {100 * card.get('val_rms_compact_m', float('nan')):.2f} cm")


def _shown(path: Path) -> str:
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def trained_pointnet(ds, *, checkpoints: Path, train_missing: bool, allow_untrained: bool = False, quick: bool = False,
                     seed: int = 0, progress: bool = True):
    """The PointNet for a dataset, loaded through ``load(baselines/pointnet, dataset=ds)`` (the checkpoint
    whose card names the dataset's id and content hash), searching the folder's own checkpoint folders
    and then ``checkpoints`` (where this leaderboard keeps the networks it trained).

    When none matches: ``train_missing`` trains one here (8 epochs for ``quick``, else at most 10
    minutes), saves it with its card under ``checkpoints/<dataset name>/`` and loads it back by
    dataset; else ``allow_untrained`` scores the randomly initialised network; else the
    :class:`~voxbench.estimators.CheckpointNotFound` (naming the ``voxbench train`` command) is raised.
    Returns (estimator, provenance text).
    """
    from voxbench.estimators import CheckpointMismatch, CheckpointNotFound, DatasetIdentity, folder_config

    spec = BASELINES / "pointnet"
    identity = DatasetIdentity.of(ds)
    dirs = [*folder_config(spec).get("checkpoint_dirs", ["weights"]), str(Path(checkpoints).resolve())]
    try:
        net = load(spec, dataset=identity, checkpoint_dirs=dirs)
        return net, f"checkpoint `{_shown(net.checkpoint.parent)}`{_card_summary(net.card)}"
    except CheckpointNotFound as exc:
        if not train_missing:
            if not allow_untrained:
                raise type(exc)(f"{exc} (voxbench leaderboard: or --train-missing to train it here briefly)",
                                train_command=exc.train_command, cards=exc.cards) from None
            net = load(spec, dataset=identity, checkpoint_dirs=dirs, allow_untrained=True)
            return net, f"**untrained** (randomly initialised, --allow-untrained): {exc}"
        why = ("its checkpoints name another content hash" if isinstance(exc, CheckpointMismatch)
               else "no checkpoint names it")
    # no checkpoint for this dataset: a short training here (8 epochs for --quick, else at most 10 minutes)
    options = {"epochs": 8} if quick else {"max_seconds": 600.0}
    start = time.perf_counter()
    net = load(spec, weights=None)
    val = ds["val"] if "val" in ds.splits else None
    card = net.fit(ds["train"], seed=seed, val=val, progress=progress, **options)
    folder = Path(checkpoints) / identity.name
    net.save(folder, card={**card, "dataset_id": identity.dataset_id, "content_hash": identity.content_hash,
                           "trained_by": "voxbench leaderboard"})
    net = load(spec, dataset=identity, checkpoint_dirs=dirs)  # back through the same by-dataset path
    return net, (f"trained here on {identity.dataset_id} for {net.card.get('epochs_run')} epochs in {time.perf_counter() - start:.0f} s ({why}); "
                 f"saved to `{_shown(folder)}` and loaded back by dataset")


def hybrid_from(pointnet, ds, *, seed: int = 0):
    """The hybrid DNN filter around a trained PointNet, its threshold picked on the val split
    for the filter's target false-alarm rate (the network is not retrained)."""
    est = _baseline_module("hybrid_filter").HybridFilter(pointnet)
    val = ds["val"] if "val" in ds.splits else None
    est.fit(ds["train"], seed=seed, val=val, train_network=False, progress=False)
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
    provenance: dict = field(default_factory=dict)  # estimator -> text
    curves: dict = field(default_factory=dict)  # detector -> (fpr, tpr)
    arrays: dict = field(default_factory=dict)  # for plots
    family: str = ""  # the recipe's dataset family (modelnet-uniform, modelnet-lidar, scene)
    ratios: dict = field(default_factory=dict)  # (D2D estimator, axes) -> bootstrap_rms_ratio dict (+ rms_d2d_m, rms_pointnet_m)


def _truth(split) -> dict:
    return split.arrays(["t_true", "U", "L", "bias_label", "err_full_compact", "d2d_full", "frame", "class_id"])


def class_ratios(preds: dict[str, Prediction], truth: dict, rng: np.random.Generator,
                 n_resamples: int = ev.DEFAULT_BOOTSTRAP_RESAMPLES) -> dict:
    """RMS(D2D) / RMS(PointNet) with a 95 % bootstrap interval over object classes (``class_id``).

    For each D2D estimator of :data:`RATIO_D2D` (from the same N points, from all points) and each
    of :data:`RATIO_AXES` (the error norm; the horizontal x-y error), :func:`voxbench.evaluation.bootstrap_rms_ratio`
    of the two estimators' errors ``x - t_true``, plus their RMS (m) as ``rms_d2d_m`` and
    ``rms_pointnet_m``. A ratio above 1 means the PointNet is the more accurate.
    Returns {(D2D estimator, axes): dict}.
    """
    e_net = preds["pointnet"].translation - truth["t_true"]
    out = {}
    for d2d_name in RATIO_D2D:
        e_d2d = preds[d2d_name].translation - truth["t_true"]
        for axes, cols in RATIO_AXES.items():
            r = ev.bootstrap_rms_ratio(e_d2d[:, cols], e_net[:, cols], truth["class_id"], rng, n_resamples=n_resamples)
            r["rms_d2d_m"] = float(np.sqrt(np.mean(np.sum(e_d2d[:, cols] ** 2, axis=1))))
            r["rms_pointnet_m"] = float(np.sqrt(np.mean(np.sum(e_net[:, cols] ** 2, axis=1))))
            out[(d2d_name, axes)] = r
    return out


def _ratio_items(r: DatasetResults):
    """The ((D2D estimator, axes), ratio dict) pairs of a dataset's results (none when only a note)."""
    return [(k, v) for k, v in r.ratios.items() if k != "note"]


def score_dataset(name: str, path: Path, *, quick: bool, checkpoints: Path, train_missing: bool | None = None,
                  allow_untrained: bool = False, progress: bool = True) -> DatasetResults:
    """Predict the test split with every baseline and compute the tables' metrics.

    checkpoints, train_missing (default: ``quick``), allow_untrained: how the PointNet is found
    (see :func:`trained_pointnet`)."""
    train_missing = quick if train_missing is None else train_missing
    with open_dataset(path) as ds:
        test = ds["test"]
        truth = _truth(test)
        res = DatasetResults(name, ds.metadata["dataset_id"], ds.content_hash, len(test), float(truth["bias_label"].mean()),
                             family=str(ds.metadata.get("family", "")))
        preds: dict[str, Prediction] = {}
        preds["mean_d2d"] = predict_split(load(BASELINES / "mean_d2d"), test)
        preds["mean_d2d_sampled"] = predict_split(load(BASELINES / "mean_d2d", source="d2d_sampled"), test)
        prior = load(BASELINES / "prior")
        prior.fit(ds["train"], seed=0)
        preds["prior"] = predict_split(prior, test)
        pointnet, res.provenance["pointnet"] = trained_pointnet(
            ds, checkpoints=checkpoints, train_missing=train_missing, allow_untrained=allow_untrained, quick=quick,
            progress=progress)
        preds["pointnet"] = predict_split(pointnet, test)
        hybrid = hybrid_from(pointnet, ds)
        res.provenance["hybrid_filter"] = f"threshold {hybrid.threshold_m:.3f} m picked for {hybrid.target_fpr:.0%} false alarms on val"
        preds["hybrid_filter"] = Prediction(translation=None, bias_score=predict_split(hybrid, test).bias_score)
        oracle = _baseline_module("oracle").Oracle.from_split(test)
        preds["oracle"] = predict_split(oracle, test)
        if name in SCENES or base_name(name) in SCENES or res.family == "kitti":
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
        if res.family in FINDINGS:  # the object datasets: the paper's D2D / DNN ratio, with an interval over classes
            try:
                res.ratios = class_ratios(preds, truth, np.random.default_rng(BOOTSTRAP_SEED))
            except ValueError as exc:  # e.g. a test split of one class
                res.ratios = {"note": str(exc)}
        meta = test.to_dataframe()
        res.by_cause = ev.group_metrics(meta, preds["pointnet"].translation, truth["t_true"], truth["U"], truth["L"],
                                        bias_score=preds["hybrid_filter"].bias_score, bias_label=truth["bias_label"])
        res.arrays = {"truth": truth, "preds": preds, "hybrid": hybrid}
        if "sigma2" in preds:  # a scene: its tasks for the plot of flagged voxels (Table II runs on scans)
            res.arrays["test_batch"] = test.batch(np.arange(len(test)))
    return res


# --------------------------------------------------------------------------------------
# Table II: the scan-level benchmark on regenerated scan pairs
# --------------------------------------------------------------------------------------


@dataclass
class ScanTableResults:
    """Table II of one scene recipe (:mod:`voxbench.scan_table`).

    name: dataset name (``forest-mini``); dataset_id, content_hash: the stored dataset the pairs were
    checked against; compensation: the recipe's mode; frames: :func:`~voxbench.scan_table.run_scan_table`'s
    rows; summary: :func:`~voxbench.scan_table.summarize` of them; dnn: where the DNN filter's network
    came from (empty when no DNN row); control: the static control recipe.
    """

    name: str
    dataset_id: str
    content_hash: str
    compensation: str
    frames: pd.DataFrame
    summary: pd.DataFrame
    dnn: str = ""
    control: bool = False
    dataset_path: Path | None = None


def score_scan_table(recipe_path: Path, dataset_path: Path, *, hybrid=None, dnn: str = "", max_frames: int | None = None,
                     control: bool = False, progress: bool = True) -> ScanTableResults:
    """Table II on one scene recipe's test pairs: D2D with no rejection, 2-sigma, 2-sigma + DNN (given the
    ``hybrid`` filter of the dataset's PointNet) and the oracle, beside the peers of
    :data:`voxbench.scan_table.PEERS` (a peer not installed is listed, not run), the pairs regenerated
    from the recipe and checked against ``dataset_path``; ``max_frames`` caps the frames (the first ones)."""
    from voxbench import scan_table
    from voxbench.peers import available
    from voxbench.recipes import load_recipe

    recipe = load_recipe(recipe_path)
    filters = scan_table.standard_filters(hybrid, bias_threshold_m=recipe.dataset.bias_threshold_m)
    df = scan_table.run_scan_table(recipe, "test", filters=filters, peers=scan_table.PEERS, max_frames=max_frames,
                                   dataset=dataset_path, progress=progress)
    if available("kiss-icp"):  # KISS-ICP's own pipeline on the pairs exported in the KITTI layout
        attrs = df.attrs
        df = pd.concat([df, scan_table.scene_kiss_pipeline_rows(recipe, "test", max_frames=max_frames,
                                                                dataset=dataset_path)], ignore_index=True)
        df.attrs = attrs
    with open_dataset(dataset_path) as ds:
        dataset_id, content_hash = ds.metadata["dataset_id"], ds.content_hash
    return ScanTableResults(recipe.dataset.name, dataset_id, content_hash, recipe.scene.compensation, df,
                            scan_table.summarize(df, seed=BOOTSTRAP_SEED), dnn=dnn if hybrid is not None else "",
                            control=control)


# --------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------


def _cm(v) -> float:
    return round(100 * float(v), 2)


def results_frame(results: list[DatasetResults], submissions: list[dict],
                  scan_results: list[ScanTableResults] = ()) -> pd.DataFrame:
    """One tidy row per (dataset, estimator, metric): the content of results.csv.

    Translation metrics include ``rms_full_xy_m`` (horizontal) and ``rms_full_{x,y,z}_m``; the object
    datasets' D2D / PointNet ratios are rows of kind ``class_bootstrap`` (estimator
    ``"<D2D estimator> / pointnet"``, metric ``rms_ratio_norm`` / ``rms_ratio_horizontal``) whose
    ``ci_low`` and ``ci_high`` columns hold the 95 % class-bootstrap interval (empty elsewhere).
    Table II rows are of kind ``scan_table`` (estimator: the method, e.g. ``D2D 2-sigma`` or
    ``small_gicp-gicp``; metrics of :data:`voxbench.scan_table.SUMMARY_STATISTICS` with their
    95 % frame-bootstrap interval, and ``frames``)."""
    from voxbench.scan_table import SUMMARY_STATISTICS

    rows = []
    for sr in scan_results:
        for _, m in sr.summary[sr.summary["frames"] > 0].iterrows():
            common = {"dataset": sr.name, "dataset_id": sr.dataset_id, "content_hash": sr.content_hash,
                      "kind": "scan_table", "estimator": m["method"]}
            rows.append({**common, "metric": "frames", "value": float(m["frames"])})
            for metric, _, _ in SUMMARY_STATISTICS:
                if np.isfinite(m[metric]):
                    rows.append({**common, "metric": metric, "value": float(m[metric]),
                                 "ci_low": float(m[f"{metric}_low"]), "ci_high": float(m[f"{metric}_high"])})
    for r in results:
        for kind, table in (("translation", r.translation), ("detection", r.detection)):
            for est, metrics in table.items():
                for metric, value in metrics.items():
                    if isinstance(value, (int, float, np.floating, np.integer)):
                        rows.append({"dataset": r.name, "dataset_id": r.dataset_id, "content_hash": r.content_hash,
                                     "kind": kind, "estimator": est, "metric": metric, "value": float(value)})
        for (d2d_name, axes), m in _ratio_items(r):
            rows.append({"dataset": r.name, "dataset_id": r.dataset_id, "content_hash": r.content_hash,
                         "kind": "class_bootstrap", "estimator": f"{d2d_name} / pointnet", "metric": f"rms_ratio_{axes}",
                         "value": m["ratio"], "ci_low": m["low"], "ci_high": m["high"]})
    for s in submissions:
        if s.get("metrics"):
            for metric, value in s["metrics"].items():
                if isinstance(value, (int, float)):
                    rows.append({"dataset": s["dataset"], "dataset_id": s["dataset_id"], "content_hash": s["content_hash"],
                                 "kind": "submission", "estimator": s["name"], "metric": metric, "value": float(value)})
    return pd.DataFrame(rows, columns=["dataset", "dataset_id", "content_hash", "kind", "estimator", "metric", "value",
                                       "ci_low", "ci_high"])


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


# Table I's columns: (header, metric key of voxbench.evaluation.translation_metrics)
TABLE_I_COLUMNS = (("RMS norm", "rms_full_m"), ("RMS horizontal (x, y)", "rms_full_xy_m"), ("RMS x", "rms_full_x_m"),
                   ("RMS y", "rms_full_y_m"), ("RMS z", "rms_full_z_m"), ("RMS compact", "rms_compact_m"))


def table_i_axes(results: list[DatasetResults], submissions: list[dict]) -> pd.DataFrame:
    """Table I per dataset and estimator (cm): RMS of the error norm, horizontal (x, y), per axis, compact."""
    rows = []
    for r in results:
        entries = [(est, r.translation[est]) for est in TRANSLATION_ROWS if est in r.translation]
        entries += [(s["name"], s["metrics"]) for s in submissions
                    if s.get("metrics") and s["dataset"] == r.name and "rms_full_m" in s["metrics"]]
        entries += [("oracle", r.translation["oracle"])] if "oracle" in r.translation else []
        for est, m in entries:
            rows.append({"dataset": r.name, "estimator": f"{est} (not ranked)" if est == "oracle" else est,
                         **{head: _cm(m[key]) if key in m else np.nan for head, key in TABLE_I_COLUMNS}})
    return pd.DataFrame(rows)


def ratio_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """The D2D / PointNet RMS ratios of the object datasets with their 95 % class-bootstrap intervals."""
    rows = []
    for r in results:
        if "note" in r.ratios:
            rows.append({"dataset": r.name, "D2D": "-", "axes": "-", "note": r.ratios["note"]})
        for (d2d_name, axes), m in _ratio_items(r):
            rows.append({"dataset": r.name, "D2D": RATIO_D2D[d2d_name], "axes": axes,
                         "D2D RMS (cm)": _cm(m["rms_d2d_m"]), "PointNet RMS (cm)": _cm(m["rms_pointnet_m"]),
                         "D2D / PointNet": round(m["ratio"], 2),
                         f"{m['confidence']:.0%} interval": f"{m['low']:.2f} - {m['high']:.2f}",
                         "classes": m["n_groups"]})
    return pd.DataFrame(rows)


def _verdict(holds: bool) -> str:
    return "**holds**" if holds else "**does not hold**"


def finding_sentences(results: list[DatasetResults]) -> list[str]:
    """One sentence per object dataset: whether the paper's finding (a) or (b) holds here, from its ratios.

    Each ratio RMS(D2D) / RMS(PointNet) is judged by its class-bootstrap interval (:data:`FINDINGS`):
    with D2D from the same N points (the paper's comparison) and from all points, on the error norm
    and on the horizontal error.
    """
    out = []
    for r in results:
        if r.family not in FINDINGS or not r.ratios:
            continue
        letter, claim, paper_key, holds = FINDINGS[r.family]
        dnn, d2d = PAPER_TABLE_I[paper_key]
        head = f"Finding ({letter}), {claim} (paper: DNN {dnn} vs D2D {d2d} cm, D2D / DNN {d2d / dnn:.2f})"
        if "note" in r.ratios:
            out.append(f"{head}: cannot be judged on {r.name}: {r.ratios['note']}.")
            continue
        parts = []
        for d2d_name, label in RATIO_D2D.items():
            verdicts = []
            for axes in RATIO_AXES:
                m = r.ratios[(d2d_name, axes)]
                verdicts.append(f"{m['ratio']:.2f} ({m['confidence']:.0%} interval {m['low']:.2f} - {m['high']:.2f}) "
                                f"on the {axes} error: {_verdict(holds(m['low'], m['high']))}")
            parts.append(f"with {label}, D2D / PointNet RMS is " + "; ".join(verdicts))
        out.append(f"{head}, on {r.name} ({r.ratios[next(iter(r.ratios))]['n_groups']} classes): " + "; ".join(parts)
                   + f". It holds when {FINDING_RULES[letter]}.")
    return out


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
                         "threshold@5%FA": round(m["threshold_at_fa_0.05"], 3),
                         "missed@5%FA": round(m["missed_detection_at_fa_0.05"], 3)})
    return pd.DataFrame(rows)


CAUSE_GROUPINGS = ("all", "range_band_m", "moving_share>0", "overlap<0.8", "foliage_share>0.5")


def cause_rows(results: list[DatasetResults], groupings=CAUSE_GROUPINGS) -> pd.DataFrame:
    """The hybrid filter's AUC and the PointNet's compact RMS per cause group (classes: see by_group.csv)."""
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
    df = df[df["grouping"].isin(groupings)].copy()
    df["biased_share"] = df["n_biased"] / df["n"]
    keep = [c for c in ("dataset", "grouping", "level", "n", "biased_share", "auc", "rms_compact_m") if c in df]
    df = df[keep]
    if "rms_compact_m" in df:
        df["rms_compact_m"] = (100 * df["rms_compact_m"]).round(2)
        df = df.rename(columns={"rms_compact_m": "PointNet RMS compact (cm)"})
    return df.round(3)


def _interval(m, key: str, scale: float = 1.0, digits: int = 2) -> str:
    """``value (low - high)`` of a summary row's statistic, times ``scale``; ``-`` when not measured."""
    if not np.isfinite(m.get(key, np.nan)):
        return "-"
    return f"{scale * m[key]:.{digits}f} ({scale * m[key + '_low']:.{digits}f} - {scale * m[key + '_high']:.{digits}f})"


def _whole(v) -> str:
    return f"{v:.0f}" if np.isfinite(v) else "-"


def table_ii(scan_results: list[ScanTableResults]) -> pd.DataFrame:
    """Table II per scene and method: RMS forward (cm) with its 95 % frame-bootstrap interval, RMS translation
    (cm) and rotation (mrad), median ms per pair (one thread), voxels kept and rejected, failures, and the
    mean NEES of ICET's and of the sandwich covariance with their intervals (D2D rows only)."""
    rows = []
    for sr in scan_results:
        for _, m in sr.summary[sr.summary["frames"] > 0].iterrows():
            rows.append({"scene": sr.name, "method": m["method"], "frames": int(m["frames"]),
                         "RMS forward (cm)": _interval(m, "rms_forward_m", 100),
                         "RMS translation (cm)": round(100 * m["rms_translation_m"], 2),
                         "RMS rotation (mrad)": round(1000 * m["rms_rotation_rad"], 2),
                         "median ms": _whole(m["median_ms"]),
                         "voxels kept": _whole(m["mean_voxels"]), "rejected": _whole(m["mean_rejected"]),
                         "failures": int(m["failures"]),
                         "mean NEES, ICET": _interval(m, "mean_nees_icet", digits=1),
                         "mean NEES, sandwich": _interval(m, "mean_nees_sandwich", digits=1)})
    return pd.DataFrame(rows)


def missing_peer_lines(scan_results: list[ScanTableResults]) -> list[str]:
    """One line per peer method left out because its package is not installed (its install message)."""
    notes = {}
    for sr in scan_results:
        for _, m in sr.summary[sr.summary["note"].fillna("") != ""].iterrows():
            notes.setdefault(m["method"], m["note"])
    return [f"- `{method}` is not in the table: {note}" for method, note in notes.items()]


def _honest(value: float) -> bool:
    return bool(HONEST_NEES[0] <= value <= HONEST_NEES[1])


def control_sentences(scan_results: list[ScanTableResults]) -> list[str]:
    """What the control says about the covariances: the oracle row's mean NEES of each, against :data:`HONEST_NEES`."""
    from voxbench.scan_table import D2D_NONE, D2D_ORACLE

    out = []
    for sr in scan_results:
        if not sr.control:
            continue
        by = sr.summary.set_index("method")
        if D2D_ORACLE not in by.index:
            out.append(f"The control `{sr.name}` has no oracle row.")
            continue
        m = by.loc[D2D_ORACLE]
        verdicts = []
        for key, label in (("mean_nees_icet", "ICET's covariance"), ("mean_nees_sandwich", "the sandwich covariance")):
            verdicts.append(f"{label} {_interval(m, key, digits=1)}: "
                            + ("**honest**" if np.isfinite(m[key]) and _honest(m[key]) else "**not honest**"))
        none = by.loc[D2D_NONE] if D2D_NONE in by.index else None
        tail = ""
        if none is not None:
            tail = (f" With no rejection: ICET {_interval(none, 'mean_nees_icet', digits=1)}, sandwich "
                    f"{_interval(none, 'mean_nees_sandwich', digits=1)}.")
        out.append(f"**Control** (`{sr.dataset_id}`, a static scene, `{sr.compensation}` compensation, {int(m['nees_frames'])} "
                   f"frames): mean NEES of the oracle row, 6 degrees of freedom (mean rank {m['mean_dof']:.1f}; "
                   f"a covariance is called honest when its mean is in {HONEST_NEES[0]:g} - {HONEST_NEES[1]:g}): "
                   + "; ".join(verdicts) + "." + tail)
    return out


def peer_comparison_sentences(scan_results: list[ScanTableResults]) -> list[str]:
    """Per scene: D2D with no rejection and its best filtered row against small_gicp GICP (RMS forward, cm),
    and the paper's Table II figures for the scene it stands for."""
    from voxbench.scan_table import D2D_NONE, FILTERED_ROWS

    out = []
    for sr in scan_results:
        by = sr.summary[sr.summary["frames"] > 0].set_index("method")["rms_forward_m"]
        if D2D_NONE not in by or "small_gicp-gicp" not in by:
            continue
        gicp = by["small_gicp-gicp"]
        filtered = {k: by[k] for k in FILTERED_ROWS if k in by}
        best = min(filtered, key=filtered.get) if filtered else None
        text = (f"`{sr.name}`: D2D with no rejection {100 * by[D2D_NONE]:.2f} cm RMS forward, "
                f"{by[D2D_NONE] / gicp:.2f}x small_gicp GICP's {100 * gicp:.2f} cm")
        if best is not None:
            text += f"; the best filtered row ({best}) {100 * filtered[best]:.2f} cm, {filtered[best] / gicp:.2f}x GICP's"
            if filtered[best] > gicp:
                text += " (above GICP: why, measured, in [docs/registration.md](../docs/registration.md))"
        paper = PAPER_TABLE_II.get(base_name(sr.name))
        if paper is not None:
            text += f" (paper, KITTI: {paper[0]} cm with no rejection, {paper[1]} with 2-sigma, {paper[2]} with 2-sigma + DNN)"
        out.append(text + ".")
    return out


def _md(df: pd.DataFrame, index: bool = False) -> str:
    if not len(df):
        return "(none)"
    return df.to_markdown(index=index, floatfmt=".2f").replace(" nan ", "  -  ")


# --------------------------------------------------------------------------------------
# submissions: predictions in, metrics recomputed
# --------------------------------------------------------------------------------------


def _parameter_count(est) -> int | None:
    for obj in (est, getattr(est, "model", None), getattr(est, "pointnet", None), getattr(getattr(est, "pointnet", None), "model", None)):
        if obj is not None and hasattr(obj, "parameters") and callable(obj.parameters):
            try:
                return int(sum(p.numel() for p in obj.parameters()))
            except TypeError:
                continue
    return None


def evaluate_submission(spec: str, data: str | Path, *, split: str = "test", out: str | Path | None = None,
                        allow_untrained: bool = False) -> dict:
    """Predict ``split`` of a dataset with an estimator and write a submission folder.

    The estimator is loaded for the dataset (``load(spec, dataset=ds)``): a baseline folder picks
    the checkpoint whose card names the dataset's id and content hash, and an estimator left
    untrained is refused (:class:`~voxbench.estimators.CheckpointNotFound` naming the ``voxbench
    train`` command, or :class:`~voxbench.estimators.UntrainedEstimator`) unless ``allow_untrained``.
    Writes ``predictions.npz`` (translation (B, 3) and/or bias_score (B,)) and ``record.json``
    (voxbench version, dataset id and content hash, estimator spec, the checkpoint card used,
    whether the weights were untrained, parameter count, the command, and the metrics as computed
    now). Returns the record.
    """
    with open_dataset(data) as ds:
        if split not in ds.splits:
            raise ValueError(f"{ds.path}: no split {split!r}; splits: {ds.splits}")
        if len(ds[split]) == 0:
            raise ValueError(f"split {split} of dataset {ds.metadata['dataset_id']} has no tasks ({ds.path})")
        est = load(spec, dataset=ds, allow_untrained=allow_untrained)
        name = getattr(est, "name", None) or Path(str(spec)).name
        pred = predict_split_checked(est, ds[split], progress=True,
                                     where=f"split {split} of dataset {ds.metadata['dataset_id']}")
        metrics = _score_predictions(pred, ds[split])
        dataset_id, content_hash, dataset_name = ds.metadata["dataset_id"], ds.content_hash, ds.metadata["dataset_id"].split("/")[1].rsplit("-v", 1)[0]
    folder = Path(out) if out is not None else ROOT / "leaderboard" / "submissions" / f"{name}-{dataset_name}"
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in (("translation", pred.translation), ("bias_score", pred.bias_score)) if v is not None}
    np.savez_compressed(folder / "predictions.npz", **arrays)
    record = {
        "name": name, "estimator": str(spec), "voxbench_version": voxbench.__version__,
        "dataset_id": dataset_id, "dataset": dataset_name, "content_hash": content_hash, "split": split,
        "seed": getattr(est, "seed", None), "parameters": _parameter_count(est),
        "checkpoint": _checkpoint_of(est), "untrained": getattr(est, "trained", True) is False,
        "command": " ".join(shlex.quote(a) for a in ["voxbench", *sys.argv[1:]]) if sys.argv and "voxbench" in sys.argv[0] else None,
        "metrics": metrics,
    }
    (folder / "record.json").write_text(json.dumps(record, indent=2, default=float) + "\n")
    print(f"wrote {folder}")
    return record


def _checkpoint_of(est) -> str | None:
    """The card of the checkpoint an estimator (or the network it wraps) was loaded from, if any."""
    for obj in (est, getattr(est, "pointnet", None)):
        path = getattr(obj, "checkpoint", None)
        if path is not None:
            return _shown(path)
    return None


def _score_predictions(pred: Prediction, split) -> dict:
    truth = _truth(split)
    out = {}
    if pred.translation is not None:
        out.update(ev.Evaluator("translation").eval({"translation": pred.translation, **truth}))
    if pred.bias_score is not None:
        try:
            out.update(ev.Evaluator("detection").eval({"bias_score": pred.bias_score, "bias_label": truth["bias_label"]}))
        except ValueError:
            pass
    return out


#: What a submission's predictions.npz may hold: array name -> shape after the row axis.
SUBMISSION_ARRAYS = {"translation": (3,), "bias_score": ()}
RECORD_KEYS = ("name", "dataset_id", "content_hash", "split")


def parse_submission_record(text: str, where: str) -> dict:
    """A submission's ``record.json`` text -> its record (a dict); :class:`SubmissionError` naming ``where`` if not.

    The record must be a JSON object whose ``name``, ``dataset_id`` (``voxbench/<name>-v<N>``),
    ``content_hash`` and ``split`` are strings (the split is checked against the dataset when rescored).
    """
    try:
        record = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise SubmissionError(f"{where}: record.json is not valid JSON ({exc})") from None
    if not isinstance(record, dict):
        raise SubmissionError(f"{where}: record.json holds a JSON {type(record).__name__}, expected an object")
    for key in RECORD_KEYS:
        if key not in record:
            raise SubmissionError(f"{where}: record.json has no {key!r}")
        if not isinstance(record[key], str):
            raise SubmissionError(f"{where}: record.json {key!r} must be a string, got {record[key]!r:.80}")
    if "/" not in record["dataset_id"] or "-v" not in record["dataset_id"]:
        raise SubmissionError(f"{where}: record.json dataset_id {record['dataset_id']!r:.80} is not voxbench/<name>-v<N>")
    return record


def read_submission_arrays(path: Path, n_rows: int, where: str) -> dict[str, np.ndarray]:
    """The arrays of a submission's ``predictions.npz``, checked before anything is decompressed.

    Each member's ``.npy`` header (``numpy.lib.format``) is read from the zip first: only
    ``translation`` ((n_rows, 3)) and ``bias_score`` ((n_rows,)) of a real numeric dtype are
    accepted, so a small file that would decompress to a huge array is refused by its header.
    Then the arrays are loaded (no pickles) and their values checked
    (:func:`voxbench.estimators.value_problem`). Returns {name: float64 array}; raises
    :class:`SubmissionError` naming ``where`` and the member.
    """
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            members = zf.infolist()
            names = [m.filename for m in members]
            extra = sorted(n for n in names if n.removesuffix(".npy") not in SUBMISSION_ARRAYS)
            if extra:
                raise SubmissionError(f"{where}: predictions.npz holds {extra}, only {list(SUBMISSION_ARRAYS)} are scored")
            if not names:
                raise SubmissionError(f"{where}: predictions.npz holds neither translation nor bias_score")
            for member in members:
                key = member.filename.removesuffix(".npy")
                with zf.open(member) as fh:
                    version = np.lib.format.read_magic(fh)
                    read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = read_header(fh)
                want = (n_rows, *SUBMISSION_ARRAYS[key])
                if tuple(shape) != want:
                    rows = f"{shape[0]} rows" if len(shape) else "a 0-d array"
                    raise SubmissionError(f"{where}: {key} has shape {tuple(shape)} ({rows}), expected {want}: "
                                          f"the split has {n_rows} tasks")
                if dtype.hasobject or dtype.kind not in "fiu":
                    raise SubmissionError(f"{where}: {key} has dtype {dtype}, expected real numbers")
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: np.asarray(npz[k], dtype=np.float64) for k in npz.files}
    except SubmissionError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise SubmissionError(f"{where}: predictions.npz unreadable ({type(exc).__name__}: {exc})") from None
    for key, value in arrays.items():
        problem = value_problem(key, value)
        if problem:
            raise SubmissionError(f"{where}: {key} {problem}")
    return arrays


def rescore_submission(folder: Path, datasets: dict[str, Path]) -> dict:
    """Re-score one submission from its predictions; raises :class:`SubmissionError` saying why not."""
    record_path = folder / "record.json"
    if not record_path.is_file():
        raise SubmissionError(f"{folder.name}: no record.json")
    try:
        text = record_path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SubmissionError(f"{folder.name}: record.json unreadable ({exc})") from None
    record = parse_submission_record(text, folder.name)
    name = record["dataset_id"].split("/")[-1].rsplit("-v", 1)[0]
    if name not in datasets:
        raise SubmissionError(f"{folder.name}: dataset {record['dataset_id']} is not in this leaderboard run ({sorted(datasets)})")
    with open_dataset(datasets[name]) as ds:
        if ds.content_hash != record["content_hash"]:
            raise SubmissionError(f"{folder.name}: made on content hash {record['content_hash'][:12]}, "
                                  f"but {record['dataset_id']} here is {ds.content_hash[:12]}")
        if record["split"] not in ds.splits:
            raise SubmissionError(f"{folder.name}: {record['dataset_id']} has no split {record['split']!r} ({list(ds.splits)})")
        split = ds[record["split"]]
        arrays = read_submission_arrays(folder / "predictions.npz", len(split), folder.name)
        try:
            pred = Prediction(translation=arrays.get("translation"), bias_score=arrays.get("bias_score"))
        except (ValueError, TypeError) as exc:
            raise SubmissionError(f"{folder.name}: {exc}") from None
        metrics = _score_predictions(pred, split)
    return {**record, "dataset": name, "metrics": metrics, "reported": record.get("metrics")}


def rescore_submissions(root: Path, datasets: dict[str, Path]) -> tuple[list[dict], list[str]]:
    """Every submission folder under ``root``: (accepted records with recomputed metrics, rejection reasons).

    A submission that cannot be scored, for whatever reason, is rejected with its reason (the
    folder's name first); the others are scored: one bad submission never stops the run.
    """
    accepted, rejected = [], []
    if not root.is_dir():
        return accepted, rejected
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            accepted.append(rescore_submission(folder, datasets))
        except SubmissionError as exc:
            rejected.append(str(exc))
        except Exception as exc:  # noqa: BLE001 - e.g. a dataset that fails to open: reject, keep going
            rejected.append(f"{folder.name}: {type(exc).__name__}: {exc}")
    return accepted, rejected


def rejected_frame(rejected: list[str]) -> pd.DataFrame:
    """The rejected submissions as rows (``submission``: the folder, ``reason``): ``rejected_submissions.csv``."""
    rows = [dict(zip(("submission", "reason"), (r.split(": ", 1) + [""])[:2])) for r in rejected]
    return pd.DataFrame(rows, columns=["submission", "reason"])


# --------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------


def check_checkpoints(paths: dict[str, Path], checkpoints: Path) -> None:
    """Raise :class:`~voxbench.estimators.CheckpointNotFound` listing every dataset of ``paths``
    ({name: dataset file}) that no PointNet checkpoint names, with the command that trains each."""
    from voxbench.estimators import CheckpointNotFound

    problems = []
    for path in paths.values():
        with open_dataset(path) as ds:
            try:
                trained_pointnet(ds, checkpoints=checkpoints, train_missing=False)
            except CheckpointNotFound as exc:
                problems.append(exc)
    if problems:
        commands = "\n".join(f"  {p.train_command}" for p in problems)
        raise CheckpointNotFound(
            f"{len(problems)} of {len(paths)} datasets have no PointNet checkpoint:\n"
            + "\n".join(f"- {p}" for p in problems)
            + f"\ntrain them with\n{commands}\n(or --allow-untrained to score untrained networks)",
            train_command=problems[0].train_command)


def default_out(quick: bool) -> Path:
    """Where results go: ``leaderboard/`` (committed) or, for ``--quick``, ``leaderboard/quick/`` (not committed)."""
    return ROOT / "leaderboard" / "quick" if quick else ROOT / "leaderboard"


def run_leaderboard(*, quick: bool = False, out: str | Path = "leaderboard", workers: int = 1,
                    datasets: tuple[str, ...] = SUITE, recipe_dir: str | Path = GENERATORS, progress: bool = True,
                    train_missing: bool | None = None, allow_untrained: bool = False,
                    scan_recipes: tuple[str, ...] | None = None, scan_frames: int | None = None,
                    kitti: str | Path | None = None, kitti_sequences: tuple[str, ...] | None = None) -> Path:
    """Generate or reuse the suite's datasets, score every baseline, write ``out/README.md``.

    quick: the ``-mini`` recipes (minutes on 2 cores). recipe_dir: where the recipes are
    (``<name>.toml``, ``<name>-mini.toml``). The PointNet of each dataset is the checkpoint whose card
    names it (``load("baselines/pointnet", dataset=ds)``); when none does, ``train_missing`` (default:
    ``quick``, whose ``-mini`` datasets have no committed checkpoints) trains one here and keeps it in
    ``out/checkpoints/pointnet/<dataset name>/`` for the next run, ``allow_untrained`` scores the
    untrained network, and otherwise the run stops with the ``voxbench train`` command that makes
    it. Table II (:func:`score_scan_table`) runs on the test scan pairs of ``scan_recipes`` (default:
    the scenes of ``datasets`` and the :data:`CONTROL`), at most ``scan_frames`` each (default
    :data:`QUICK_SCAN_FRAMES` for ``quick``, else all); the DNN filter of each is the hybrid filter
    of its dataset's PointNet (the control's: :data:`CONTROL_NETWORK`'s). kitti: a folder in the KITTI
    odometry layout; when given, :func:`run_kitti` adds its dataset (``generators/kitti.toml``, or
    ``kitti-mini.toml`` with ``quick``, test sequences ``kitti_sequences`` if given) to Table I and its
    test pairs to Table II. Returns the README's path.
    """
    start = time.perf_counter()
    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    suffix = "-mini" if quick else ""
    paths = {}
    for base in datasets:
        paths[base + suffix] = ensure_dataset(Path(recipe_dir) / f"{base}{suffix}.toml", workers=workers, progress=progress)
    train_missing = quick if train_missing is None else train_missing
    checkpoints = out / "checkpoints" / "pointnet"
    if not train_missing and not allow_untrained:
        check_checkpoints(paths, checkpoints)  # before any scoring: every missing checkpoint at once
    results = []
    for name, path in paths.items():
        if progress:
            print(f"scoring {name} ...", flush=True)
        results.append(score_dataset(name, path, quick=quick, checkpoints=checkpoints,
                                     train_missing=train_missing, allow_untrained=allow_untrained, progress=progress))
    scan_results = run_scan_tables(results, datasets if scan_recipes is None else None, scan_recipes, suffix=suffix,
                                   recipe_dir=Path(recipe_dir), paths=paths, workers=workers, progress=progress,
                                   max_frames=(QUICK_SCAN_FRAMES if quick else None) if scan_frames is None else scan_frames)
    if kitti is not None:
        kitti_result, kitti_scans = run_kitti(kitti, out, quick=quick, sequences=kitti_sequences, checkpoints=checkpoints,
                                              train_missing=train_missing, allow_untrained=allow_untrained,
                                              recipe_dir=Path(recipe_dir), workers=workers, progress=progress,
                                              max_frames=(QUICK_SCAN_FRAMES if quick else None) if scan_frames is None else scan_frames)
        results.append(kitti_result)
        scan_results.append(kitti_scans)
        paths[kitti_result.name] = kitti_scans.dataset_path
    if scan_results:
        pd.concat([sr.frames for sr in scan_results], ignore_index=True).to_csv(out / "scan_table.csv", index=False)
    submissions, rejected = rescore_submissions(out / "submissions", paths)
    results_frame(results, submissions, scan_results).to_csv(out / "results.csv", index=False)
    rejected_frame(rejected).to_csv(out / "rejected_submissions.csv", index=False)
    groups = [r.by_cause.assign(dataset=r.name) for r in results if r.by_cause is not None]
    if groups:
        pd.concat(groups, ignore_index=True).to_csv(out / "by_group.csv", index=False)
    plots = {
        "ROC curves of the bias detectors": roc_curves_path(results, out),
        "Monitor statistic against the true D2D error (paper Fig. 5)": _plot(out, "monitor-vs-error.png", "monitor_vs_error", results),
        "Per-voxel compact error histograms": _plot(out, "error-histograms.png", "error_histograms", results),
    }
    for r in results:
        if "test_batch" in r.arrays:
            plots[f"{r.name}: voxels flagged by 2-sigma and by the DNN (paper Fig. 7)"] = _plot(out, f"flagged-{r.name}.png", "flagged_voxels", r)
    if scan_results:
        from voxbench.scan_table import plot_summary

        plots["Table II analog: RMS forward error per method, with 95% intervals over frames"] = plot_summary(
            pd.concat([sr.summary for sr in scan_results], ignore_index=True), out / "plots" / "scan-table.png")
    readme = write_readme(out, results, submissions, rejected, plots, quick=quick, seconds=time.perf_counter() - start,
                          scan_results=scan_results, scan_frames=scan_frames)
    return readme


def run_scan_tables(results: list[DatasetResults], datasets: tuple[str, ...] | None, scan_recipes: tuple[str, ...] | None,
                    *, suffix: str, recipe_dir: Path, paths: dict, workers: int = 1, progress: bool = True,
                    max_frames: int | None = None) -> list[ScanTableResults]:
    """Table II of each scene recipe: ``scan_recipes`` by base name, or (when None) the scenes of ``datasets``
    and the :data:`CONTROL`. A recipe's dataset is the one scored above (``paths``) or generated here;
    its DNN filter is the hybrid filter scored on its dataset (the control's: that of :data:`CONTROL_NETWORK`),
    none when that dataset was not scored."""
    if scan_recipes is None:
        scan_recipes = (*[d for d in datasets if d in SCENES], CONTROL)
    scored = {base_name(r.name): r for r in results}
    out = []
    for base in scan_recipes:
        recipe_path = recipe_dir / f"{base}{suffix}.toml"
        path = paths.get(base + suffix) or ensure_dataset(recipe_path, workers=workers, progress=progress)
        source = scored.get(CONTROL_NETWORK.get(base, base))
        hybrid = source.arrays.get("hybrid") if source is not None else None
        dnn = ""
        if hybrid is not None:
            dnn = (f"the hybrid filter of {source.dataset_id}'s PointNet ({source.provenance.get('pointnet', '')}; "
                   f"{source.provenance.get('hybrid_filter', '')})")
        if progress:
            print(f"Table II on {base}{suffix} ...", flush=True)
        out.append(score_scan_table(recipe_path, path, hybrid=hybrid, dnn=dnn, max_frames=max_frames,
                                    control=base == CONTROL, progress=progress))
    return out


KITTI_RECIPE = "kitti"  # generators/kitti.toml (kitti-mini.toml with --quick)
KITTI_URL = "https://www.cvlibs.net/datasets/kitti/eval_odometry.php"
SEMANTIC_KITTI_URL = "https://www.semantic-kitti.org/dataset.html"


def kitti_recipe(folder: str | Path, out: Path, *, quick: bool, sequences: tuple[str, ...] | None = None,
                 recipe_dir: Path = GENERATORS) -> Path:
    """``generators/kitti.toml`` (``kitti-mini.toml`` with ``quick``) reading ``folder``, written to ``out/<name>.toml``.

    sequences: the test split's sequences instead of the recipe's (its test size: the recipe's pairs
    per sequence times their number). Raises :class:`voxbench.kitti.KittiFormatError` naming what is
    missing when ``folder`` is not in the KITTI odometry layout.
    """
    import json
    import re

    from voxbench.kitti import KittiFormatError, sequence_id
    from voxbench.recipes import load_recipe

    folder = Path(folder).expanduser().resolve()
    if not (folder / "sequences").is_dir():
        raise KittiFormatError(f"{folder}: no sequences/ folder: not a KITTI odometry layout; download KITTI odometry "
                               f"(velodyne laser data and ground-truth poses) from {KITTI_URL} and unpack both here")
    template = Path(recipe_dir) / f"{KITTI_RECIPE}{'-mini' if quick else ''}.toml"
    text = re.sub(r'(?m)^path = "[^"]*"', f"path = {json.dumps(str(folder))}", template.read_text())
    if sequences:
        fps = load_recipe(template).source.frames_per_sequence
        ids = ", ".join(f'"{sequence_id(q)}"' for q in sequences)
        text = re.sub(r"(?m)^sequences = \[[^\]]*\]", f"sequences = [{ids}]", text)
        text = re.sub(r"(?m)^test = \d+", f"test = {fps * len(sequences)}", text)
    path = Path(out) / template.name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    load_recipe(path)  # checked before any work
    return path


def score_kitti_scan_table(recipe_path: Path, dataset_path: Path, *, hybrid=None, dnn: str = "",
                           max_frames: int | None = None, progress: bool = True) -> ScanTableResults:
    """Table II on a kitti-family recipe's test pairs (:func:`voxbench.scan_table.run_kitti_scan_table`): the D2D rows,
    the pair peers and KISS-ICP's own pipeline over each test sequence."""
    from voxbench import scan_table
    from voxbench.recipes import load_recipe

    recipe = load_recipe(recipe_path)
    filters = scan_table.standard_filters(hybrid, bias_threshold_m=recipe.dataset.bias_threshold_m)
    df = scan_table.run_kitti_scan_table(recipe, "test", filters=filters, max_frames=max_frames, progress=progress)
    with open_dataset(dataset_path) as ds:
        dataset_id, content_hash = ds.metadata["dataset_id"], ds.content_hash
    return ScanTableResults(recipe.dataset.name, dataset_id, content_hash, "as recorded", df,
                            scan_table.summarize(df, seed=BOOTSTRAP_SEED), dnn=dnn if hybrid is not None else "",
                            dataset_path=Path(dataset_path))


def run_kitti(folder: str | Path, out: Path, *, quick: bool, checkpoints: Path, train_missing: bool,
              allow_untrained: bool = False, sequences: tuple[str, ...] | None = None, recipe_dir: Path = GENERATORS,
              workers: int = 1, progress: bool = True,
              max_frames: int | None = None) -> tuple[DatasetResults, ScanTableResults]:
    """The KITTI rows: the dataset of :func:`kitti_recipe` generated (or reused), scored as Table I's third
    dataset (:func:`score_dataset`), and Table II on its test pairs with its PointNet's hybrid filter
    (:func:`score_kitti_scan_table`, at most ``max_frames`` pairs)."""
    recipe_path = kitti_recipe(folder, out, quick=quick, sequences=sequences, recipe_dir=recipe_dir)
    path = ensure_dataset(recipe_path, workers=workers, progress=progress)
    name = recipe_path.stem
    if progress:
        print(f"scoring {name} ...", flush=True)
    result = score_dataset(name, path, quick=quick, checkpoints=checkpoints, train_missing=train_missing,
                           allow_untrained=allow_untrained, progress=progress)
    hybrid = result.arrays.get("hybrid")
    dnn = (f"the hybrid filter of {result.dataset_id}'s PointNet ({result.provenance.get('pointnet', '')}; "
           f"{result.provenance.get('hybrid_filter', '')})")
    if progress:
        print(f"Table II on {name} ...", flush=True)
    return result, score_kitti_scan_table(recipe_path, path, hybrid=hybrid, dnn=dnn, max_frames=max_frames,
                                          progress=progress)


def kitti_section(results: list[DatasetResults]) -> list[str]:
    """The README's KITTI section: what the KITTI rows are when a run had them, else how to get KITTI and add them."""
    from voxbench.peers import KISS_PIPELINE_ROW

    lines = ["## KITTI (Table I row 3, Table II on real scans)", ""]
    rows = [r for r in results if r.family == "kitti"]
    if rows:
        return lines + [
            f"`{', '.join(r.dataset_id for r in rows)}` was cut from a KITTI odometry folder by the `kitti` recipe family "
            "(`generators/kitti.toml`): the velodyne scans and ground-truth poses (camera-0 poses turned into velodyne "
            "poses by calib.txt's `Tr`), the same voxels, perturbations and labels as the scene recipes; `overlap` and "
            "`sweep_smear_m` need meshes and are not computed, `incidence_rad` comes from local normals, and class, "
            "foliage and moving shares from SemanticKITTI labels when present. It is a column of the Table I tables "
            f"above and a scene of Table II, where `{KISS_PIPELINE_ROW}` is KISS-ICP's own pipeline over each test "
            "sequence (its prediction from the identity, not the pair's `T_init`).", ""]
    return lines + [
        "Not in this run: KITTI cannot be downloaded here. With KITTI odometry's velodyne laser data (80 GB) and "
        f"ground-truth poses from {KITTI_URL} unpacked into one folder `DIR` (`DIR/sequences/00/velodyne/000000.bin`, "
        "`DIR/sequences/00/calib.txt`, `DIR/poses/00.txt`; SemanticKITTI's `labels/` from "
        f"{SEMANTIC_KITTI_URL} optional), `voxbench leaderboard --kitti DIR` generates `voxbench/kitti-v1` from "
        "`generators/kitti.toml` (train 00-07, val 08, test 09-10; `--quick`: `kitti-mini.toml`), trains or loads its "
        "PointNet, and adds a `kitti` column to the Table I tables (the paper's third row) and a `kitti` scene to "
        "Table II (D2D with each voxel filter, the peers, and KISS-ICP's own pipeline on the test sequences); "
        "`--kitti-sequences 09 10` picks the test sequences. Sequences 11-21 have no poses: their tasks cannot be "
        "labelled.", ""]


def roc_curves_path(results, out: Path) -> Path:
    return _plot(out, "roc.png", "roc_curves", results)


def _plot(out: Path, filename: str, function: str, arg) -> Path:
    from voxbench import plots

    path = out / "plots" / filename
    getattr(plots, function)(arg, path)
    return path


def table_ii_section(scan_results: list[ScanTableResults]) -> list[str]:
    """The README's Table II section: how the pairs are made and solved, each recipe's compensation,
    the table (D2D rows beside the peers'), the peers not installed, the control's NEES and the paper's figures."""
    from voxbench.peers import KISS_PIPELINE_ROW
    from voxbench.scan_table import PEERS

    lines = [
        "## Table II analog: scan registration with voxel rejection, beside the peers",
        "",
        "Every row registers the same test scan pairs from the same initial estimate `T_init` (the true pose composed "
        "with the recipe's scan-level perturbation, σ 20 cm across and along, 0.5° of yaw) and is scored against the true "
        "pose: forward (x), translation and rotation error, RMS over frames. The pairs are regenerated from the recipe "
        "(`voxbench.tasks.scan_pair`) and each is checked against the stored dataset (the frames table's poses, the "
        "voxels kept, their counts and means) before it is solved (`voxbench.scan_table`). D2D rows are ICET's solver "
        "re-binning the new scan into the keyframe's voxels at every step (`voxbench.registration.solve_scan_points`), "
        "the voxel filter run once at iteration 7 on the voxels as re-binned there: no rejection, 2-sigma, 2-sigma + DNN "
        "(the hybrid filter around the dataset's PointNet) and the oracle, which rejects the voxels whose D2D estimate is "
        "biased there by more than the dataset's 5 cm threshold, from the truth (an upper bound, not ranked). "
        f"Peers ({', '.join(f'`{p}`' for p in PEERS)}) run with the settings of `voxbench/peers.toml`: small_gicp GICP "
        "and VGICP and KISS-ICP on each pair, and KISS-ICP as an odometry over the sequence (its own prediction, "
        "adaptive threshold and local map, started with the first pair's `T_init` as its motion), scored on its relative "
        "pose over each pair. Times are per pair on one thread (D2D: the keyframe's voxelisation and the solve; peers: "
        "their preprocessing of both scans and the registration). Intervals are 95% percentile bootstraps over frames "
        f"({ev.DEFAULT_BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}, the same frames drawn for every method). "
        "NEES is the 6-dof pose error against ICET's covariance `(H^T W H)^-1` and against the sandwich covariance from "
        "the residuals at convergence; about 6 when the covariance is honest.",
        "",
        f"`{KISS_PIPELINE_ROW}` is KISS-ICP's own pipeline (`kiss_icp.pipeline.OdometryPipeline`, its generic "
        "dataloader) run on the test pairs exported in the KITTI odometry layout (`voxbench export-kitti`), as a user "
        "of KISS-ICP runs it: from its own constant-velocity prediction (the identity for the first pair), not from "
        "`T_init`; a different number from a single-pair registration.",
        "",
    ]
    if not scan_results:
        return lines + ["(no scene recipe in this run)", ""]
    lines += [_md(pd.DataFrame([{"recipe": sr.name, "dataset": sr.dataset_id, "motion compensation": sr.compensation,
                                 "frames": int(sr.frames["frame"].nunique()), "control": "yes" if sr.control else ""}
                                for sr in scan_results])), "",
              _md(table_ii(scan_results)), ""]
    missing = missing_peer_lines(scan_results)
    lines += missing + ([""] if missing else [])
    for sentence in peer_comparison_sentences(scan_results) + control_sentences(scan_results):
        lines += [sentence, ""]
    lines += ["Per-frame rows: `scan_table.csv`.",
              "",
              "Paper (Table II, KITTI, cm of RMS forward error, none / 2-sigma / 2-sigma + DNN): "
              + ", ".join(f"{k} {v}" for k, v in PAPER_TABLE_II.items()) + ".", ""]
    return lines


SWEEPS = ("speed", "foliage")


def sweeps_section(out: Path) -> list[str]:
    """The speed and foliage sweeps (findings (d) and (e)) as ``voxbench sweep`` last wrote them under
    ``out/sweeps/``: their tables (95% bootstrap intervals over frames) and plots; nothing when absent."""
    found = [name for name in SWEEPS if (Path(out) / "sweeps" / f"{name}.md").is_file()]
    if not found:
        return []
    lines = ["## Sweeps: the filters' gain against speed and foliage", "",
             "Written by `voxbench sweep speed` and `voxbench sweep foliage` (`sweeps/`: CSV per frame and per row).", ""]
    for name in found:
        text = (Path(out) / "sweeps" / f"{name}.md").read_text().strip()
        lines += [text.replace("](", "](sweeps/").replace("](sweeps/http", "](http"), ""]
    return lines


def write_readme(out: Path, results, submissions, rejected, plots: dict, *, quick: bool, seconds: float,
                 scan_results: list[ScanTableResults] = (), scan_frames: int | None = None) -> Path:
    """Write the leaderboard's README.md from the results (nothing typed by hand)."""
    command = ("voxbench leaderboard" + (" --quick" if quick else "")
               + (f" --scan-frames {scan_frames}" if scan_frames is not None else ""))
    lines = [
        "# voxbench leaderboard",
        "",
        f"Generated by `{command}` (voxbench {voxbench.__version__}) in {seconds / 60:.1f} min. "
        "Every number below is computed from predictions on the test splits; rebuild with the same command.",
        "",
        "## Datasets",
        "",
        _md(pd.DataFrame([{"dataset": r.dataset_id, "test tasks": r.n_test, "biased": f"{100 * r.biased_share:.1f}%",
                           "content hash": r.content_hash[:16]} for r in results])),
        "",
        "## Table I analog: per-voxel RMS translation error (cm)",
        "",
        "Error `e = x - t_true` (keyframe frame, z up): RMS of its norm, of its horizontal part `(e_x, e_y)`, per axis, "
        "and compact `|L U^T e|` (ambiguous axes masked). `mean_d2d` is the D2D estimate from all of the voxel's points "
        "(what a D2D solver uses: its error is bias), `mean_d2d_sampled` from the N points the learned estimators see "
        "(the paper's D2D); `prior` predicts the training set's mean translation: an estimator that does not beat it, "
        "axis by axis, has learned the motion prior, not geometry.",
        "",
        _md(table_i_axes(results, submissions)),
        "",
        "Compact error `|L U^T (x - t_true)|` by dataset:",
        "",
        _md(table_i(results, submissions, "rms_compact_m"), index=True),
        "",
        f"Paper (Table I, cm, DNN / D2D): uniform {PAPER_TABLE_I['modelnet40-uniform']}, "
        f"shadowed {PAPER_TABLE_I['modelnet40-lidar']}, KITTI {PAPER_TABLE_I['kitti']}.",
        "",
        "### D2D / PointNet on the object datasets, with intervals over object classes",
        "",
        f"RMS(D2D) / RMS(PointNet) over the test tasks (above 1: the PointNet is more accurate); the interval is a "
        f"percentile bootstrap that resamples the object classes (`class_id`) with replacement, "
        f"{ev.DEFAULT_BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED} (`voxbench.evaluation.bootstrap_rms_ratio`).",
        "",
        _md(ratio_rows(results)),
        "",
        *[line for sentence in finding_sentences(results) for line in (sentence, "")],
        "## Bias detection",
        "",
        "A voxel is biased when `|L U^T (d2d_full - t_true)| > 5 cm`. `hybrid_filter` scores the monitor statistic "
        "`|L U^T (x_PointNet - d2d_full)|`; `sigma2` the normalised residual after a preliminary scan solve.",
        "",
        _md(roc_rows(results)),
        "",
        "`threshold@5%FA` is in the detector's own unit (m for the monitor statistic, a z-score for 2-sigma); "
        "`missed@5%FA` is the share of biased voxels kept at that threshold (the paper's Fig. 2 trade-off).",
        "",
        "### By cause (hybrid filter AUC, PointNet compact RMS; per class in `by_group.csv`)",
        "",
        _md(cause_rows(results)),
        "",
        *table_ii_section(scan_results),
        *kitti_section(results),
        *sweeps_section(out),
        "## Provenance of the learned baselines",
        "",
    ]
    for r in results:
        for est, text in r.provenance.items():
            lines.append(f"- {r.name} / {est}: {text}")
    for sr in scan_results:
        if sr.dnn:
            lines.append(f"- {sr.name} / Table II's DNN filter: {sr.dnn}")
    lines += ["", "## Submissions", ""]
    if submissions:
        lines.append(_md(pd.DataFrame([{"name": s["name"], "dataset": s["dataset_id"],
                                        "RMS compact (cm)": _cm(s["metrics"]["rms_compact_m"]) if "rms_compact_m" in s["metrics"] else None,
                                        "AUC": round(s["metrics"]["auc"], 3) if "auc" in s["metrics"] else None,
                                        "parameters": s.get("parameters")} for s in submissions])))
    else:
        lines.append("None yet: `voxbench evaluate --estimator SPEC --data FILE` writes one to `leaderboard/submissions/`.")
    for reason in rejected:
        lines.append(f"- rejected: {reason}")
    lines += ["", "## Plots", ""]
    for title, path in plots.items():
        lines += [f"### {title}", "", f"![{title}](plots/{path.name})", ""]
    readme = out / "README.md"
    readme.write_text("\n".join(lines) + "\n")
    return readme
