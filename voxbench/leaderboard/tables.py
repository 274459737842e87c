"""The leaderboard's tables: ``results.csv`` and the README's Table I, ratio, ROC, by-cause, floor and seed tables and
sentences, from :class:`~voxbench.leaderboard.scoring.DatasetResults` (Table II's are in
:mod:`voxbench.leaderboard.scan_tables`)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from voxbench.leaderboard.scoring import DatasetResults, _ratio_items
from voxbench.leaderboard.suite import (
    FAR_FLOOR_AUC,
    FAR_RMS_FACTOR,
    FINDING_RULES,
    FLOOR,
    FINDINGS,
    PAPER_TABLE_I,
    RATIO_AXES,
    RATIO_D2D,
    TRACKS,
    TRANSLATION_ROWS,
    floor_of,
    track_of,
)
from voxbench.leaderboard.table_ii import ScanTableResults


def _cm(v) -> float:
    return round(100 * float(v), 2)


def _submission_row(s: dict) -> str:
    """A submission's row in the tables: ``submission: <name>``, never a baseline's."""
    return f"submission: {s['name']}"


def _ranked_by_track(rows: list[dict], key: str, *, higher_is_better: bool) -> list[dict]:
    """``rows`` (dicts with ``dataset``, ``track`` and ``estimator`` / ``detector``) ordered by dataset, then track
    (:data:`TRACKS` order), with ``rank`` within each (dataset, track) by ``key``; a row marked ``(not ranked)`` or
    without a finite ``key`` gets ``-`` and goes last."""
    order = {t: i for i, t in enumerate(TRACKS)}
    datasets = list(dict.fromkeys(r["dataset"] for r in rows))
    out = []
    for dataset in datasets:
        mine = [r for r in rows if r["dataset"] == dataset]
        for track in sorted({r["track"] for r in mine}, key=lambda t: order.get(t, len(order))):
            group = [r for r in mine if r["track"] == track]
            name = "estimator" if "estimator" in group[0] else "detector"
            ranked = [r for r in group if "(not ranked)" not in r[name] and np.isfinite(r.get(key, np.nan))]
            ranked.sort(key=lambda r: -r[key] if higher_is_better else r[key])
            for i, r in enumerate(ranked):
                r["rank"] = str(i + 1)
            rest = [r for r in group if r not in ranked]
            for r in rest:
                r["rank"] = "-"
            out += ranked + rest
    return out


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
    rows = _scan_table_rows(scan_results)
    for r in results:
        common = {"dataset": r.name, "dataset_id": r.dataset_id, "content_hash": r.content_hash}
        rows += _metric_rows(r) + _band_rows(r, common) + _seed_rows(r, common) + _class_bootstrap_rows(r)
    rows += _submission_rows(submissions)
    return pd.DataFrame(
        rows,
        columns=["dataset", "dataset_id", "content_hash", "kind", "estimator", "metric", "value", "ci_low", "ci_high"],
    )


def _scan_table_rows(scan_results: list[ScanTableResults]) -> list[dict]:
    """results.csv's Table II rows (kind ``scan_table``): each method's frames and summary statistics."""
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
    return rows


def _metric_rows(r: DatasetResults) -> list[dict]:
    """results.csv's translation and detection rows of one dataset."""
    rows = []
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
    return rows


def _band_rows(r: DatasetResults, common: dict) -> list[dict]:
    """results.csv's per-band rows of one dataset (kind ``band:<band>``): RMS, AUC and the gains over the floor."""
    rows = []
    for band, rec in r.bands.items():
        for est, m in rec["translation"].items():
            for metric in ("rms_compact_m", "rms_full_m"):
                rows.append({**common, "kind": f"band:{band}", "estimator": est, "metric": metric, "value": m[metric]})
        for est, g in rec["gain"].items():
            if "note" not in g:
                rows.append(_gain_row(common, band, f"{floor_of(est)} / {est}", "rms_ratio_compact", g["ratio"], g))
        for det, m in rec["detection"].items():
            if "auc" in m:
                rows.append({**common, "kind": f"band:{band}", "estimator": det, "metric": "auc", "value": m["auc"]})
        for det, g in rec["auc_gain"].items():
            if "note" not in g:
                rows.append(_gain_row(common, band, f"{det} - {floor_of(det)}", "auc_difference", g["difference"], g))
    return rows


def _seed_rows(r: DatasetResults, common: dict) -> list[dict]:
    """results.csv's rows of the learned rows' training seeds (kind ``seed``)."""
    rows = []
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
    return rows


def _class_bootstrap_rows(r: DatasetResults) -> list[dict]:
    """results.csv's D2D / PointNet ratio rows of one dataset (kind ``class_bootstrap``) with their intervals."""
    rows = []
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
    return rows


def _submission_rows(submissions: list[dict]) -> list[dict]:
    """results.csv's rows of the submissions (kind ``submission``)."""
    rows = []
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
    return rows


def data_source(r: DatasetResults) -> str:
    """Which file a dataset's test split was scored from: ``canonical release <sha256, 12 digits>`` when from its
    fetched canonical release (``voxbench fetch``, ``<data folder>/releases/``:
    :func:`~voxbench.leaderboard.scoring.evaluation_file`), else ``regenerated`` (the dataset generated here from its
    recipe, with the CPU kind it was generated on: ``regenerated on x86_64 AVX2``), followed by why a fetched release
    was not used when one was (another definition)."""
    if r.release:
        return f"canonical release {r.release['entry']['sha256'][:12]}"
    where = f"regenerated on {r.cpu.split(' (')[0]}" if r.cpu else "regenerated"
    return f"{where} ({r.release_note})" if r.release_note else where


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
    table.index = [
        f"{n} (not ranked)" if n == "oracle" else f"{n} (scan track)" if track_of(n) == "scan" else n
        for n in table.index
    ]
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
    submission a row of its own (:func:`_submission_row`); ranked by compact RMS within each track
    (:func:`~voxbench.leaderboard.suite.track_of`: a per-voxel estimator is never ranked under a frame-solving one)."""
    rows = []
    for r in results:
        entries = [(est, r.translation[est], track_of(est)) for est in TRANSLATION_ROWS if est in r.translation]
        entries += [
            (_submission_row(s), s["metrics"], track_of("", s.get("context", "voxel")))
            for s in submissions
            if s.get("metrics") and s["dataset"] == r.name and "rms_full_m" in s["metrics"]
        ]
        entries += [("oracle", r.translation["oracle"], "voxel")] if "oracle" in r.translation else []
        for est, m, track in entries:
            rows.append(
                {
                    "dataset": r.name,
                    "track": track,
                    "estimator": f"{est} (not ranked)" if est == "oracle" else est,
                    **{head: _cm(m[key]) if key in m else np.nan for head, key in TABLE_I_COLUMNS},
                }
            )
    rows = _ranked_by_track(rows, "RMS compact", higher_is_better=False)
    columns = ["dataset", "track", "rank", "estimator", *(head for head, _ in TABLE_I_COLUMNS)]
    return pd.DataFrame(rows).reindex(columns=columns)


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
    """AUC, AP, TPR at 1%/5% FPR and the 5%-false-alarm trade-off, per dataset and detector, ranked by AUC within
    each track (a submission's track is its estimator's context)."""
    rows = []
    for r in results:
        for det, m in r.detection.items():
            track = track_of(det, r.contexts.get(det))
            if "note" in m:
                rows.append({"dataset": r.name, "track": track, "detector": det, "note": m["note"]})
                continue
            rows.append(
                {
                    "dataset": r.name,
                    "track": track,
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
    rows = _ranked_by_track(rows, "AUC", higher_is_better=True)
    columns = ["dataset", "track", "rank", "detector", "note", "biased share", "AUC", "AP", "TPR@1%FPR", "TPR@5%FPR"]
    columns += ["threshold@5%FA", "missed@5%FA"]
    return pd.DataFrame(rows).reindex(columns=[c for c in columns if any(c in r for r in rows)])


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
                    "track": track_of(est),
                    "estimator": f"{est} (not ranked)" if est == "oracle" else est,
                    "RMS compact (cm)": _cm(m["rms_compact_m"]),
                    "RMS norm (cm)": _cm(m["rms_full_m"]),
                    "floor / row": "-",
                    "95% interval": "-",
                    "verdict": "the floor" if est == floor_of(est) else "-",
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
                            "track": track_of(det),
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
                    "track": track_of(det),
                    "detector": det,
                    "AUC": round(m["auc"], 3),
                    "TPR@5%FPR": round(m["tpr_at_fpr_0.05"], 3),
                    "AUC - floor": "-",
                    "95% interval": "-",
                    "verdict": "the floor" if det == floor_of(det) else "-",
                }
                if gain is not None and "note" not in gain:
                    row["AUC - floor"] = f"{gain['difference']:+.3f}"
                    row["95% interval"] = f"{gain['low']:+.3f} - {gain['high']:+.3f}"
                if gain is not None:
                    row["verdict"] = _clears(gain, 0.0)
                rows.append(row)
    columns = ["dataset", "band", "tasks", "biased", "track", "detector", "AUC", "TPR@5%FPR", "AUC - floor"]
    columns += ["95% interval"]
    return pd.DataFrame(rows, columns=[*columns, "verdict"])


def separation_sentences(results: list[DatasetResults]) -> list[str]:
    """Per scene, whether its far band tells per-voxel estimators apart: the floor's compact RMS at least
    :data:`~voxbench.leaderboard.suite.FAR_RMS_FACTOR` times the best per-voxel translation row's, and the floor detector's AUC
    at most :data:`~voxbench.leaderboard.suite.FAR_FLOOR_AUC`."""
    out = []
    for r in results:
        far = r.bands.get("far")
        if far is None:
            continue
        rms = {
            k: v["rms_compact_m"]
            for k, v in far["translation"].items()
            if k in TRANSLATION_ROWS and k != FLOOR and track_of(k) == "voxel"
        }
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


def _md(df: pd.DataFrame, index: bool = False) -> str:
    if not len(df):
        return "(none)"
    return df.to_markdown(index=index, floatfmt=".2f").replace(" nan ", "  -  ")
