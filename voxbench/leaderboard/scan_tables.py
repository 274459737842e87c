"""The README's Table II tables and sentences: the table itself with each row's setting, the peers left out, the
control's NEES, the ranked rows beside the peers, the odometry, the moving-voxel detection, the tuning and the
findings, all from :class:`~voxbench.leaderboard.table_ii.ScanTableResults`."""

from __future__ import annotations

import numpy as np
import pandas as pd

from voxbench import evaluation as ev
from voxbench.scan.settings import DEFAULT_FILTER_ITERATION
from voxbench.leaderboard.suite import (
    BOOTSTRAP_SEED,
    HONEST_NEES,
    PAPER_TABLE_II,
    base_name,
)
from voxbench.leaderboard.table_ii import ScanTableResults

from voxbench.leaderboard.tables import _cm, _verdict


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


#: The bar Table II is held to: the best ranked D2D row's RMS forward error within this factor of the best tuned peer's.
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
