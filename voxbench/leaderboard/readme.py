"""The leaderboard's ``README.md``, written from the results (nothing typed by hand), and its plots."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

import voxbench
from voxbench import evaluation as ev
from voxbench.leaderboard.scoring import DatasetResults
from voxbench.leaderboard.suite import (
    BOOTSTRAP_SEED,
    KITTI_URL,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    SEMANTIC_KITTI_URL,
    SWEEPS,
    _shown,
)
from voxbench.leaderboard.table_ii import ScanTableResults
from voxbench.leaderboard.tables import (
    _cm,
    _md,
    _md_text,
    cause_rows,
    dataset_rows,
    finding_sentences,
    floor_detection_rows,
    floor_translation_rows,
    ratio_rows,
    roc_rows,
    seed_rows,
    separation_sentences,
    table_i,
    table_i_axes,
)
from voxbench.leaderboard.scan_submissions import scan_submission_lines
from voxbench.leaderboard.scan_tables import (
    control_sentences,
    missing_peer_lines,
    peer_comparison_sentences,
    table_ii_findings,
    table_ii,
    tuning_tables,
    moving_detection_table,
    odometry_table,
)


def kitti_section(results: list[DatasetResults]) -> list[str]:
    """The README's KITTI section: what the KITTI rows are when a run had them, else how to get KITTI and add them."""
    from voxbench.scan.peers import KISS_PIPELINE_ROW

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
            "sequence (its prediction from the identity, not the pair's `T_init`).",
            "",
        ]
    return lines + [
        "Not in this run: KITTI cannot be downloaded here. With KITTI odometry's velodyne laser data (80 GB) and "
        f"ground-truth poses from {KITTI_URL} unpacked into one folder `DIR` (`DIR/sequences/00/velodyne/000000.bin`, "
        "`DIR/sequences/00/calib.txt`, `DIR/poses/00.txt`; SemanticKITTI's `labels/` from "
        f"{SEMANTIC_KITTI_URL} optional), `voxbench leaderboard --kitti DIR` generates `voxbench/kitti-v3` from "
        "`generators/kitti.toml` (train 00-07, val 08, test 09-10; `--quick`: `kitti-mini.toml`), trains or loads its "
        "PointNet, and adds a `kitti` column to the Table I tables (the paper's third row) and a `kitti` scene to "
        "Table II (D2D with each voxel filter, the peers, and KISS-ICP's own pipeline on the test sequences); "
        "`--kitti-sequences 09 10` picks the test sequences. Sequences 11-21 have no poses: their tasks cannot be "
        "labelled.",
        "",
    ]


def roc_curves_path(results, out: Path) -> Path:
    from voxbench.plots.leaderboard import roc_curves

    return _plot(out, "roc.png", roc_curves, results)


def _plot(out: Path, filename: str, draw, arg) -> Path:
    """``draw(arg, out/plots/filename)`` (a function of :mod:`voxbench.plots`); the path."""
    path = out / "plots" / filename
    draw(arg, path)
    return path


def table_ii_section(
    scan_results: list[ScanTableResults], sweeps: dict | None = None, submission_lines: list[str] = ()
) -> list[str]:
    """The README's Table II section: how the pairs are made and solved, each recipe's compensation,
    the table (D2D rows beside the peers'), the submissions' rows (``submission_lines``), the peers not installed,
    the control's NEES and the paper's figures."""
    lines = _table_ii_intro()
    if not scan_results:
        return lines + ["(no scene recipe in this run)", ""]
    lines += _table_ii_tables(scan_results) + list(submission_lines)
    lines += _odometry_lines(scan_results) + _moving_detection_lines(scan_results) + _tuning_lines(scan_results)
    return lines + _table_ii_closing(scan_results, sweeps)


def _table_ii_intro() -> list[str]:
    """Table II's opening paragraphs: how the pairs are made and solved, the tuning, the times, the NEES."""
    from voxbench.leaderboard.suite import FULL_SCAN_FRAMES
    from voxbench.scan.peers import KISS_PIPELINE_ROW
    from voxbench.scan.rows import ODOMETRY_WARMUP_FRAMES

    lines = [
        "## Table II analog: scan registration with voxel rejection, beside the peers",
        "",
        "Every row registers the same test scan pairs (the first "
        f"{FULL_SCAN_FRAMES} of each scene in the full run, `--scan-frames all` for every one; the frames column below "
        "says how many) from the same initial estimate `T_init` (the true pose composed "
        "with the recipe's scan-level perturbation, σ 20 cm across and along, 0.5° of yaw) and is scored against the true "
        "pose: forward (x), translation and rotation error, RMS over frames. The pairs are regenerated from the recipe "
        "(`voxbench.tasks.scan_pair`) and each is checked against the stored dataset (the frames table's poses, the "
        "voxels kept, their counts and means) before it is solved (`voxbench.scan.table`). D2D rows are ICET's solver "
        "re-binning the new scan into the keyframe's voxels at every step (`voxbench.scan.icet.solve_scan_points`), "
        "the voxel filter run once on the voxels as re-binned there: no rejection, 2-sigma, 2-sigma + DNN "
        "(the hybrid filter around the dataset's PointNet), ICET's moving-object test (from its iteration 4) + 2-sigma, "
        "a Geman-McClure kernel that re-weights every step on the voxels' compact residuals, the consensus test for "
        "moving actors at `T_init` as a pre-filter before the first step (`D2D consensus`: alone, before 2-sigma, "
        "before 2-sigma + DNN, and with the kernel; see the detection task below), and the oracle, which "
        "rejects the voxels whose D2D estimate is biased there by more than the dataset's 5 cm threshold, from the "
        "truth (an upper bound, not ranked). `T_init (no registration)` is the floor: the initial estimate itself. Peers: small_gicp GICP and VGICP on each pair, and KISS-ICP as an "
        "odometry over the sequence (its own prediction, adaptive threshold and local map, started with the first "
        "pair's `T_init` as its motion), scored on its relative pose over each pair; its first "
        f"{ODOMETRY_WARMUP_FRAMES} frames, where its map and threshold warm up, are a row of their own. KISS-ICP on a "
        "single pair is not a row: it registers against a map of one scan, most of it ground rings that move with the "
        "sensor, which is not what KISS-ICP is for.",
        "",
        "**Every setting is chosen on the validation split, then fixed** (`voxbench/scan/tuning.toml`, `voxbench.scan.tuning`): "
        "each row's grid below is run on the scene's val pairs and the lowest RMS translation error wins, unless "
        "the default (listed first) lies inside the winner's 95% interval over the frames, when the default stays; "
        "the static control takes the choice of the scene it controls. The `setting` column says where each row's settings come from. Each tuned peer also runs with "
        "`voxbench/scan/peers.toml`'s defaults (`(defaults)`, made for a 100 m KITTI sensor) so the two can be compared; "
        "the filter rows run at the iteration chosen on val, and at the other iterations as unranked "
        "`@ iteration k` rows. A comparison (below) ranks only the rows whose settings were fixed before the test "
        "frames. Times are per pair on one thread (D2D: the keyframe's voxelisation and the solve; peers: "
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
    return lines


def _table_ii_tables(scan_results: list[ScanTableResults]) -> list[str]:
    """The recipes of the run (compensation, frames, control) and Table II itself."""
    lines = [
        _md(
            pd.DataFrame(
                [
                    {
                        "recipe": sr.name,
                        "dataset": sr.dataset_id,
                        "motion compensation": sr.compensation,
                        "frames": int(sr.frames["frame"].nunique()),
                        "control": "yes" if sr.control else "",
                    }
                    for sr in scan_results
                ]
            )
        ),
        "",
        _md(table_ii(scan_results)),
        "",
    ]
    return lines


def _odometry_lines(scan_results: list[ScanTableResults]) -> list[str]:
    """The odometry runs scored over the whole test sequences, or nothing."""
    lines = []
    odometry = odometry_table(scan_results)
    if len(odometry):
        lines += [
            "### Odometry over the whole test sequences",
            "",
            "The odometry rows above score each pair's relative pose; here the same runs are scored as published "
            "odometry is: evo's APE (absolute translation, no alignment, both trajectories from the first scan) and "
            "RPE (translation over one-scan steps), and the KITTI devkit's relative translation error (the mean, over "
            "segments of 100-800 m of true path starting every 10 scans, of the segment's end-point error over its "
            "length). Warm-up included: this is the whole run.",
            "",
            _md(odometry),
            "",
        ]
    return lines


def _moving_detection_lines(scan_results: list[ScanTableResults]) -> list[str]:
    """The moving-voxel detection task, or nothing."""
    lines = []
    detection = moving_detection_table(scan_results)
    if len(detection):
        from voxbench.scan.moving import DETECTION_RESAMPLES, MOVING_SHARE_LABEL

        lines += [
            "### Moving voxels as a detection task",
            "",
            "Which voxels hold a moving actor, decided before any step of the solve (`voxbench.scan.moving`), scored "
            "against the stored moving share on the voxels of the test pairs above: a voxel is moving when at least "
            f"{MOVING_SHARE_LABEL:g} of its returns (both scans) hit a moving actor. The consensus fits, per pair, the "
            "rigid motion the voxels agree on at `T_init` (one vote per voxel, Cauchy-weighted) and scores each voxel "
            "by its compact residual from it; its floor is ICET's moving-object test as a score (the largest compact "
            "residual at `T_init`, no fit). Point IoU follows SemanticKITTI's moving-object convention (a flagged "
            "voxel marks all its returns moving). The scan track's bias detectors (`sigma2`, `frame_solve`) are scored "
            "on the same voxels: this is the scan track's detection task that is not saturated. Intervals: 95% "
            "percentile bootstraps over the scan pairs "
            f"({DETECTION_RESAMPLES} resamples; the AUC difference paired, {ev.DEFAULT_BOOTSTRAP_RESAMPLES}). The "
            "`D2D consensus` rows of Table II use the consensus as a pre-filter at the val-chosen threshold.",
            "",
            _md(detection),
            "",
        ]
    return lines


def _tuning_lines(scan_results: list[ScanTableResults]) -> list[str]:
    """The validation grids and choices, or nothing."""
    lines = []
    grids, choices = tuning_tables(scan_results)
    if len(choices):
        lines += ["### Tuning on the validation split", "", _md(grids), "", _md(choices), ""]
        lines += [
            "Every candidate's validation score: `tuning/<dataset>.json` (reused by the next run when the protocol and "
            "the dataset are the same).",
            "",
        ]
    return lines


def _table_ii_closing(scan_results: list[ScanTableResults], sweeps: dict | None) -> list[str]:
    """The peers not installed, the comparisons and the controls' NEES, the findings and the paper's numbers."""
    lines = []
    missing = missing_peer_lines(scan_results)
    lines += missing + ([""] if missing else [])
    for sentence in peer_comparison_sentences(scan_results) + control_sentences(scan_results):
        lines += [sentence, ""]
    for sentence in table_ii_findings(scan_results, sweeps):
        lines += [sentence, ""]
    lines += [
        "Per-frame rows: `scan_table.csv`.",
        "",
        "Paper (Table II, KITTI, cm of RMS forward error, none / 2-sigma / 2-sigma + DNN): "
        + ", ".join(f"{k} {v}" for k, v in PAPER_TABLE_II.items())
        + ".",
        "",
    ]
    return lines


def _sweep_tables(out: Path) -> dict:
    """{sweep name: its CSV} for the sweeps ``voxbench sweep`` wrote under ``out/sweeps/``."""
    found = {name: Path(out) / "sweeps" / f"{name}.csv" for name in SWEEPS}
    return {name: pd.read_csv(path) for name, path in found.items() if path.is_file()}


def sweeps_section(out: Path) -> list[str]:
    """The speed and foliage sweeps (findings (d) and (e)) as ``voxbench sweep`` last wrote them under
    ``out/sweeps/``: their tables (95% bootstrap intervals over frames) and plots; nothing when absent."""
    found = [name for name in SWEEPS if (Path(out) / "sweeps" / f"{name}.md").is_file()]
    if not found:
        return []
    lines = [
        "## Sweeps: the filters' gain against speed and foliage",
        "",
        "Written by `voxbench sweep speed` and `voxbench sweep foliage` (`sweeps/`: CSV per frame and per row).",
        "",
    ]
    for name in found:
        text = (Path(out) / "sweeps" / f"{name}.md").read_text().strip()
        lines += [text.replace("](", "](sweeps/").replace("](sweeps/http", "](http"), ""]
    return lines


#: What the quick page says first: its findings are a check that the pipeline runs, not results.
SMOKE_CHECK_NOTE = (
    "**A smoke check on the `-mini` datasets, not a result.** They hold a few hundred tasks each, and their shipped "
    "checkpoints were trained briefly on them: the tables show that every stage runs and what its numbers look like "
    "here; where a sentence below says whether one of the paper's findings is seen, it says it of these minis only. "
    "The verdicts are the full run's (`voxbench leaderboard`, the committed `leaderboard/README.md`)."
)


def as_smoke_check(lines: list[str]) -> list[str]:
    """The quick page's lines: :data:`SMOKE_CHECK_NOTE` after the title, and no bold verdict ("**holds**",
    "**does not hold**") but what was seen on the minis."""
    out = [
        line.replace("**does not hold**", "not seen on these minis").replace("**holds**", "seen on these minis")
        for line in lines
    ]
    return [*out[:2], SMOKE_CHECK_NOTE, "", *out[2:]]


def write_readme(
    out: Path,
    results,
    submissions,
    rejected,
    plots: dict,
    *,
    quick: bool,
    seconds: float,
    scan_results: list[ScanTableResults] = (),
    scan_frames: int | None = None,
    stages: dict[str, float] | None = None,
    workers: int = 1,
    scan_submissions: list = (),
    options: str = "",
) -> Path:
    """Write the leaderboard's README.md from the results (nothing typed by hand). stages: {stage: seconds} of the
    run, said beside its time; workers: the processes it ran on; scan_submissions: the submissions' Table II rows
    (:func:`~voxbench.leaderboard.scan_submissions.rescore_scan_submissions`), after Table II; options: the other
    command-line options of the run, as typed (``" --ablations"``)."""
    lines = [
        *_header_lines(
            quick=quick, seconds=seconds, scan_frames=scan_frames, stages=stages, workers=workers, options=options
        ),
        *_reuse_lines(scan_results),
        *_dataset_lines(results),
        *_table_i_lines(results, submissions),
        *_detection_lines(results),
        *table_ii_section(scan_results, _sweep_tables(out), scan_submission_lines(scan_submissions)),
        *kitti_section(results),
        *sweeps_section(out),
        *_provenance_lines(results, scan_results),
        *_submission_lines(out, submissions, rejected),
        *_plot_lines(plots),
    ]
    if quick:
        lines = as_smoke_check(lines)
    from voxbench.data.locks import write_text_atomically

    return write_text_atomically(out / "README.md", "\n".join(lines) + "\n")


def _reuse_lines(scan_results) -> list[str]:
    """Which of Table II's rows this run read back from the rows cache (:mod:`voxbench.scan.row_cache`)."""
    parts = []
    for sr in scan_results:
        for what, (reused, computed) in getattr(sr, "reuse", {}).items():
            parts.append(f"{sr.name} {what} {reused:,} of {reused + computed:,}")
    if not parts:
        return []
    return [
        "Table II's rows read back from the rows cache (the same method, settings, code, recipe and dataset as when "
        "they were computed; `voxbench.scan.row_cache`), the rest computed in this run: " + ", ".join(parts) + ".",
        "",
    ]


def _header_lines(
    *,
    quick: bool,
    seconds: float,
    scan_frames: int | None,
    stages: dict[str, float] | None,
    workers: int,
    options: str = "",
) -> list[str]:
    """The README's title and how it was made: the command, the version, the time by stage."""
    command = (
        "voxbench leaderboard"
        + (" --quick" if quick else "")
        + (f" --scan-frames {scan_frames or 'all'}" if scan_frames is not None else "")
        + f" --workers {workers}"
        + options
    )
    where = f" ({', '.join(f'{k} {v / 60:.1f}' for k, v in stages.items())})" if stages else ""
    return [
        "# voxbench leaderboard",
        "",
        f"Generated by `{command}` (voxbench {voxbench.__version__}) in {seconds / 60:.1f} min{where}. "
        "Every number below is computed from predictions on the test splits; rebuild with the same command "
        "(any number of workers gives the same numbers, but for the times: each method is timed on one thread"
        + (f", in one of {workers} processes side by side" if workers > 1 else "")
        + ").",
        "",
    ]


def _dataset_lines(results) -> list[str]:
    """The datasets scored and where their test splits came from."""
    return [
        "## Datasets",
        "",
        _md(dataset_rows(results)),
        "",
        "`data`: which file the test split was scored from: `canonical release` (with the file's sha256) when from "
        "the dataset's release fetched into the data folder's `releases/` (`voxbench fetch`, unchanged since), "
        "`regenerated on <CPU kind>` when from the dataset generated here from its recipe (the architecture and vector "
        "width its kernels ran with: see docs/reproducibility.md for what is the same across kinds); training, fitting and tuning (train "
        "and val) always use the generated dataset. `content hash` is that of the file scored.",
        "A fetched release whose definition digest differs from the generated dataset's (another recipe or "
        "generator version) is not used: its test split would be another dataset's.",
        "",
    ]


def _table_i_lines(results, submissions) -> list[str]:
    """Table I: per-voxel RMS translation error, the floors and bands, the seeds, the object ratios and the findings."""
    return [
        "## Table I analog: per-voxel RMS translation error (cm)",
        "",
        "Error `e = x - t_true` (keyframe frame, z up): RMS of its norm, of its horizontal part `(e_x, e_y)`, per axis, "
        "and compact `|L U^T e|` (ambiguous axes masked). `mean_d2d` is the D2D estimate from all of the voxel's points "
        "(what a D2D solver uses: its error is bias), `mean_d2d_sampled` from the N points the learned estimators see "
        "(the paper's D2D); `prior` predicts the training set's mean translation: an estimator that does not beat it, "
        "axis by axis, has learned the motion prior, not geometry.",
        "",
        "Rows are ranked by compact RMS within their **track**, the estimator's `context`: a `voxel` estimator sees "
        "one voxel's points; a `scan` estimator sees the whole frame and can solve it, which a per-voxel one cannot, "
        "so the two are never ranked together. Each track has its floor: `zero` for `voxel`, `frame_solve` for `scan` "
        "(`baselines/frame_solve`: each voxel's translation read off the frame's rigid D2D solve with every voxel).",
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
        "### Floors and placement bands",
        "",
        "`zero` is the floor (`baselines/zero`: translation 0, so its error is the truth itself). A scene's tasks are cut "
        "at placements drawn per scan pair across a solve (the frames table's `placement_sigma_m`: the scan-level "
        "error's distribution times a factor log-uniform over 0.05-1, so 1-20 cm across): "
        + ", ".join(
            f"`{k}` " + (f"{lo * 100:g}-{hi * 100:g} cm" if np.isfinite(hi) else f"above {lo * 100:g} cm")
            for k, (lo, hi) in ev.PLACEMENT_BANDS_M.items()
        )
        + f". `floor / row` is RMS(floor) / RMS(row) of the compact error, above 1 when the row beats the floor; its "
        f"interval is a percentile bootstrap over scan pairs (scenes) or object classes, {ev.DEFAULT_BOOTSTRAP_RESAMPLES} "
        f"resamples, seed {BOOTSTRAP_SEED} (`voxbench.leaderboard.scoring.band_scores`). A row helps only where the "
        "interval clears 1.",
        "",
        _md(floor_translation_rows(results)),
        "",
        "### Learned rows over training seeds",
        "",
        "The PointNet row above is seed 0 (`baselines/pointnet/weights/`); the others are `baselines/pointnet/seeds/"
        "seed-K/` (`voxbench train baselines/pointnet --seed K`). Mean ± standard deviation over the seeds, on the same "
        "test split; the budget each seed had is in the last columns (the same for every seed of a dataset).",
        "",
        _md(seed_rows(results)),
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
    ]


def _detection_lines(results) -> list[str]:
    """The bias detection tables: ROC, the floor by band, the separation sentences, by cause."""
    return [
        "## Bias detection",
        "",
        "A voxel is biased when `|L U^T (d2d_full - t_true)| > 5 cm`. `hybrid_filter` scores the monitor statistic "
        "`|L U^T (x_PointNet - d2d_full)|`; `sigma2` the normalised residual after a preliminary scan solve; "
        "`frame_solve` the compact residual left by the frame solve. Ranked by AUC within each track. The scan "
        "track's bias detection is close to saturated by construction: a frame solve recovers `t_true` to a few "
        "millimetres, and the label is `|L U^T (d2d_full - t_true)|`, so any scan-context detector nearly reads it. "
        "The scan track's detection task is therefore the moving-voxel task of Table II (below), where the scan "
        "track's detectors are scored beside the consensus and its floor and nothing is near saturation.",
        "",
        _md(roc_rows(results)),
        "",
        "`zero` is the floor here too: it scores `|L U^T d2d_full|`, how far D2D moves the voxel, the detector that "
        "uses no estimator (the hybrid filter's statistic with the estimate 0). By band, with `AUC - floor` and its "
        "paired 95% bootstrap interval over scan pairs or classes (`voxbench.evaluation.bootstrap_auc_difference`):",
        "",
        _md(floor_detection_rows(results)),
        "",
        *[line for sentence in separation_sentences(results) for line in (sentence, "")],
        "`threshold@5%FA` is in the detector's own unit (m for the monitor statistic, a z-score for 2-sigma); "
        "`missed@5%FA` is the share of biased voxels kept at that threshold (the paper's Fig. 2 trade-off).",
        "",
        "### By cause (hybrid filter AUC, PointNet compact RMS; per class in `by_group.csv`)",
        "",
        _md(cause_rows(results)),
        "",
    ]


def _provenance_lines(results, scan_results: list[ScanTableResults]) -> list[str]:
    """Where each learned baseline and Table II's DNN filter came from."""
    lines = ["## Provenance of the learned baselines", ""]
    for r in results:
        for est, text in r.provenance.items():
            lines.append(f"- {r.name} / {est}: {text}")
    for sr in scan_results:
        if sr.dnn:
            lines.append(f"- {sr.name} / Table II's DNN filter: {sr.dnn}")
    return lines


def _submission_lines(out: Path, submissions, rejected) -> list[str]:
    """The submissions re-scored (or how to make one) and the rejected ones."""
    lines = ["", "## Submissions", ""]
    lines += [
        f"Read from `{_shown(out / 'submissions')}/`: `voxbench evaluate` writes a `-mini` dataset's submission to "
        "`leaderboard/quick/submissions/` (read by `voxbench leaderboard --quick`), any other's to "
        "`leaderboard/submissions/` (read by `voxbench leaderboard`). Each is re-scored on the test split from its "
        "predictions and is a row `submission: <name>` of the Table I tables, never a baseline's.",
        "",
    ]
    if submissions:
        lines.append(
            _md(
                pd.DataFrame(
                    [
                        {
                            "name": s["name"],
                            "dataset": s["dataset_id"],
                            "RMS compact (cm)": _cm(s["metrics"]["rms_compact_m"])
                            if "rms_compact_m" in s["metrics"]
                            else None,
                            "AUC": round(s["metrics"]["auc"], 3) if "auc" in s["metrics"] else None,
                            "parameters": s.get("parameters"),
                        }
                        for s in submissions
                    ]
                )
            )
        )
    else:
        lines.append("None yet: `voxbench evaluate --estimator SPEC --data FILE` writes one.")
    for r in rejected:
        lines.append(f"- rejected: {_md_text(r.folder)}: {_md_text(r.reason)}")
    return lines


def _plot_lines(plots: dict) -> list[str]:
    """The plots, each under its title."""
    lines = ["", "## Plots", ""]
    for title, path in plots.items():
        lines += [f"### {title}", "", f"![{title}](plots/{path.name})", ""]
    return lines
