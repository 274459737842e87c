"""The leaderboard's tables: ``results.csv`` and the README's Table I, ratio, ROC, by-cause and Table II tables
and sentences, all from :class:`~voxbench.leaderboard.scoring.DatasetResults` and
:class:`~voxbench.leaderboard.table_ii.ScanTableResults`."""

from __future__ import annotations

import numpy as np
import pandas as pd

from voxbench import evaluation as ev
from voxbench.scan.settings import DEFAULT_FILTER_ITERATION
from voxbench.leaderboard.scoring import DatasetResults, _ratio_items
from voxbench.leaderboard.suite import (
    BOOTSTRAP_SEED,
    FAR_FLOOR_AUC,
    FAR_RMS_FACTOR,
    FINDING_RULES,
    FLOOR,
    FINDINGS,
    HONEST_NEES,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    RATIO_AXES,
    RATIO_D2D,
    TRANSLATION_ROWS,
    base_name,
)
from voxbench.leaderboard.table_ii import ScanTableResults


def _cm(v) -> float:
    return round(100 * float(v), 2)


def _submission_row(s: dict) -> str:
    """A submission's row in the tables: ``submission: <name>``, never a baseline's."""
    return f"submission: {s['name']}"


def _md_text(text) -> str:
    """``text`` safe on one Markdown line or table cell: unprintable characters (newlines) as escapes, ``|`` as ``\\|``."""
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in str(text)).replace("|", "\\|")


def _gain_row(common: dict, band: str, estimator: str, metric: str, value: float, interval: dict) -> dict:
    """A ``band:<band>`` row of results.csv holding a gain over the floor and its interval (``low``, ``high``)."""
    return {
        **common,
        "kind": f"band:{band}",
        "estimator": estimator,
        "metric": metric,
        "value": value,
        "ci_low": interval["low"],
        "ci_high": interval["high"],
    }


def results_frame(
    results: list[DatasetResults], submissions: list[dict], scan_results: list[ScanTableResults] = ()
) -> pd.DataFrame:
    """One tidy row per (dataset, estimator, metric): the content of results.csv.

    Translation metrics include ``rms_full_xy_m`` (horizontal) and ``rms_full_{x,y,z}_m``; the object
    datasets' D2D / PointNet ratios are rows of kind ``class_bootstrap`` (estimator
    ``"<D2D estimator> / pointnet"``, metric ``rms_ratio_norm`` / ``rms_ratio_horizontal``) whose
    ``ci_low`` and ``ci_high`` columns hold the 95 % class-bootstrap interval (empty elsewhere).
    Table II rows are of kind ``scan_table`` (estimator: the method, e.g. ``D2D 2-sigma`` or
    ``small_gicp-gicp``; metrics of :data:`voxbench.scan.summary.SUMMARY_STATISTICS` with their
    95 % frame-bootstrap interval, and ``frames``). Submissions are rows of kind ``submission`` (estimator
    ``submission: <name>``). Per band (:func:`~voxbench.leaderboard.scoring.band_scores`) rows of kind
    ``band:<band>``: each row's ``rms_compact_m``, ``rms_full_m`` and ``auc``, and its gain over the floor
    (estimator ``"zero / <row>"``, metric ``rms_ratio_compact``; ``"<row> - zero"``, ``auc_difference``) with its
    interval; the learned rows' training seeds are rows of kind ``seed`` (estimator ``pointnet seed <K>``)."""
    from voxbench.scan.summary import SUMMARY_STATISTICS

    rows = []
    for sr in scan_results:
        for _, m in sr.summary[sr.summary["frames"] > 0].iterrows():
            common = {
                "dataset": sr.name,
                "dataset_id": sr.dataset_id,
                "content_hash": sr.content_hash,
                "kind": "scan_table",
                "estimator": m["method"],
            }
            rows.append({**common, "metric": "frames", "value": float(m["frames"])})
            for metric, _, _ in SUMMARY_STATISTICS:
                if np.isfinite(m[metric]):
                    rows.append(
                        {
                            **common,
                            "metric": metric,
                            "value": float(m[metric]),
                            "ci_low": float(m[f"{metric}_low"]),
                            "ci_high": float(m[f"{metric}_high"]),
                        }
                    )
    for r in results:
        for kind, table in (("translation", r.translation), ("detection", r.detection)):
            for est, metrics in table.items():
                for metric, value in metrics.items():
                    if isinstance(value, (int, float, np.floating, np.integer)):
                        rows.append(
                            {
                                "dataset": r.name,
                                "dataset_id": r.dataset_id,
                                "content_hash": r.content_hash,
                                "kind": kind,
                                "estimator": est,
                                "metric": metric,
                                "value": float(value),
                            }
                        )
        common = {"dataset": r.name, "dataset_id": r.dataset_id, "content_hash": r.content_hash}
        for band, rec in r.bands.items():
            for est, m in rec["translation"].items():
                for metric in ("rms_compact_m", "rms_full_m"):
                    rows.append(
                        {**common, "kind": f"band:{band}", "estimator": est, "metric": metric, "value": m[metric]}
                    )
            for est, g in rec["gain"].items():
                if "note" not in g:
                    rows.append(_gain_row(common, band, f"{FLOOR} / {est}", "rms_ratio_compact", g["ratio"], g))
            for det, m in rec["detection"].items():
                if "auc" in m:
                    rows.append(
                        {**common, "kind": f"band:{band}", "estimator": det, "metric": "auc", "value": m["auc"]}
                    )
            for det, g in rec["auc_gain"].items():
                if "note" not in g:
                    rows.append(_gain_row(common, band, f"{det} - {FLOOR}", "auc_difference", g["difference"], g))
        for seed in r.seeds:
            for metric in ("rms_compact_m", "rms_full_m", "auc"):
                rows.append(
                    {
                        **common,
                        "kind": "seed",
                        "estimator": f"pointnet seed {seed['seed']}",
                        "metric": metric,
                        "value": seed[metric],
                    }
                )
        for (d2d_name, axes), m in _ratio_items(r):
            rows.append(
                {
                    "dataset": r.name,
                    "dataset_id": r.dataset_id,
                    "content_hash": r.content_hash,
                    "kind": "class_bootstrap",
                    "estimator": f"{d2d_name} / pointnet",
                    "metric": f"rms_ratio_{axes}",
                    "value": m["ratio"],
                    "ci_low": m["low"],
                    "ci_high": m["high"],
                }
            )
    for s in submissions:
        if s.get("metrics"):
            for metric, value in s["metrics"].items():
                if isinstance(value, (int, float)):
                    rows.append(
                        {
                            "dataset": s["dataset"],
                            "dataset_id": s["dataset_id"],
                            "content_hash": s["content_hash"],
                            "kind": "submission",
                            "estimator": _submission_row(s),
                            "metric": metric,
                            "value": float(value),
                        }
                    )
    return pd.DataFrame(
        rows,
        columns=["dataset", "dataset_id", "content_hash", "kind", "estimator", "metric", "value", "ci_low", "ci_high"],
    )


def data_source(r: DatasetResults) -> str:
    """Which file a dataset's test split was scored from: ``canonical release <sha256, 12 digits>`` when from its
    fetched canonical release (``voxbench fetch``, ``<data folder>/releases/``:
    :func:`~voxbench.leaderboard.scoring.evaluation_file`), else ``regenerated`` (the dataset generated here from its
    recipe), followed by why a fetched release was not used when one was (another definition)."""
    if r.release:
        return f"canonical release {r.release['entry']['sha256'][:12]}"
    return f"regenerated ({r.release_note})" if r.release_note else "regenerated"


def dataset_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """The README's Datasets table: id, test tasks, biased share, content hash and :func:`data_source`."""
    return pd.DataFrame(
        [
            {
                "dataset": r.dataset_id,
                "test tasks": r.n_test,
                "biased": f"{100 * r.biased_share:.1f}%",
                "content hash": r.content_hash[:16],
                "data": data_source(r),
            }
            for r in results
        ]
    )


def table_i(results: list[DatasetResults], submissions: list[dict], key: str) -> pd.DataFrame:
    """Per-voxel RMS (cm), estimators x datasets; ``key`` is ``rms_full_m`` or ``rms_compact_m``; each submission
    a row of its own (:func:`_submission_row`)."""
    names = list(TRANSLATION_ROWS) + sorted({_submission_row(s) for s in submissions if s.get("metrics")}) + ["oracle"]
    table = pd.DataFrame(index=names, columns=[r.name for r in results], dtype=float)
    for r in results:
        for est in names:
            if est in r.translation:
                table.loc[est, r.name] = _cm(r.translation[est][key])
        for s in submissions:
            if s.get("metrics") and s["dataset"] == r.name and key in s["metrics"]:
                table.loc[_submission_row(s), r.name] = _cm(s["metrics"][key])
    table.index = [f"{n} (not ranked)" if n == "oracle" else n for n in table.index]
    return table.dropna(how="all")


# Table I's columns: (header, metric key of voxbench.evaluation.translation_metrics)
TABLE_I_COLUMNS = (
    ("RMS norm", "rms_full_m"),
    ("RMS horizontal (x, y)", "rms_full_xy_m"),
    ("RMS x", "rms_full_x_m"),
    ("RMS y", "rms_full_y_m"),
    ("RMS z", "rms_full_z_m"),
    ("RMS compact", "rms_compact_m"),
)


def table_i_axes(results: list[DatasetResults], submissions: list[dict]) -> pd.DataFrame:
    """Table I per dataset and estimator (cm): RMS of the error norm, horizontal (x, y), per axis, compact; each
    submission a row of its own (:func:`_submission_row`)."""
    rows = []
    for r in results:
        entries = [(est, r.translation[est]) for est in TRANSLATION_ROWS if est in r.translation]
        entries += [
            (_submission_row(s), s["metrics"])
            for s in submissions
            if s.get("metrics") and s["dataset"] == r.name and "rms_full_m" in s["metrics"]
        ]
        entries += [("oracle", r.translation["oracle"])] if "oracle" in r.translation else []
        for est, m in entries:
            rows.append(
                {
                    "dataset": r.name,
                    "estimator": f"{est} (not ranked)" if est == "oracle" else est,
                    **{head: _cm(m[key]) if key in m else np.nan for head, key in TABLE_I_COLUMNS},
                }
            )
    return pd.DataFrame(rows)


def ratio_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """The D2D / PointNet RMS ratios of the object datasets with their 95 % class-bootstrap intervals."""
    rows = []
    for r in results:
        if "note" in r.ratios:
            rows.append({"dataset": r.name, "D2D": "-", "axes": "-", "note": r.ratios["note"]})
        for (d2d_name, axes), m in _ratio_items(r):
            rows.append(
                {
                    "dataset": r.name,
                    "D2D": RATIO_D2D[d2d_name],
                    "axes": axes,
                    "D2D RMS (cm)": _cm(m["rms_d2d_m"]),
                    "PointNet RMS (cm)": _cm(m["rms_pointnet_m"]),
                    "D2D / PointNet": round(m["ratio"], 2),
                    f"{m['confidence']:.0%} interval": f"{m['low']:.2f} - {m['high']:.2f}",
                    "classes": m["n_groups"],
                }
            )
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
                verdicts.append(
                    f"{m['ratio']:.2f} ({m['confidence']:.0%} interval {m['low']:.2f} - {m['high']:.2f}) "
                    f"on the {axes} error: {_verdict(holds(m['low'], m['high']))}"
                )
            parts.append(f"with {label}, D2D / PointNet RMS is " + "; ".join(verdicts))
        out.append(
            f"{head}, on {r.name} ({r.ratios[next(iter(r.ratios))]['n_groups']} classes): "
            + "; ".join(parts)
            + f". It holds when {FINDING_RULES[letter]}."
        )
    return out


def roc_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """AUC, AP, TPR at 1%/5% FPR and the 5%-false-alarm trade-off, per dataset and detector."""
    rows = []
    for r in results:
        for det, m in r.detection.items():
            if "note" in m:
                rows.append({"dataset": r.name, "detector": det, "note": m["note"]})
                continue
            rows.append(
                {
                    "dataset": r.name,
                    "detector": det,
                    "biased share": round(r.biased_share, 3),
                    "AUC": round(m["auc"], 3),
                    "AP": round(m["ap"], 3),
                    "TPR@1%FPR": round(m["tpr_at_fpr_0.01"], 3),
                    "TPR@5%FPR": round(m["tpr_at_fpr_0.05"], 3),
                    "threshold@5%FA": round(m["threshold_at_fa_0.05"], 3),
                    "missed@5%FA": round(m["missed_detection_at_fa_0.05"], 3),
                }
            )
    return pd.DataFrame(rows)


CAUSE_GROUPINGS = ("all", "placement_band", "range_band_m", "moving_share>0", "overlap<0.8", "foliage_share>0.5")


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


def _clears(m: dict, above: float) -> str:
    """Whether a gain's interval lies wholly above ``above`` (1 for a ratio, 0 for a difference)."""
    if "note" in m:
        return m["note"]
    if m["low"] > above:
        return "**above the floor**"
    return "below the floor" if m["high"] < above else "within the floor's interval"


def floor_translation_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """Table I by band with its floor: per dataset, band (scenes: ``all`` and each placement band) and translation row,
    the compact and full RMS (cm) and RMS(floor) / RMS(row) of the compact error with its 95 % bootstrap interval
    over scan pairs (scenes) or object classes."""
    rows = []
    for r in results:
        for band, rec in r.bands.items():
            for est in [*TRANSLATION_ROWS, "oracle"]:
                if est not in rec["translation"]:
                    continue
                m, gain = rec["translation"][est], rec["gain"].get(est)
                row = {
                    "dataset": r.name,
                    "band": band,
                    "tasks": f"{rec['n']:,}",
                    "estimator": f"{est} (not ranked)" if est == "oracle" else est,
                    "RMS compact (cm)": _cm(m["rms_compact_m"]),
                    "RMS norm (cm)": _cm(m["rms_full_m"]),
                    "floor / row": "-",
                    "95% interval": "-",
                    "verdict": "the floor" if est == FLOOR else "-",
                }
                if gain is not None and "note" not in gain and np.isfinite(gain["ratio"]):
                    row["floor / row"] = f"{gain['ratio']:.2f}"
                    row["95% interval"] = f"{gain['low']:.2f} - {gain['high']:.2f}"
                if gain is not None and est != "oracle":
                    row["verdict"] = _clears(gain, 1.0)
                rows.append(row)
    return pd.DataFrame(rows)


def floor_detection_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """The ROC table by band with its floor (the detector that uses no estimator): per dataset, band and detector,
    AUC, TPR at 5 % FPR and AUC(row) - AUC(floor) with its 95 % bootstrap interval (paired, over scan pairs or
    classes)."""
    rows = []
    for r in results:
        for band, rec in r.bands.items():
            for det, m in rec["detection"].items():
                if "note" in m:
                    rows.append(
                        {
                            "dataset": r.name,
                            "band": band,
                            "tasks": f"{rec['n']:,}",
                            "detector": det,
                            "verdict": m["note"],
                        }
                    )
                    continue
                gain = rec["auc_gain"].get(det)
                row = {
                    "dataset": r.name,
                    "band": band,
                    "tasks": f"{rec['n']:,}",
                    "biased": f"{100 * rec['biased_share']:.1f}%",
                    "detector": det,
                    "AUC": round(m["auc"], 3),
                    "TPR@5%FPR": round(m["tpr_at_fpr_0.05"], 3),
                    "AUC - floor": "-",
                    "95% interval": "-",
                    "verdict": "the floor" if det == FLOOR else "-",
                }
                if gain is not None and "note" not in gain:
                    row["AUC - floor"] = f"{gain['difference']:+.3f}"
                    row["95% interval"] = f"{gain['low']:+.3f} - {gain['high']:+.3f}"
                if gain is not None:
                    row["verdict"] = _clears(gain, 0.0)
                rows.append(row)
    columns = ["dataset", "band", "tasks", "biased", "detector", "AUC", "TPR@5%FPR", "AUC - floor", "95% interval"]
    return pd.DataFrame(rows, columns=[*columns, "verdict"])


def separation_sentences(results: list[DatasetResults]) -> list[str]:
    """Per scene, whether its far band tells estimators apart: the floor's compact RMS at least
    :data:`~voxbench.leaderboard.suite.FAR_RMS_FACTOR` times the best translation row's, and the floor detector's AUC
    at most :data:`~voxbench.leaderboard.suite.FAR_FLOOR_AUC`."""
    out = []
    for r in results:
        far = r.bands.get("far")
        if far is None:
            continue
        rms = {k: v["rms_compact_m"] for k, v in far["translation"].items() if k in TRANSLATION_ROWS and k != FLOOR}
        if not rms or FLOOR not in far["translation"]:
            continue
        best = min(rms, key=rms.get)
        factor = far["translation"][FLOOR]["rms_compact_m"] / rms[best]
        auc = far["detection"].get(FLOOR, {}).get("auc", np.nan)
        out.append(
            f"`{r.name}`, far band ({far['n']:,} tasks, {far['groups']} scan pairs): the floor's compact RMS is "
            f"{factor:.2f}x the best row's ({best}, {_cm(rms[best])} cm; at least {FAR_RMS_FACTOR:g}x: "
            f"{_verdict(factor >= FAR_RMS_FACTOR)}), and the detector without an estimator has AUC {auc:.3f} "
            f"(at most {FAR_FLOOR_AUC:g}: {_verdict(bool(auc <= FAR_FLOOR_AUC))})."
        )
    return out


def seed_rows(results: list[DatasetResults]) -> pd.DataFrame:
    """The learned rows over their training seeds: per dataset, the seeds, the PointNet's compact and full RMS (cm) and
    the hybrid filter's AUC as mean ± standard deviation (ddof 1), and each seed's training budget."""
    rows = []
    for r in results:
        if not r.seeds:
            continue
        df = pd.DataFrame(r.seeds)
        sd = (lambda c: df[c].std(ddof=1)) if len(df) > 1 else (lambda c: np.nan)
        budget = sorted({f"{t:,} tasks" for t in df["train_tasks"].dropna().astype(int)})
        rows.append(
            {
                "dataset": r.name,
                "seeds": ", ".join(str(s) for s in df["seed"]),
                "PointNet RMS compact (cm)": f"{100 * df['rms_compact_m'].mean():.2f} ± {100 * sd('rms_compact_m'):.2f}",
                "PointNet RMS norm (cm)": f"{100 * df['rms_full_m'].mean():.2f} ± {100 * sd('rms_full_m'):.2f}",
                "hybrid filter AUC": f"{df['auc'].mean():.3f} ± {sd('auc'):.3f}",
                "training budget": "; ".join(budget),
                "epochs (best)": ", ".join(f"{e} ({b})" for e, b in zip(df["epochs_run"], df["best_epoch"])),
            }
        )
    return pd.DataFrame(rows)


def _interval(m, key: str, scale: float = 1.0, digits: int = 2) -> str:
    """``value (low - high)`` of a summary row's statistic, times ``scale``; ``-`` when not measured."""
    if not np.isfinite(m.get(key, np.nan)):
        return "-"
    if not (np.isfinite(m.get(key + "_low", np.nan)) and np.isfinite(m.get(key + "_high", np.nan))):
        return f"{scale * m[key]:.{digits}f}"  # no interval (e.g. one frame: nothing to resample)
    return f"{scale * m[key]:.{digits}f} ({scale * m[key + '_low']:.{digits}f} - {scale * m[key + '_high']:.{digits}f})"


def _whole(v) -> str:
    return f"{v:.0f}" if np.isfinite(v) else "-"


def row_setting(sr: ScanTableResults, method: str) -> str:
    """Where a Table II row's settings come from: ``val: <the chosen values>`` for a row tuned on the validation split,
    ``peers.toml`` for a peer's defaults row, what a fixed row is (ICET's iteration, the oracle's truth, the warm-up
    frames of an odometry), ``not tuned`` where the table ran without a tuning."""
    from voxbench.scan.moving import DEFAULT_CONSENSUS_THRESHOLD_M
    from voxbench.scan.peers import KISS_PIPELINE_ROW
    from voxbench.scan.names import (
        D2D_CONSENSUS,
        D2D_DNN,
        D2D_KERNEL,
        D2D_MOVING,
        D2D_NONE,
        D2D_ORACLE,
        D2D_SIGMA2,
        INIT_ROW,
        KERNEL_OPTIONS,
    )
    from voxbench.scan.rows import ODOMETRY_WARMUP_FRAMES, warmup_row
    from voxbench.scan.tuning import DEFAULTS_SUFFIX

    tuning = sr.tuning
    parts = CONSENSUS_PARTS.get(method)
    if parts is not None:  # a combination: its parts' settings, each where it comes from
        return " + ".join(row_setting(sr, part) for part in parts)
    own = tuning.setting_text(method) if tuning is not None else ""
    if own:
        return f"val: {own}" + (f" (of {tuning.borrowed_from})" if tuning.borrowed_from else "")
    if method.endswith(DEFAULTS_SUFFIX):
        return "peers.toml"
    if method.endswith(warmup_row("")):
        return f"first {ODOMETRY_WARMUP_FRAMES} frames of the run"
    if " @ iteration " in method:
        return "another iteration (not chosen)"
    fixed = {
        D2D_NONE: "none",
        D2D_MOVING: "ICET's",
        D2D_ORACLE: "the truth (a bound)",
        KISS_PIPELINE_ROW: "peers.toml, its own start",
        D2D_SIGMA2: "iteration 7 (ICET's), not tuned",
        D2D_DNN: "iteration 7 (ICET's), not tuned",
        D2D_KERNEL: f"scale {100 * KERNEL_OPTIONS['kernel_scale_m']:g} cm, not tuned",
        D2D_CONSENSUS: f"threshold {100 * DEFAULT_CONSENSUS_THRESHOLD_M:g} cm, not tuned",
        INIT_ROW: "none (the floor)",
    }
    return fixed.get(method, "peers.toml, not tuned")


#: The combined rows of Table II and the rows whose settings they take (voxbench.scan.filters.standard_filters).
CONSENSUS_PARTS = {
    "D2D consensus + 2-sigma": ("D2D consensus", "D2D 2-sigma"),
    "D2D consensus + 2-sigma + DNN": ("D2D consensus", "D2D 2-sigma + DNN"),
    "D2D consensus + Geman-McClure": ("D2D consensus", "D2D Geman-McClure"),
}


def table_ii(scan_results: list[ScanTableResults]) -> pd.DataFrame:
    """Table II per scene and method: where its settings come from (:func:`row_setting`), RMS forward (cm) with its
    95 % frame-bootstrap interval, RMS translation (cm) and rotation (mrad), median ms per pair (one thread), voxels
    kept and rejected, failures, and the mean NEES of ICET's and of the sandwich covariance with their intervals
    (D2D rows only)."""
    rows = []
    for sr in scan_results:
        for _, m in sr.summary[sr.summary["frames"] > 0].iterrows():
            rows.append(
                {
                    "scene": sr.name,
                    "method": m["method"],
                    "setting": row_setting(sr, m["method"]),
                    "frames": int(m["frames"]),
                    "RMS forward (cm)": _interval(m, "rms_forward_m", 100),
                    "RMS translation (cm)": round(100 * m["rms_translation_m"], 2),
                    "RMS rotation (mrad)": round(1000 * m["rms_rotation_rad"], 2),
                    "median ms": _whole(m["median_ms"]),
                    "voxels kept": _whole(m["mean_voxels"]),
                    "rejected": _whole(m["mean_rejected"]),
                    "failures": int(m["failures"]),
                    "mean NEES, ICET": _interval(m, "mean_nees_icet", digits=1),
                    "mean NEES, sandwich": _interval(m, "mean_nees_sandwich", digits=1),
                }
            )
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
    from voxbench.scan.names import D2D_NONE, D2D_ORACLE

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
            verdicts.append(
                f"{label} {_interval(m, key, digits=1)}: "
                + ("**honest**" if np.isfinite(m[key]) and _honest(m[key]) else "**not honest**")
            )
        none = by.loc[D2D_NONE] if D2D_NONE in by.index else None
        tail = ""
        if none is not None:
            tail = (
                f" With no rejection: ICET {_interval(none, 'mean_nees_icet', digits=1)}, sandwich "
                f"{_interval(none, 'mean_nees_sandwich', digits=1)}."
            )
        out.append(
            f"**Control** (`{sr.dataset_id}`, a static scene, `{sr.compensation}` compensation, {int(m['nees_frames'])} "
            f"frames): mean NEES of the oracle row, 6 degrees of freedom (mean rank {m['mean_dof']:.1f}; "
            f"a covariance is called honest when its mean is in {HONEST_NEES[0]:g} - {HONEST_NEES[1]:g}): "
            + "; ".join(verdicts)
            + "."
            + tail
        )
    return out


#: Issue 23's bar: the best ranked D2D row's RMS forward error within this factor of the best tuned peer's.
PEER_FACTOR = 2.0


def ranked_rows(sr: ScanTableResults) -> tuple[list[str], list[str]]:
    """(D2D rows, peer rows) of a Table II that may be compared: rows whose every setting is fixed before the test
    frames (the val choice, or none to choose), not the oracle, not the iterations that were not chosen, not a peer's
    defaults twin, not an odometry's warm-up frames, not the T_init floor. The kernel and consensus rows count only
    when their settings came from val."""
    from voxbench.scan.names import (
        D2D_CONSENSUS,
        D2D_CONSENSUS_DNN,
        D2D_CONSENSUS_KERNEL,
        D2D_CONSENSUS_SIGMA2,
        D2D_DNN,
        D2D_KERNEL,
        D2D_MOVING,
        D2D_NONE,
        D2D_SIGMA2,
        PEERS,
    )

    d2d = [D2D_NONE, D2D_SIGMA2, D2D_DNN, D2D_MOVING]
    tuned = set(sr.tuning.chosen) if sr.tuning is not None else set()
    if D2D_KERNEL in tuned:
        d2d.append(D2D_KERNEL)
    if D2D_CONSENSUS in tuned:
        d2d += [D2D_CONSENSUS, D2D_CONSENSUS_SIGMA2, D2D_CONSENSUS_DNN]
        if D2D_KERNEL in tuned:
            d2d.append(D2D_CONSENSUS_KERNEL)
    peers = [m for m in PEERS if sr.tuning is None or m in sr.tuning.chosen]
    have = set(sr.summary.loc[sr.summary["frames"] > 0, "method"])
    return [m for m in d2d if m in have], [m for m in peers if m in have]


def peer_comparison_sentences(scan_results: list[ScanTableResults]) -> list[str]:
    """Per scene: the best ranked D2D row (:func:`ranked_rows`) against the best ranked peer, RMS forward (cm), their
    paired ratio over frames with its interval, judged against :data:`PEER_FACTOR`; the paper's figures."""
    out = []
    for sr in scan_results:
        by = sr.summary[sr.summary["frames"] > 0].set_index("method")["rms_forward_m"]
        d2d, peers = ranked_rows(sr)
        if not d2d or not peers:
            continue
        best = min(d2d, key=lambda m: by[m])
        peer = min(peers, key=lambda m: by[m])
        kind = "tuned peer" if sr.tuning is not None else "peer (peers.toml, not tuned)"
        text = (
            f"`{sr.name}`: the best D2D row, {best} ({row_setting(sr, best)}), {100 * by[best]:.2f} cm RMS forward; "
            f"the best {kind}, {peer}, {100 * by[peer]:.2f} cm"
        )
        ratio = paired_ratio(sr.frames, best, peer, seed=BOOTSTRAP_SEED)
        if ratio is not None and np.isfinite(ratio["ratio"]):
            if ratio["high"] <= PEER_FACTOR:
                verdict = "holds"
            else:
                verdict = "does not hold" if ratio["low"] > PEER_FACTOR else "undecided (the interval holds it)"
            text += (
                f": D2D / peer {ratio['ratio']:.2f} [{ratio['low']:.2f}, {ratio['high']:.2f}] over "
                f"{ratio['n_groups']} frames; within {PEER_FACTOR:g}x: **{verdict}**"
            )
        paper = PAPER_TABLE_II.get(base_name(sr.name))
        if paper is not None:
            text += f" (paper, KITTI: {paper[0]} cm with no rejection, {paper[1]} with 2-sigma, {paper[2]} with 2-sigma + DNN)"
        out.append(text + ".")
    return out


def odometry_table(scan_results: list[ScanTableResults]) -> pd.DataFrame:
    """The odometry rows over their whole runs (:func:`voxbench.scan.summary.odometry_summary`): per scene and method,
    the sequences, scans and true path, evo's APE and RPE (translation, RMS, cm) and the KITTI devkit's relative
    translation error (%, over its 100-800 m segments; empty where no run is 100 m long)."""
    rows = []
    for sr in scan_results:
        if sr.odometry is None:
            continue
        for _, m in sr.odometry.iterrows():
            rows.append(
                {
                    "scene": sr.name,
                    "method": m["method"],
                    "setting": row_setting(sr, m["method"]),
                    "sequences": int(m["sequences"]),
                    "scans": int(m["scans"]),
                    "path (m)": round(float(m["path_m"]), 1),
                    "APE RMS (cm)": _cm(m["ape_rms_m"]),
                    "RPE RMS (cm)": _cm(m["rpe_rms_m"]),
                    "KITTI RTE (%)": "" if not np.isfinite(m["rte_percent"]) else round(float(m["rte_percent"]), 3),
                    "RTE segments": int(m["rte_segments"]),
                }
            )
    return pd.DataFrame(rows)


def moving_detection_table(scan_results: list[ScanTableResults]) -> pd.DataFrame:
    """The moving-voxel detection task per scene (:func:`voxbench.leaderboard.table_ii.moving_detection`): per score, the
    voxels and moving ones, AUC, TPR at 1 % and 5 % false alarms and the point IoU of the moving class at 5 %, each
    with its 95 % interval over the scan pairs, and the consensus's paired AUC gain over its floor."""
    rows = []
    for sr in scan_results:
        if sr.moving_detection is None:
            continue
        for m in sr.moving_detection.to_dict("records"):
            gain = m.get("auc_minus_floor", np.nan)
            rows.append(
                {
                    "scene": sr.name,
                    "score": m["score"],
                    "pairs": int(m["frames"]),
                    "moving voxels": f"{int(m['moving']):,} of {int(m['voxels']):,}",
                    "AUC": _interval(m, "auc", digits=3),
                    "TPR at 1% FPR": _interval(m, "tpr_at_fpr_0.01", digits=3),
                    "TPR at 5% FPR": _interval(m, "tpr_at_fpr_0.05", digits=3),
                    "point IoU at 5% FPR": _interval(m, "iou_at_fa_0.05", digits=3),
                    "AUC - floor": ""
                    if not np.isfinite(gain)
                    else f"{gain:+.3f}"
                    + (
                        f" [{m['auc_minus_floor_low']:+.3f}, {m['auc_minus_floor_high']:+.3f}]"
                        if np.isfinite(m.get("auc_minus_floor_low", np.nan))
                        else ""
                    ),
                }
            )
    return pd.DataFrame(rows)


def tuning_tables(scan_results: list[ScanTableResults]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(grids, choices) of the tuned Table II: every grid of the protocol (row, field, candidates), and per scene and
    tuned row the chosen values with their validation score and interval beside the defaults' (the first candidate)."""
    from voxbench.scan.tuning import load_protocol, short_name

    protocol = load_protocol()
    grids = pd.DataFrame(
        [
            {"row": row, "field": short_name(f), "candidates (first: the default)": ", ".join(map(str, values))}
            for row, grid in protocol.grids().items()
            for f, values in grid.items()
        ]
    )
    choices = []
    for sr in scan_results:
        t = sr.tuning
        if t is None or t.borrowed_from or not len(t.scores):
            continue
        crit = t.criterion
        for row in t.chosen:
            g = t.scores[t.scores["row"] == row]
            chosen, default = g[g["chosen"]].iloc[0], g.iloc[0]
            choices.append(
                {
                    "scene": sr.name,
                    "row": row,
                    "chosen": t.setting_text(row),
                    f"val {crit.removesuffix('_m')} (cm)": f"{100 * chosen[crit]:.2f} [{100 * chosen[crit + '_low']:.2f}, "
                    f"{100 * chosen[crit + '_high']:.2f}]",
                    "default's (cm)": f"{100 * default[crit]:.2f}",
                    "candidates": len(g),
                    "frames": int(chosen["frames"]),
                }
            )
    return grids, pd.DataFrame(choices)


#: The paper's Table II findings, judged by the paired RMS-forward ratio (2-sigma + DNN) / (2-sigma) over frames:
#: (c) in the forest and residential scenes the DNN filter beats 2-sigma (the interval lies below 1); (d) in the
#: city it changes little (the interval holds 1); (e) its gain grows with speed and with foliage (a sweep's last
#: setting's interval lies wholly below its first's).
TABLE_II_FINDINGS = {
    "c": ("in the forest and residential scenes the DNN filter beats 2-sigma", ("forest", "residential")),
    "d": ("in the city the DNN filter changes little", ("city",)),
}


def paired_ratio(frames: pd.DataFrame, method: str, baseline: str, seed: int = 0) -> dict | None:
    """RMS forward of ``method`` over that of ``baseline`` on the frames both have, with a 95 % percentile bootstrap
    interval that draws the same frames for both (:func:`voxbench.evaluation.bootstrap_rms_ratio`, one group per
    frame); None when either row is missing or fewer than 2 frames are shared."""
    a = frames[frames["method"] == method].set_index("frame")["forward_m"]
    b = frames[frames["method"] == baseline].set_index("frame")["forward_m"]
    shared = a.index.intersection(b.index)
    if len(shared) < 2 or not (b.loc[shared] ** 2).sum() > 0:
        return None
    rng = np.random.default_rng(seed)
    return ev.bootstrap_rms_ratio(a.loc[shared].to_numpy(), b.loc[shared].to_numpy(), np.asarray(shared), rng)


def _row_at_iteration(sr: ScanTableResults, row: str, k: int) -> str:
    """The name of ``row``'s run at filter iteration ``k`` in this table: ``row`` itself where it runs there (its val
    choice, else ICET's 7), else its ``@ iteration k`` row."""
    from voxbench.scan.names import at_iteration

    own = DEFAULT_FILTER_ITERATION
    if sr.tuning is not None:
        own = sr.tuning.chosen.get(row, {}).get("filter_iteration", DEFAULT_FILTER_ITERATION)
    return row if k == own else at_iteration(row, k)


def _chosen_pair(sr: ScanTableResults) -> str | None:
    """``"2-sigma at 2, 2-sigma + DNN at 7"`` when the two filter rows run at different val-chosen iterations (their
    own comparison is then not one of the same-iteration pairs), else None."""
    from voxbench.scan.names import D2D_DNN, D2D_SIGMA2

    if sr.tuning is None:
        return None
    at = {
        r: sr.tuning.chosen.get(r, {}).get("filter_iteration", DEFAULT_FILTER_ITERATION) for r in (D2D_SIGMA2, D2D_DNN)
    }
    if at[D2D_SIGMA2] == at[D2D_DNN]:
        return None
    return f"2-sigma at {at[D2D_SIGMA2]}, 2-sigma + DNN at {at[D2D_DNN]}"


def table_ii_findings(scan_results: list[ScanTableResults], sweeps: dict[str, pd.DataFrame] | None = None) -> list[str]:
    """Findings (c), (d) and (e), each **holds** or **does not hold** with its interval (:data:`TABLE_II_FINDINGS`;
    sweeps: {name: the sweep's CSV as ``voxbench sweep`` wrote it})."""
    from voxbench.scan.names import D2D_DNN, D2D_SIGMA2, EARLY_FILTER_ITERATIONS

    by_scene = {base_name(sr.name): sr for sr in scan_results if not sr.control}
    out = []
    for letter, (claim, scenes) in TABLE_II_FINDINGS.items():
        parts = []
        for scene in scenes:
            sr = by_scene.get(scene)
            if sr is None:
                continue
            for k in dict.fromkeys((DEFAULT_FILTER_ITERATION, *EARLY_FILTER_ITERATIONS)):
                dnn, sigma2 = _row_at_iteration(sr, D2D_DNN, k), _row_at_iteration(sr, D2D_SIGMA2, k)
                m = paired_ratio(sr.frames, dnn, sigma2)
                if m is None:
                    continue
                holds = m["high"] < 1.0 if letter == "c" else m["low"] <= 1.0 <= m["high"]
                parts.append(
                    f"{sr.name} (both filters at iteration {k}): {m['ratio']:.2f} "
                    f"({m['low']:.2f} - {m['high']:.2f}, {m['n_groups']} frames) {_verdict(holds)}"
                )
            tuned = _chosen_pair(sr)
            if tuned is not None:
                m = paired_ratio(sr.frames, D2D_DNN, D2D_SIGMA2)
                if m is not None:
                    holds = m["high"] < 1.0 if letter == "c" else m["low"] <= 1.0 <= m["high"]
                    parts.append(
                        f"{sr.name} (each at its val iteration, {tuned}): {m['ratio']:.2f} "
                        f"({m['low']:.2f} - {m['high']:.2f}, {m['n_groups']} frames) {_verdict(holds)}"
                    )
        if parts:
            out.append(
                f"Finding ({letter}), {claim}: RMS forward of 2-sigma + DNN over 2-sigma, paired 95% interval over "
                "frames; "
                + "; ".join(parts)
                + ". Iteration 7 is the paper's; 2 and 4 are where the residual is still large."
            )
    for name, df in (sweeps or {}).items():
        dnn = df[df["method"] == "2sigma+dnn"].sort_values("value")
        if len(dnn) < 2 or dnn["ratio_to_2sigma"].isna().any():
            continue
        first, last = dnn.iloc[0], dnn.iloc[-1]
        holds = last["ratio_to_2sigma_high"] < first["ratio_to_2sigma_low"]
        out.append(
            f"Finding (e), the DNN filter's gain grows with {'speed' if name == 'speed' else 'foliage'} ({name} sweep, "
            f"{int(last['frames'])} frames a setting): 2-sigma + DNN over 2-sigma is {first['ratio_to_2sigma']:.2f} "
            f"({first['ratio_to_2sigma_low']:.2f} - {first['ratio_to_2sigma_high']:.2f}) at {first['value']:g} and "
            f"{last['ratio_to_2sigma']:.2f} ({last['ratio_to_2sigma_low']:.2f} - {last['ratio_to_2sigma_high']:.2f}) at "
            f"{last['value']:g}: {_verdict(bool(holds))} (it holds when the last setting's interval lies below the first's)."
        )
    return out


def _md(df: pd.DataFrame, index: bool = False) -> str:
    if not len(df):
        return "(none)"
    return df.to_markdown(index=index, floatfmt=".2f").replace(" nan ", "  -  ")
