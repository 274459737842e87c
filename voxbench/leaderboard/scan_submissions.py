"""Table II for any estimator: ``voxbench evaluate --scan-table`` runs a plug-in as the voxel filter of a scene's test
scan pairs and writes its rows into its submission folder; the leaderboard re-scores them from their poses.

The plug-in takes the DNN filter's place in the rows where that makes sense (:data:`ROLES`):

- with a ``translation``: ``2-sigma + DNN`` (2-sigma AND the monitor test ``|L U^T (x - d2d_full)| <= T``) and
  ``consensus + 2-sigma + DNN`` (the consensus test at ``T_init`` first), each against the baseline DNN row;
- with a ``bias_score``: ``filter`` (keep the voxels scoring at most ``T``) and ``consensus + filter``.

``T`` is picked on the validation split for 5 % false alarms (as the hybrid filter's); the filter iteration and the
consensus threshold are the DNN and consensus rows' choices on validation (``<leaderboard>/tuning/<scene>.json``),
or their defaults when no tuning is there. The estimator is loaded by its spec in every worker, so anything ``load``
finds (a folder, ``module:attr``, an entry point) runs there; one that raises or predicts NaN or a wrong shape
stops the run with :class:`PluginFailed` naming it and the frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from voxbench.data import open_dataset
from voxbench.scan import names

#: The per-frame rows and the poses of a submission's Table II, in its folder.
SCAN_ROWS_FILE = "scan_table.csv"
SCAN_POSES_FILE = "scan_poses.npz"
#: The false-alarm rate on the validation split the plug-in's threshold is picked for (the hybrid filter's).
TARGET_FPR = 0.05

#: (role, what the plug-in must predict, whether 2-sigma runs with it, whether the consensus test runs first, the
#: baseline row its paired ratio is taken against).
ROLES = (
    ("2-sigma + DNN", "translation", True, False, names.D2D_DNN),
    ("consensus + 2-sigma + DNN", "translation", True, True, names.D2D_CONSENSUS_DNN),
    ("filter", "bias_score", False, False, names.D2D_DNN),
    ("consensus + filter", "bias_score", False, True, names.D2D_CONSENSUS_DNN),
)


class PluginFailed(ValueError):
    """A plug-in estimator raised, or predicted NaN or a wrong shape, inside Table II; the message names it."""


def submission_row(name: str, role: str) -> str:
    """A submission's Table II row name: ``"submission: mynet (2-sigma + DNN)"``."""
    return f"submission: {name} ({role})"


_LOADED: dict = {}


@dataclass(frozen=True)
class PluginFilter:
    """A picklable voxel-filter factory (``factory(pair) -> filter``) of a plug-in estimator: loaded by ``spec`` for
    the dataset at ``dataset`` once per process; ``kind`` is what it is tested on (``translation``: the monitor
    statistic against D2D, ``bias_score``: its own score), rejecting above ``threshold``; ``with_sigma2``: AND
    2-sigma."""

    spec: str
    dataset: str
    name: str
    kind: str
    threshold: float
    with_sigma2: bool

    def cache_token(self) -> str:
        """What the rows of this filter depend on besides the code and the dataset (see :mod:`voxbench.scan.row_cache`)."""
        from voxbench.scan.row_cache import estimator_digest

        return json.dumps(
            [self.spec, self.kind, repr(self.threshold), self.with_sigma2, estimator_digest(self._estimator())]
        )

    def _estimator(self):
        key = (self.spec, self.dataset)
        if key not in _LOADED:
            from voxbench.estimators import load

            with open_dataset(self.dataset) as ds:
                _LOADED.clear()
                _LOADED[key] = load(self.spec, dataset=ds, allow_untrained=True)
        return _LOADED[key]

    def __call__(self, pair):
        from voxbench.scan.filters import combine_filters, sigma2_filter

        test = _PluginTest(self, self._estimator(), getattr(pair, "frame_index", None))
        return combine_filters(sigma2_filter, test) if self.with_sigma2 else test


class _PluginTest:
    """The plug-in's test on the voxels as the solver placed them: keep ``statistic <= threshold``."""

    def __init__(self, spec: PluginFilter, est, frame):
        self.spec, self.est, self.frame = spec, est, frame

    def _fail(self, what: str) -> PluginFailed:
        s = self.spec
        return PluginFailed(f"estimator {s.name!r} ({s.spec}) {what}, as Table II's voxel filter on frame {self.frame}")

    def __call__(self, voxels, solution) -> np.ndarray:
        from voxbench.d2d import monitor_statistic
        from voxbench.scan.filters import place_new_scan

        batch = place_new_scan(voxels.batch, solution.T)
        try:
            pred = self.est.predict(batch)
        except Exception as exc:
            raise self._fail(f"raised {type(exc).__name__}: {exc}") from None
        value = getattr(pred, self.spec.kind, None)
        want = (len(voxels), 3) if self.spec.kind == "translation" else (len(voxels),)
        if value is None:
            raise self._fail(f"predicted no {self.spec.kind}")
        value = np.asarray(value, dtype=np.float64)
        if value.shape != want:
            raise self._fail(f"predicted {self.spec.kind} of shape {value.shape}, expected {want}")
        if not np.isfinite(value).all():
            bad = int((~np.isfinite(value.reshape(len(value), -1))).any(axis=1).sum())
            raise self._fail(f"predicted a non-finite {self.spec.kind} for {bad} of {len(voxels)} voxels")
        if self.spec.kind == "translation":
            value = monitor_statistic(value, batch.d2d_full, batch.U, batch.L)
        return value <= self.spec.threshold


def val_thresholds(est, ds) -> dict[str, float]:
    """{kind: threshold} of each of ``translation`` / ``bias_score`` ``est`` predicts, picked on ``ds``'s val split for
    :data:`TARGET_FPR` false alarms (the hybrid filter's rule, :func:`pick_threshold`)."""
    from voxbench.d2d import monitor_statistic
    from voxbench.estimators import predict_split_checked
    from voxbench.leaderboard.scoring import _baseline_module

    if "val" not in ds.splits:
        raise ValueError(f"{ds.path}: no val split to pick the plug-in's threshold on; splits: {ds.splits}")
    val = ds["val"]
    pred = predict_split_checked(est, val, progress=False, where=f"split val of dataset {ds.metadata['dataset_id']}")
    tasks = val.arrays(["d2d_full", "U", "L", "bias_label"])
    labels = np.asarray(tasks["bias_label"], dtype=bool)
    pick = _baseline_module("hybrid_filter").pick_threshold
    out = {}
    if pred.translation is not None:
        stat = monitor_statistic(pred.translation, tasks["d2d_full"], tasks["U"], tasks["L"])
        out["translation"] = pick(stat, labels, TARGET_FPR)
    if pred.bias_score is not None:
        out["bias_score"] = pick(np.asarray(pred.bias_score, dtype=np.float64), labels, TARGET_FPR)
    return out


def _tuned_options(tuning_dir: Path, scene: str, content_hash: str) -> tuple[dict, str]:
    """({D2D row: options}, where they come from) of the scene's stored tuning, or the defaults when none matches."""
    from voxbench.leaderboard.table_ii import _stored_tuning

    path = tuning_dir / f"{scene}.json"
    tuning = _stored_tuning(path)
    if tuning is None or tuning.content_hash != content_hash:
        return {}, f"defaults (no tuning of this dataset in {path})"
    return tuning.d2d_options(), f"val ({path.name})"


def plugin_filters(est, spec: str, ds, thresholds: dict, options: dict) -> tuple[dict, dict]:
    """The Table II rows of a plug-in: ({row: factory or (factory, solver options)}, {row: its record})."""
    from voxbench.scan.moving import DEFAULT_CONSENSUS_THRESHOLD_M
    from voxbench.scan.settings import DEFAULT_FILTER_ITERATION

    iteration = options.get(names.D2D_DNN, {}).get("filter_iteration", DEFAULT_FILTER_ITERATION)
    consensus = options.get(names.D2D_CONSENSUS, {}).get(names.CONSENSUS_OPTION, DEFAULT_CONSENSUS_THRESHOLD_M)
    filters, rows = {}, {}
    for role, kind, with_sigma2, first_consensus, baseline in ROLES:
        if kind not in thresholds:
            continue
        factory = PluginFilter(spec, str(ds.path), est.name, kind, float(thresholds[kind]), with_sigma2)
        row_options = {"filter_iteration": int(iteration)}
        if first_consensus:
            row_options[names.CONSENSUS_OPTION] = float(consensus)
        row = submission_row(est.name, role)
        filters[row] = (factory, row_options)
        rows[row] = {"role": role, "kind": kind, "threshold": float(thresholds[kind]), "baseline": baseline}
        rows[row]["options"] = row_options
    return filters, rows


def evaluate_scan_table(
    est,
    spec: str,
    ds,
    folder: Path,
    *,
    max_frames: int | None = None,
    workers: int = 1,
    tuning_dir: Path,
    progress: bool = True,
) -> dict:
    """Run a plug-in's Table II rows on ``ds``'s test pairs (a scene dataset, open), write :data:`SCAN_ROWS_FILE` and
    :data:`SCAN_POSES_FILE` into ``folder``; returns the record's ``scan_table`` entry."""
    from voxbench.recipes import parse_recipe
    from voxbench.scan.table import run_scan_tables

    family = ds.metadata.get("family")
    if family != "scene":
        raise ValueError(f"{ds.path}: --scan-table needs a scene dataset (forest, city, residential), got {family!r}")
    scene = ds.metadata["dataset_id"].split("/")[-1].rsplit("-v", 1)[0]
    recipe = parse_recipe(ds.metadata["recipe"], path=f"{ds.path} (its recipe)")
    thresholds = val_thresholds(est, ds)
    if not thresholds:
        raise PluginFailed(f"estimator {est.name!r} ({spec}) predicts neither a translation nor a bias_score")
    options, source = _tuned_options(tuning_dir, scene, ds.content_hash)
    filters, rows = plugin_filters(est, spec, ds, thresholds, options)
    table = dict(recipe=recipe, split="test", filters=filters, peers=(), max_frames=max_frames, dataset=str(ds.path))
    (df,) = run_scan_tables([table], workers=workers, progress=progress)
    poses = df.attrs["poses"]
    keys = [(f, m) for f, m in zip(df["frame"], df["method"])]
    folder.mkdir(parents=True, exist_ok=True)
    df.to_csv(folder / SCAN_ROWS_FILE, index=False)
    np.savez_compressed(
        folder / SCAN_POSES_FILE,
        frame=np.array([f for f, _ in keys], dtype=np.int64),
        method=np.array([m for _, m in keys]),
        T=np.stack([poses[k] for k in keys]),
    )
    return {
        "dataset_id": ds.metadata["dataset_id"],
        "content_hash": ds.content_hash,
        "split": "test",
        "frames": int(df["frame"].nunique()),
        "settings": source,
        "target_fpr": TARGET_FPR,
        "rows": rows,
    }


# --------------------------------------------------------------------------------------
# the leaderboard: re-scored from the poses, beside the baselines
# --------------------------------------------------------------------------------------


def _true_poses(dataset_path: Path) -> np.ndarray:
    """(F, 4, 4) the true pose of each test pair's new scan in its keyframe's frame, from the frames table."""
    with open_dataset(dataset_path) as ds:
        frames = ds["test"].frames()
    return np.linalg.inv(frames["T_world_keyframe"]) @ frames["T_world_new"]


def rescore_scan_rows(folder: Path, record: dict, sr) -> pd.DataFrame:
    """A submission's Table II rows on the scene of ``sr`` (:class:`~voxbench.leaderboard.table_ii.ScanTableResults`),
    their errors recomputed from its poses against the dataset's true poses (the figures it reported are not used).
    Raises :class:`~voxbench.leaderboard.submissions.SubmissionError` saying why not."""
    from voxbench.data.files import NotARegularFile, regular_file
    from voxbench.leaderboard.rejections import SubmissionError
    from voxbench.evaluation import pose_errors

    entry = record["scan_table"]
    where = f"{folder.name}: Table II"
    if not isinstance(entry, dict) or not isinstance(entry.get("rows"), dict):
        raise SubmissionError(f"{where}: record.json's scan_table is not an object with rows")
    if (entry.get("dataset_id"), entry.get("content_hash")) != (sr.dataset_id, sr.content_hash):
        raise SubmissionError(
            f"{where}: run on {entry.get('dataset_id')} ({str(entry.get('content_hash'))[:12]}), but this leaderboard's "
            f"{sr.name} is {sr.dataset_id} ({sr.content_hash[:12]})"
        )
    try:
        df = pd.read_csv(regular_file(folder / SCAN_ROWS_FILE, SCAN_ROWS_FILE))
        with np.load(regular_file(folder / SCAN_POSES_FILE, SCAN_POSES_FILE), allow_pickle=False) as z:
            frame, method, T = z["frame"], z["method"].astype(str), z["T"].astype(np.float64)
    except (FileNotFoundError, NotARegularFile, OSError, ValueError, KeyError) as exc:
        raise SubmissionError(f"{where}: {exc}") from None
    truth = _true_poses(sr.dataset_path)
    if T.shape != (len(frame), 4, 4) or len(method) != len(frame) or len(df) != len(frame):
        raise SubmissionError(f"{where}: {len(df)} rows, {len(frame)} frames, poses of shape {T.shape}: not one each")
    unknown = sorted(set(method) - set(entry["rows"]))
    if unknown or ((frame < 0) | (frame >= len(truth))).any():
        bad = unknown[0] if unknown else f"frame {int(frame[(frame < 0) | (frame >= len(truth))][0])}"
        raise SubmissionError(f"{where}: {bad!r:.80} is not one of its rows or frames")
    if not np.isfinite(T).all():
        raise SubmissionError(f"{where}: a pose is not finite")
    df = df.assign(frame=frame, method=method, dataset=sr.name, kind="d2d", split="test")
    e = pose_errors(T, truth[frame])  # (n, 6): t_est - t_true (m), the rotation vector of the error (rad)
    df["forward_m"], df["lateral_m"], df["vertical_m"] = e[:, 0], e[:, 1], e[:, 2]
    df["translation_m"], df["rotation_rad"] = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
    df["failure"] = df["failure"].fillna(False).astype(bool) if "failure" in df else False
    return df


def rescore_scan_submissions(root: Path, submissions: list[dict], scan_results: list) -> tuple[list[dict], list]:
    """The Table II rows of every accepted submission that has them: ([{record, scene, frames, summary}], rejections
    (:class:`~voxbench.leaderboard.submissions._Rejection`)); one that cannot be scored is listed, not raised."""
    from voxbench.leaderboard.rejections import SubmissionError, _Rejection
    from voxbench.leaderboard.suite import BOOTSTRAP_SEED
    from voxbench.scan.summary import summarize

    by_id = {sr.dataset_id: sr for sr in scan_results if not sr.control}
    out, rejected = [], []
    for record in submissions:
        entry = record.get("scan_table")
        if entry is None:
            continue
        folder = root / record.get("folder", f"{record['name']}-{record['dataset']}")
        sr = by_id.get(entry.get("dataset_id") if isinstance(entry, dict) else None)
        try:
            if sr is None:
                raise SubmissionError(f"{folder.name}: Table II on a scene this leaderboard's Table II does not run")
            frames = rescore_scan_rows(folder, record, sr)
        except SubmissionError as exc:
            rejected.append(_Rejection(folder.name, str(exc).removeprefix(f"{folder.name}: ")))
            continue
        out.append({"record": record, "scene": sr, "frames": frames, "summary": summarize(frames, seed=BOOTSTRAP_SEED)})
    return out, rejected


def scan_submission_table(scored: list[dict]) -> pd.DataFrame:
    """One line per submission row: its scene, role, settings, frames, RMS forward / translation with intervals, and
    the paired ratio of its RMS forward to the baseline row's on the same frames (:func:`paired_ratio`)."""
    from voxbench.leaderboard.scan_tables import _interval, paired_ratio
    from voxbench.leaderboard.suite import BOOTSTRAP_SEED

    lines = []
    for s in scored:
        rows = s["record"]["scan_table"]["rows"]
        both = pd.concat([s["scene"].frames, s["frames"]], ignore_index=True)
        for _, m in s["summary"].iterrows():
            info = rows[m["method"]]
            r = paired_ratio(both, m["method"], info["baseline"], seed=BOOTSTRAP_SEED)
            ratio = "-" if r is None else f"{r['ratio']:.2f} ({r['low']:.2f} - {r['high']:.2f})"
            verdict = "-" if r is None else "better" if r["high"] < 1 else "worse" if r["low"] > 1 else "within"
            opts = ", ".join(f"{k} {v}" for k, v in info["options"].items())
            lines.append(
                {
                    "scene": s["scene"].name,
                    "row": m["method"],
                    "setting": f"{s['record']['scan_table'].get('settings', '')}: {opts}; threshold "
                    f"{info['threshold']:.3g} ({info['kind']}, 5% false alarms on val)",
                    "frames": int(m["frames"]),
                    "RMS forward (cm)": _interval(m, "rms_forward_m", 100),
                    "RMS translation (cm)": _interval(m, "rms_translation_m", 100),
                    "rejected": f"{m['mean_rejected']:.0f}" if np.isfinite(m["mean_rejected"]) else "-",
                    "baseline row": info["baseline"],
                    "RMS forward / baseline's": ratio,
                    "vs baseline": verdict,
                }
            )
    return pd.DataFrame(lines)


def scan_submission_lines(scored: list[dict]) -> list[str]:
    """The README's lines for the submissions' Table II rows (nothing when there are none)."""
    from voxbench.leaderboard.tables import _md

    if not scored:
        return []
    return [
        "### Submissions in Table II",
        "",
        "Each submission's rows (`voxbench evaluate --scan-table`), re-scored here from the poses it wrote against "
        "the dataset's true poses; the ratio is its RMS forward error over the baseline row's on the same frames, "
        "with a 95% paired bootstrap interval over frames (`better` / `worse` when the interval excludes 1).",
        "",
        _md(scan_submission_table(scored)),
        "",
    ]
