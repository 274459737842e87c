"""Scoring one dataset: every baseline of :data:`~voxbench.leaderboard.suite.BASELINE_ROWS` predicts the test split,
and the Table I metrics, ROC, the class-bootstrap ratios and the by-cause groups are computed from the predictions."""

from __future__ import annotations

import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from voxbench import evaluation as ev
from voxbench.d2d import compact
from voxbench.data import open_dataset
from voxbench.data.release import canonical_release, release_path
from voxbench.estimators import Prediction, load, predict_split
from voxbench.leaderboard.cache import cached_translations
from voxbench.leaderboard.suite import (
    BASELINE_ROWS,
    BOOTSTRAP_SEED,
    DETECTOR_ROWS,
    BANDS,
    FINDINGS,
    SEED_DIRS,
    FLOOR,
    floor_of,
    RATIO_AXES,
    RATIO_D2D,
    SCENES,
    _shown,
    base_name,
    default_baselines,
)


def _card_summary(card: dict) -> str:
    if not card:
        return ""
    return (
        f": trained on {card.get('dataset_id')} ({str(card.get('content_hash', ''))[:12]}), "
        f"{card.get('epochs_run')} epochs (best {card.get('best_epoch')}), {card.get('wall_time_s', 0) / 60:.1f} min, "
        f"val compact RMS {100 * card.get('val_rms_compact_m', float('nan')):.2f} cm"
    )


def trained_pointnet(
    ds,
    *,
    checkpoints: Path,
    train_missing: bool,
    allow_untrained: bool = False,
    quick: bool = False,
    seed: int = 0,
    progress: bool = True,
    baselines: str | Path | None = None,
):
    """The PointNet for a dataset, loaded through ``load(baselines/pointnet, dataset=ds)`` (the checkpoint
    whose card names the dataset's id and content hash), searching the folder's own checkpoint folders
    and then ``checkpoints`` (where this leaderboard keeps the networks it trained).

    When none matches: ``train_missing`` trains one here (8 epochs for ``quick``, else at most 10
    minutes), saves it with its card under ``checkpoints/<dataset name>/`` and loads it back by
    dataset; else ``allow_untrained`` scores the randomly initialised network; else the
    :class:`~voxbench.estimators.CheckpointNotFound` (naming the ``voxbench train`` command) is raised.
    baselines: the folder holding ``pointnet/`` (default :func:`~voxbench.leaderboard.suite.default_baselines`).
    Returns (estimator, provenance text).
    """
    from voxbench.estimators import CheckpointMismatch, CheckpointNotFound, DatasetIdentity, folder_config

    spec = (Path(baselines) if baselines is not None else default_baselines()) / "pointnet"
    identity = DatasetIdentity.of(ds)
    dirs = [*folder_config(spec).get("checkpoint_dirs", ["weights"]), str(Path(checkpoints).resolve())]
    try:
        net = load(spec, dataset=identity, checkpoint_dirs=dirs)
        return net, f"checkpoint `{_shown(net.checkpoint.parent)}`{_card_summary(net.card)}"
    except CheckpointNotFound as exc:
        if not train_missing:
            if not allow_untrained:
                raise type(exc)(
                    f"{exc} (voxbench leaderboard: or --train-missing to train it here briefly)",
                    train_command=exc.train_command,
                    cards=exc.cards,
                ) from None
            net = load(spec, dataset=identity, checkpoint_dirs=dirs, allow_untrained=True)
            return net, f"**untrained** (randomly initialised, --allow-untrained): {exc}"
        why = (
            "its checkpoints name another content hash"
            if isinstance(exc, CheckpointMismatch)
            else "no checkpoint names it"
        )
    # no checkpoint for this dataset: a short training here (8 epochs for --quick, else at most 10 minutes)
    options = {"epochs": 8} if quick else {"max_seconds": 600.0}
    start = time.perf_counter()
    net = load(spec, weights=None)
    val = ds["val"] if "val" in ds.splits else None
    card = net.fit(ds["train"], seed=seed, val=val, progress=progress, **options)
    folder = Path(checkpoints) / identity.name
    net.save(
        folder,
        card={
            **card,
            "dataset_id": identity.dataset_id,
            "content_hash": identity.content_hash,
            "trained_by": "voxbench leaderboard",
        },
    )
    net = load(spec, dataset=identity, checkpoint_dirs=dirs)  # back through the same by-dataset path
    return net, (
        f"trained here on {identity.dataset_id} for {net.card.get('epochs_run')} epochs in {time.perf_counter() - start:.0f} s ({why}); "
        f"saved to `{_shown(folder)}` and loaded back by dataset"
    )


def hybrid_from(pointnet, ds, *, seed: int = 0, baselines: str | Path | None = None, val_translation=None):
    """The hybrid DNN filter around a trained PointNet, its threshold picked on the val split
    for the filter's target false-alarm rate (the network is not retrained). baselines: the folder
    holding ``hybrid_filter/`` (default :func:`~voxbench.leaderboard.suite.default_baselines`);
    val_translation: the network's translations of the val split, when computed already."""
    est = _baseline_module("hybrid_filter", baselines).HybridFilter(pointnet)
    val = ds["val"] if "val" in ds.splits else None
    est.fit(ds["train"], seed=seed, val=val, train_network=False, progress=False, val_translation=val_translation)
    return est


def seed_checkpoints(ds, *, baselines: str | Path | None = None) -> list:
    """The PointNets of ``ds`` trained from other seeds (:data:`~voxbench.leaderboard.suite.SEED_DIRS`), one per
    ``seeds/seed-K`` folder whose checkpoint names the dataset, in seed order: [(K, estimator)]."""
    from voxbench.estimators import CheckpointNotFound, DatasetIdentity

    spec = (Path(baselines) if baselines is not None else default_baselines()) / "pointnet"
    identity, found = DatasetIdentity.of(ds), []
    for folder in sorted(spec.glob(SEED_DIRS), key=lambda f: int(f.name.rsplit("-", 1)[-1])):
        try:
            net = load(spec, dataset=identity, checkpoint_dirs=[str(folder)])
        except CheckpointNotFound:
            continue
        found.append((int(folder.name.rsplit("-", 1)[-1]), net))
    return found


def seed_scores(nets: list, test, truth: dict, content_hash: str) -> list:
    """Each PointNet of ``nets`` ([(seed, estimator)]) on ``test``: its compact and full RMS and the AUC of the hybrid
    filter's statistic ``|L U^T (x - d2d_full)|`` around it (an AUC needs no threshold)."""
    from voxbench.d2d import compact_norm

    out = []
    for seed, net in nets:
        x = cached_translations(net, test, split_name="test", content_hash=content_hash)
        m = ev.Evaluator("translation").eval({"translation": x, **truth})
        score = compact_norm(x - truth["d2d_full"], truth["U"], truth["L"])
        try:
            auc = ev.Evaluator("detection").eval({"bias_score": score, "bias_label": truth["bias_label"]})["auc"]
        except ValueError:
            auc = float("nan")
        card = net.card or {}
        out.append(
            {
                "seed": seed,
                "rms_compact_m": m["rms_compact_m"],
                "rms_full_m": m["rms_full_m"],
                "auc": float(auc),
                "train_tasks": card.get("train_tasks"),
                "epochs_run": card.get("epochs_run"),
                "best_epoch": card.get("best_epoch"),
                "wall_time_s": card.get("wall_time_s"),
            }
        )
    return out


def _baseline_module(name: str, baselines: str | Path | None = None):
    from voxbench.estimators import baseline_module

    return baseline_module((Path(baselines) if baselines is not None else default_baselines()) / name)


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
    contexts: dict = field(default_factory=dict)  # a submitted detector -> its estimator's context (its track)
    by_cause: pd.DataFrame | None = None
    provenance: dict = field(default_factory=dict)  # estimator -> text
    curves: dict = field(default_factory=dict)  # detector -> (fpr, tpr)
    arrays: dict = field(default_factory=dict)  # for plots
    family: str = ""  # the recipe's dataset family (modelnet-uniform, modelnet-lidar, scene)
    ratios: dict = field(
        default_factory=dict
    )  # (D2D estimator, axes) -> bootstrap_rms_ratio dict (+ rms_d2d_m, rms_pointnet_m)
    # the test split scored is a fetched canonical release's: its record (canonical_release)
    release: dict | None = None
    test_file: str = ""  # the file whose test split was scored (the release, else the regenerated dataset)
    release_note: str = ""  # a fetched release that was not used, and why (another definition, no test split)
    cpu: str = ""  # the CPU kind the scored file was generated on (its metadata's provenance), "" if not recorded
    # band ("all", and a scene's placement bands) -> band_scores' record: the rows and their gains over the floor
    bands: dict = field(default_factory=dict)
    # the learned rows over their training seeds: [{"seed", "card", "rms_compact_m", "rms_full_m", "auc"}], seed 0 first
    seeds: list = field(default_factory=list)


@dataclass(frozen=True)
class EvaluationFile:
    """Which file a dataset's test split is scored from (:func:`evaluation_file`): ``path``, its ``release`` record
    when it is a fetched canonical release (else None) and ``note``, why a fetched release was not used ("" when
    none was fetched, or it is used)."""

    path: Path
    release: dict | None = None
    note: str = ""


def evaluation_file(ds, data_dir=None) -> EvaluationFile:
    """The file the leaderboard scores the test split of ``ds`` (the dataset regenerated here, open) from.

    The canonical release of the dataset's id fetched into ``data_dir`` (``<data_dir>/releases/<name>-v<N>.h5``,
    :func:`~voxbench.data.release.canonical_release` with its sha256 verified; default the data folder) when its
    ``definition_digest`` is the regenerated dataset's (both recorded) and it holds a ``test`` split; else ``ds``'s
    own file, with a note naming the release that was not used and why. Train and val (fitting, tuning, training)
    always come from ``ds``: a release usually holds test and val only."""
    record = canonical_release(ds.metadata["dataset_id"], data_dir, verify=True)
    if record is None:
        return EvaluationFile(Path(ds.path))
    sha = record["entry"]["sha256"][:12]
    with open_dataset(record["path"]) as rel:
        theirs, splits = rel.metadata.get("definition_digest"), list(rel.splits)
    mine = ds.metadata.get("definition_digest")
    if mine is None:
        why = "the regenerated dataset records no definition digest to compare it with"
        return EvaluationFile(Path(ds.path), note=f"release {sha} not used: {why}")
    if theirs != mine:
        why = f"its definition {str(theirs or 'none')[:12]} is not the regenerated dataset's {mine[:12]}"
        return EvaluationFile(Path(ds.path), note=f"release {sha} not used: {why}")
    if "test" not in splits:
        return EvaluationFile(
            Path(ds.path), note=f"release {sha} not used: it holds no test split ({', '.join(splits)})"
        )
    return EvaluationFile(Path(record["path"]), record)


def _truth(split) -> dict:
    """The test split's truth and what the tables group it by; scenes add each task's ``placement_sigma_m``."""
    truth = split.arrays(["t_true", "U", "L", "bias_label", "err_full_compact", "d2d_full", "frame", "class_id"])
    if split.has_frames:
        truth["placement_sigma_m"] = split.frames(["placement_sigma_m"])["placement_sigma_m"][truth["frame"]]
    return truth


def band_scores(
    preds: dict[str, Prediction],
    truth: dict,
    rng: np.random.Generator,
    n_resamples: int = ev.DEFAULT_BOOTSTRAP_RESAMPLES,
) -> dict:
    """Every row's metrics and its gain over its track's floor (:func:`~voxbench.leaderboard.suite.floor_of`: ``zero``
    for a per-voxel row, ``frame_solve`` for a scan-context one, when scored; else ``zero``), per band.

    Bands: ``all``, and for scene tasks (``placement_sigma_m`` in ``truth``) each placement band of
    :data:`voxbench.evaluation.PLACEMENT_BANDS_M`. The resampled groups are the scan pairs (``frame``) of a scene,
    the object classes (``class_id``) of an object dataset: tasks of one group move together. Per band:
    ``n``, ``biased_share``, ``groups``; ``translation``: {row: Table I metrics}; ``gain``: {row:
    :func:`~voxbench.evaluation.bootstrap_rms_ratio` of the floor's compact error over the row's, above 1: the row
    is better}; ``detection``: {row: detection metrics}; ``auc_gain``: {row:
    :func:`~voxbench.evaluation.bootstrap_auc_difference`, the row's AUC minus the floor's}. A ratio or difference
    that cannot be computed (one group, one class) is ``{"note": why}``.
    """
    scene = "placement_sigma_m" in truth
    groups = truth["frame"] if scene else truth["class_id"]
    band_of = ev.placement_band(truth["placement_sigma_m"]) if scene else None

    def floor(name: str) -> str:
        own = floor_of(name)
        return own if own in preds else FLOOR

    compact_error = {
        name: compact(p.translation - truth["t_true"], truth["U"], truth["L"])
        for name, p in preds.items()
        if p.translation is not None
    }
    out = {}
    for band in BANDS if scene else ("all",):
        rows = np.arange(len(groups)) if band == "all" else np.flatnonzero(band_of == band)
        if not len(rows):
            continue
        sub = {k: v[rows] for k, v in truth.items()}
        label, g = sub["bias_label"], groups[rows]
        rec = {
            "n": len(rows),
            "biased_share": float(label.mean()),
            "groups": len(np.unique(g)),
            "translation": {},
            "gain": {},
            "detection": {},
            "auc_gain": {},
        }
        for name, err in compact_error.items():
            rec["translation"][name] = ev.Evaluator("translation").eval(
                {"translation": preds[name].translation[rows], **sub}
            )
            if name != floor(name):
                try:
                    rec["gain"][name] = ev.bootstrap_rms_ratio(
                        compact_error[floor(name)][rows], err[rows], g, rng, n_resamples=n_resamples
                    )
                except ValueError as exc:
                    rec["gain"][name] = {"note": str(exc)}
        for name in DETECTOR_ROWS:
            if name not in preds or preds[name].bias_score is None:
                continue
            score = preds[name].bias_score[rows]
            try:
                rec["detection"][name] = ev.Evaluator("detection").eval({"bias_score": score, "bias_label": label})
            except ValueError as exc:
                rec["detection"][name] = {"note": str(exc)}
                continue
            if name != floor(name):
                try:
                    rec["auc_gain"][name] = ev.bootstrap_auc_difference(
                        score, preds[floor(name)].bias_score[rows], label, g, rng, n_resamples=n_resamples
                    )
                except ValueError as exc:
                    rec["auc_gain"][name] = {"note": str(exc)}
        out[band] = rec
    return out


def class_ratios(
    preds: dict[str, Prediction],
    truth: dict,
    rng: np.random.Generator,
    n_resamples: int = ev.DEFAULT_BOOTSTRAP_RESAMPLES,
) -> dict:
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


def _is_scene(name: str, family: str) -> bool:
    """Whether a dataset is a scene (or KITTI): the datasets the scene-only baselines are scored on."""
    return name in SCENES or base_name(name) in SCENES or family == "kitti"


def _predict_baselines(
    ds,
    res: DatasetResults,
    *,
    baselines: Path,
    quick: bool,
    checkpoints: Path,
    train_missing: bool,
    allow_untrained: bool,
    progress: bool,
    test=None,
) -> tuple[dict[str, Prediction], object, object]:
    """Every row of :data:`~voxbench.leaderboard.suite.BASELINE_ROWS` built as its ``how`` says (fitted, tuned and
    trained on ``ds``'s train and val splits) and run on the ``test`` split (default ``ds["test"]``), in that order;
    the PointNet's and the hybrid filter's provenance go into ``res``. Returns ({row name: Prediction}, the hybrid
    filter, the PointNet)."""
    test = ds["test"] if test is None else test
    preds: dict[str, Prediction] = {}
    pointnet = hybrid = pointnet_x = None
    for row in BASELINE_ROWS:
        if row.scenes_only and not _is_scene(res.name, res.family):
            continue
        folder = Path(baselines) / row.folder
        if row.how == "load":
            preds[row.name] = predict_split(load(folder, **row.options), test)
        elif row.how == "fit":
            est = load(folder, **row.options)
            est.fit(ds["train"], seed=0)
            preds[row.name] = predict_split(est, test)
        elif row.how == "pointnet":
            pointnet, res.provenance[row.name] = trained_pointnet(
                ds,
                checkpoints=checkpoints,
                train_missing=train_missing,
                allow_untrained=allow_untrained,
                quick=quick,
                progress=progress,
                baselines=baselines,
            )
            pointnet_x = cached_translations(pointnet, test, split_name="test", content_hash=res.content_hash)
            preds[row.name] = Prediction(translation=pointnet_x)
        elif row.how == "hybrid":  # on the PointNet row's translations: the network is not run again
            val_x = None
            if "val" in ds.splits:
                val_x = cached_translations(pointnet, ds["val"], split_name="val", content_hash=ds.content_hash)
            hybrid = hybrid_from(pointnet, ds, baselines=baselines, val_translation=val_x)
            res.provenance[row.name] = (
                f"threshold {hybrid.threshold_m:.3f} m picked for {hybrid.target_fpr:.0%} false alarms on val"
            )
            tasks = SimpleNamespace(**test.arrays(["d2d_full", "U", "L"]))
            bias_score = hybrid.predict_from(pointnet_x, tasks).bias_score
            preds[row.name] = Prediction(translation=None, bias_score=bias_score)
        elif row.how == "oracle":
            preds[row.name] = predict_split(_baseline_module(row.folder, baselines).Oracle.from_split(test), test)
        else:
            raise ValueError(
                f"baseline row {row.name!r}: unknown how {row.how!r} (load, fit, pointnet, hybrid, oracle)"
            )
    return preds, hybrid, pointnet


def _score_rows(res: DatasetResults, preds: dict[str, Prediction], truth: dict) -> None:
    """Table I's translation metrics of every row with a translation, the detection metrics and ROC curve of
    every :data:`~voxbench.leaderboard.suite.DETECTOR_ROWS` row, and (object datasets) the class ratios, into ``res``."""
    for est_name, p in preds.items():
        if p.translation is not None:
            res.translation[est_name] = ev.Evaluator("translation").eval({"translation": p.translation, **truth})
        if p.bias_score is not None and est_name in DETECTOR_ROWS:
            try:
                res.detection[est_name] = ev.Evaluator("detection").eval(
                    {"bias_score": p.bias_score, "bias_label": truth["bias_label"]}
                )
                roc = ev.roc_table(p.bias_score, truth["bias_label"])
                res.curves[est_name] = (roc["fpr"].to_numpy(), roc["tpr"].to_numpy())
            except ValueError as exc:  # one class only (e.g. a tiny unbiased split)
                res.detection[est_name] = {"note": str(exc)}
    if FLOOR in preds:
        res.bands = band_scores(preds, truth, np.random.default_rng(BOOTSTRAP_SEED))
    if res.family in FINDINGS:  # the object datasets: the paper's D2D / DNN ratio, with an interval over classes
        try:
            res.ratios = class_ratios(preds, truth, np.random.default_rng(BOOTSTRAP_SEED))
        except ValueError as exc:  # e.g. a test split of one class
            res.ratios = {"note": str(exc)}


def score_dataset(
    name: str,
    path: Path,
    *,
    quick: bool,
    checkpoints: Path,
    train_missing: bool | None = None,
    allow_untrained: bool = False,
    progress: bool = True,
    baselines: str | Path | None = None,
    data_dir: str | Path | None = None,
) -> DatasetResults:
    """Predict the test split with every baseline and compute the tables' metrics.

    path: the dataset generated here (all its splits). The baselines are fitted, tuned and trained on its train
    and val splits; the test split scored is that of its fetched canonical release in ``data_dir`` (default the
    data folder) when one of the same definition exists, else its own (:func:`evaluation_file`; ``res.release``,
    ``res.test_file``, ``res.release_note``; ``res.content_hash`` is that of the file scored).
    checkpoints, train_missing (default: ``quick``), allow_untrained: how the PointNet is found
    (see :func:`trained_pointnet`). baselines: the baseline folders (default
    :func:`~voxbench.leaderboard.suite.default_baselines`)."""
    train_missing = quick if train_missing is None else train_missing
    baselines = Path(baselines) if baselines is not None else default_baselines()
    with open_dataset(path) as ds, ExitStack() as stack:
        if "train" not in ds.splits:
            release = ds.metadata.get("release_of")
            raise ValueError(
                f"{ds.path}: no train split ({', '.join(ds.splits)}) to fit and train the baselines on"
                + (
                    f": it is a release of {ds.metadata['dataset_id']}; score the full dataset generated here "
                    f"(its fetched release, {release_path(ds.metadata['dataset_id'], data_dir)}, gives the test split)"
                    if release is not None
                    else ""
                )
            )
        chosen = evaluation_file(ds, data_dir)
        scored = ds if chosen.release is None else stack.enter_context(open_dataset(chosen.path))
        test = scored["test"]
        truth = _truth(test)
        res = DatasetResults(
            name,
            ds.metadata["dataset_id"],
            scored.content_hash,
            len(test),
            float(truth["bias_label"].mean()),
            family=str(ds.metadata.get("family", "")),
            release=chosen.release,
            test_file=str(chosen.path),
            release_note=chosen.note,
            cpu=str((scored.metadata.get("provenance") or {}).get("cpu", "")),
        )
        preds, hybrid, pointnet = _predict_baselines(
            ds,
            res,
            baselines=baselines,
            quick=quick,
            checkpoints=checkpoints,
            train_missing=train_missing,
            allow_untrained=allow_untrained,
            progress=progress,
            test=test,
        )
        _score_rows(res, preds, truth)
        res.by_cause = ev.group_metrics(
            test.to_dataframe(),
            preds["pointnet"].translation,
            truth["t_true"],
            truth["U"],
            truth["L"],
            bias_score=preds["hybrid_filter"].bias_score,
            bias_label=truth["bias_label"],
        )
        if pointnet is not None and pointnet.card:
            nets = [(int(pointnet.card.get("seed", 0)), pointnet), *seed_checkpoints(ds, baselines=baselines)]
            res.seeds = seed_scores(nets, test, truth, res.content_hash)
        res.arrays = {"truth": truth, "preds": preds, "hybrid": hybrid}
        if "sigma2" in preds:  # a scene: its tasks for the plot of flagged voxels (Table II runs on scans)
            res.arrays["test_batch"] = test.batch(np.arange(len(test)))
    return res


def _score_predictions(pred: Prediction, split) -> dict:
    truth = _truth(split)
    out = {}
    if pred.translation is not None:
        out.update(ev.Evaluator("translation").eval({"translation": pred.translation, **truth}))
    if pred.bias_score is not None:
        try:
            out.update(
                ev.Evaluator("detection").eval({"bias_score": pred.bias_score, "bias_label": truth["bias_label"]})
            )
        except ValueError:
            pass
    return out


def check_checkpoints(paths: dict[str, Path], checkpoints: Path, *, baselines: str | Path | None = None) -> None:
    """Raise :class:`~voxbench.estimators.CheckpointNotFound` listing every dataset of ``paths``
    ({name: dataset file}) that no PointNet checkpoint names, with the command that trains each."""
    from voxbench.estimators import CheckpointNotFound

    problems = []
    for path in paths.values():
        with open_dataset(path) as ds:
            try:
                trained_pointnet(ds, checkpoints=checkpoints, train_missing=False, baselines=baselines)
            except CheckpointNotFound as exc:
                problems.append(exc)
    if problems:
        commands = "\n".join(f"  {p.train_command}" for p in problems)
        raise CheckpointNotFound(
            f"{len(problems)} of {len(paths)} datasets have no PointNet checkpoint:\n"
            + "\n".join(f"- {p}" for p in problems)
            + f"\ntrain them with\n{commands}\n(or --allow-untrained to score untrained networks)",
            train_command=problems[0].train_command,
        )
