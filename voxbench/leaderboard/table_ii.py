"""Table II: the scan-level benchmark on regenerated scan pairs of the scene recipes, the control and KITTI
(:mod:`voxbench.scan.table` does the work; this module picks the recipes and their DNN filters)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import pandas as pd

from voxbench.data import open_dataset
from voxbench.leaderboard.scoring import DatasetResults, score_dataset
from voxbench.leaderboard.suite import (
    BOOTSTRAP_SEED,
    CONTROL,
    CONTROL_NETWORK,
    KITTI_RECIPE,
    KITTI_URL,
    SCENES,
    base_name,
    default_generators,
    ensure_dataset,
)


@dataclass
class ScanTableResults:
    """Table II of one scene recipe (:mod:`voxbench.scan.table`).

    name: dataset name (``forest-mini``); dataset_id, content_hash: the stored dataset the pairs were
    checked against; compensation: the recipe's mode; frames: :func:`~voxbench.scan.table.run_scan_table`'s
    rows; summary: :func:`~voxbench.scan.summary.summarize` of them; dnn: where the DNN filter's network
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
    tuning: object = None  # the voxbench.scan.tuning.Tuning the rows ran with (None: peers.toml and ICET's defaults)
    odometry: pd.DataFrame | None = None  # voxbench.scan.summary.odometry_summary of the odometry rows' whole runs
    moving_detection: pd.DataFrame | None = None  # moving_detection's rows (None: no moving voxel on these frames)
    # rows read back from the rows cache / computed here: {"test": (reused, computed), "tuning": (reused, computed)}
    reuse: dict = field(default_factory=dict)


def moving_detection(dataset_path: Path, split: str, frames) -> pd.DataFrame | None:
    """The moving-voxel detection task on the stored voxels of ``frames`` of ``split`` (the pairs Table II ran):
    :func:`voxbench.scan.moving.detection_rows` (the consensus at ``T_init`` and its floor, intervals over the pairs);
    None when those voxels hold no moving one (or only moving ones)."""
    import numpy as np

    from voxbench.scan.moving import MOVING_SHARE_LABEL, detection_rows

    fields = ["mean_ref", "mean_new", "U", "L", "frame", "moving_share", "count_ref", "count_new"]
    with open_dataset(dataset_path) as ds:
        if split not in ds:
            return None
        tasks = ds[split].arrays(fields)
        rows = np.flatnonzero(np.isin(tasks["frame"], np.asarray(list(frames))))
        tasks = {k: v[rows] for k, v in tasks.items()}
        moving = tasks["moving_share"] >= MOVING_SHARE_LABEL
        if not moving.any() or moving.all():
            return None
        batch = ds[split].batch(rows)  # the scan track's detectors, on the same voxels
        extra = {f"{name} (scan track's bias score)": est.predict(batch).bias_score for name, est in _scan_track()}
    return pd.DataFrame(detection_rows(tasks, seed=BOOTSTRAP_SEED, extra_scores=extra))


def _scan_track():
    """[(name, estimator)] of the scan track's baseline detectors, scored on the moving-voxel task too."""
    from voxbench.estimators import load
    from voxbench.leaderboard.suite import SCAN_TRACK_BASELINES, default_baselines

    return [(name, load(default_baselines() / name)) for name in SCAN_TRACK_BASELINES]


def _results(
    recipe, dataset_path: Path, compensation: str, df: pd.DataFrame, dnn: str, control: bool = False, tuning=None
) -> ScanTableResults:
    """The :class:`ScanTableResults` of one recipe's per-frame rows ``df``: named by the dataset's id and content
    hash, summarised with the leaderboard's bootstrap seed."""
    from voxbench.scan.summary import odometry_summary, summarize

    with open_dataset(dataset_path) as ds:
        dataset_id, content_hash = ds.metadata["dataset_id"], ds.content_hash
    return ScanTableResults(
        recipe.dataset.name,
        dataset_id,
        content_hash,
        compensation,
        df,
        summarize(df, seed=BOOTSTRAP_SEED),
        dnn=dnn,
        control=control,
        dataset_path=Path(dataset_path),
        tuning=tuning,
        odometry=odometry_summary(df.attrs.get("trajectories", [])),
        moving_detection=None if control else moving_detection(dataset_path, "test", df["frame"].unique()),
    )


#: Table II's peer rows. KISS-ICP on a single pair is not among them: it registers the new scan against a map of
#: one scan, about 60% of which is ground in rings that move with the sensor, so point-to-point matching snaps the
#: rings together (a use KISS-ICP is not made for); KISS-ICP runs as an odometry and as its own pipeline instead.
TABLE_PEERS = ("small_gicp-gicp", "small_gicp-vgicp", "kiss-icp-odometry")


def _table(recipe, dataset_path: Path, hybrid, max_frames: int | None, tuning=None, ablations: bool = True) -> dict:
    """The :func:`voxbench.scan.table.run_scan_tables` arguments of one recipe's Table II: the standard filters (with
    the DNN filter of ``hybrid``), the :data:`TABLE_PEERS` and KISS-ICP's own pipeline, checked against
    ``dataset_path``; with ``tuning`` (a :class:`voxbench.scan.tuning.Tuning`), every tuned row runs with its choice.
    ``ablations``: also each filter at the other filter iterations (``@ iteration k``) and each tuned peer with its
    defaults (``(defaults)``): the rows that cost most and add least."""
    from voxbench.scan.filters import standard_filters
    from voxbench.scan.names import EARLY_FILTER_ITERATIONS

    options = tuning.d2d_options() if tuning is not None else None
    early = EARLY_FILTER_ITERATIONS if ablations else ()
    return dict(
        recipe=recipe,
        split="test",
        filters=standard_filters(
            hybrid, bias_threshold_m=recipe.dataset.bias_threshold_m, options=options, early_iterations=early
        ),
        peers=tuning.peer_rows(TABLE_PEERS, with_defaults=ablations) if tuning is not None else TABLE_PEERS,
        max_frames=max_frames,
        dataset=dataset_path,
        kiss_pipeline=True,
        floor=True,
    )


def _stored_tuning(path: Path | None):
    """The tuning stored at ``path``, or None (no file, or not a tuning record)."""
    from voxbench.scan.tuning import Tuning

    if path is None or not path.is_file():
        return None
    try:
        return Tuning.from_json(path.read_text(), source=str(path))
    except ValueError:
        return None


class _Pending(NamedTuple):
    """A scene :func:`tune_scenes` must choose for: its stored candidates' scores (``reused``) and the labels of
    those still to score (``missing``)."""

    recipe: object
    path: Path
    hybrid: object
    dataset_id: str
    content_hash: str
    reused: dict
    missing: set


def tune_scenes(
    specs: list,
    tuning_dir: Path | None,
    *,
    workers: int = 1,
    progress: bool = True,
    protocol=None,
    reuse: dict | None = None,
    client=None,
) -> dict:
    """{recipe name: :class:`voxbench.scan.tuning.Tuning`} of every scene of ``specs`` ((recipe, dataset path, hybrid, dnn,
    control) tuples) that has a validation split: its grids (``voxbench/scan/tuning.toml``) scored on that split's first
    pairs, all the scenes' candidates spread together over ``workers``. A tuning already in ``tuning_dir``
    (``<name>.json``) from the same protocol and dataset is reused as it is; from another protocol that scores alike
    (same split, frames, criterion; :func:`voxbench.scan.tuning.stored_scores`), its candidates' scores are reused and
    only the new candidates run; the tuning is written there. A control takes the choice of the scene it is the
    control for (:data:`CONTROL_NETWORK`). reuse: filled with {scene: (rows read back from the rows cache, rows
    computed)} of the candidates run here."""
    from voxbench.scan.table import run_scan_tables
    from voxbench.scan.tuning import (
        candidate_scores,
        choose_from_scores,
        load_protocol,
        missing_candidates,
        stored_scores,
    )
    from voxbench.scan.tuning import tuning_table

    protocol = load_protocol() if protocol is None else protocol
    out, todo = {}, []
    for recipe, path, hybrid, _, control in specs:
        if control or getattr(recipe.splits, protocol.split) == 0:
            continue
        with open_dataset(path) as ds:
            dataset_id, content_hash = ds.metadata["dataset_id"], ds.content_hash
        stored = _stored_tuning(None if tuning_dir is None else tuning_dir / f"{recipe.dataset.name}.json")
        if stored is not None and stored.protocol == protocol.fingerprint() and stored.content_hash == content_hash:
            out[recipe.dataset.name] = stored
            continue
        reused = stored_scores(stored, protocol, content_hash)
        missing = missing_candidates(protocol, reused, dnn=hybrid is not None)
        todo.append(_Pending(recipe, path, hybrid, dataset_id, content_hash, reused, missing))
    runs = [t for t in todo if t.missing]
    if runs and progress:
        print(
            f"tuning Table II on the {protocol.split} splits of {', '.join(t.recipe.dataset.name for t in runs)} "
            f"({protocol.frames} pairs each; {', '.join(str(len(t.missing)) for t in runs)} candidates to score, "
            f"{', '.join(str(len(t.reused)) for t in runs)} reused) ...",
            flush=True,
        )
    frames = []
    if runs:
        frames = run_scan_tables(
            [tuning_table(t.recipe, t.path, protocol, dnn=t.hybrid, only=t.missing) for t in runs],
            workers=workers,
            progress=False,
            client=client,
        )
    new_scores = {t.recipe.dataset.name: candidate_scores(df, protocol) for t, df in zip(runs, frames)}
    for t, df in zip(runs, frames):
        if reuse is not None:
            reuse[t.recipe.dataset.name] = (df.attrs.get("rows_reused", 0), df.attrs.get("rows_computed", len(df)))
    for t in todo:
        name = t.recipe.dataset.name
        tuning = choose_from_scores(
            {**t.reused, **new_scores.get(name, {})},
            protocol,
            scene=name,
            dataset_id=t.dataset_id,
            content_hash=t.content_hash,
        )
        out[name] = tuning
        if tuning_dir is not None:
            from voxbench.data.locks import write_text_atomically

            tuning_dir.mkdir(parents=True, exist_ok=True)
            write_text_atomically(tuning_dir / f"{name}.json", tuning.to_json() + "\n")
    for recipe, _, _, _, control in specs:
        if control:
            scene = CONTROL_NETWORK.get(base_name(recipe.dataset.name))
            source = next((t for name, t in out.items() if base_name(name) == scene), None)
            if source is not None:
                out[recipe.dataset.name] = source.for_control(recipe.dataset.name)
    return out


def score_scan_table(
    recipe_path: Path,
    dataset_path: Path,
    *,
    hybrid=None,
    dnn: str = "",
    max_frames: int | None = None,
    control: bool = False,
    progress: bool = True,
    workers: int = 1,
) -> ScanTableResults:
    """Table II on one scene recipe's test pairs: D2D with no rejection, 2-sigma, 2-sigma + DNN (given the
    ``hybrid`` filter of the dataset's PointNet) and the oracle, beside the peers of
    :data:`TABLE_PEERS` and KISS-ICP's own pipeline (a peer not installed is listed, not run), the
    pairs regenerated from the recipe and checked against ``dataset_path``; ``max_frames`` caps the frames (the
    first ones); ``workers``: processes the pairs are spread over."""
    from voxbench.scan.table import run_scan_tables
    from voxbench.recipes import load_recipe

    recipe = load_recipe(recipe_path)
    (df,) = run_scan_tables([_table(recipe, dataset_path, hybrid, max_frames)], workers=workers, progress=progress)
    return _results(recipe, dataset_path, recipe.scene.compensation, df, dnn if hybrid is not None else "", control)


def run_scan_tables(
    results: list[DatasetResults],
    datasets: tuple[str, ...] | None,
    scan_recipes: tuple[str, ...] | None,
    *,
    suffix: str,
    recipe_dir: Path,
    paths: dict,
    workers: int = 1,
    progress: bool = True,
    max_frames: int | None = None,
    tuning_dir: Path | None = None,
    ablations: bool = False,
    client=None,
) -> list[ScanTableResults]:
    """Table II of each scene recipe: ``scan_recipes`` by base name, or (when None) the scenes of ``datasets``
    and the :data:`CONTROL`. A recipe's dataset is the one scored above (``paths``) or generated here;
    its DNN filter is the hybrid filter scored on its dataset (the control's: that of :data:`CONTROL_NETWORK`),
    none when that dataset was not scored. The pairs of all the recipes are spread together over ``workers``
    processes (:func:`voxbench.scan.table.run_scan_tables`). Before that, each recipe's rows are tuned on its
    validation split (:func:`tune_scenes`, kept in ``tuning_dir``). ``ablations``: the ``@ iteration k`` and
    ``(defaults)`` rows too (:func:`_table`); client: a ``dask.distributed.Client`` the pairs, the candidates and the
    odometry runs go to instead of ``workers`` processes (the same rows)."""
    from voxbench.scan.table import run_scan_tables
    from voxbench.recipes import load_recipe

    if scan_recipes is None:
        scan_recipes = (*[d for d in datasets if d in SCENES], CONTROL)
    scored = {base_name(r.name): r for r in results}
    specs = []
    for base in scan_recipes:
        recipe_path = recipe_dir / f"{base}{suffix}.toml"
        path = paths.get(base + suffix) or ensure_dataset(recipe_path, workers=workers, progress=progress)
        source = scored.get(CONTROL_NETWORK.get(base, base))
        hybrid = source.arrays.get("hybrid") if source is not None else None
        dnn = ""
        if hybrid is not None:
            dnn = (
                f"the hybrid filter of {source.dataset_id}'s PointNet ({source.provenance.get('pointnet', '')}; "
                f"{source.provenance.get('hybrid_filter', '')})"
            )
        specs.append((load_recipe(recipe_path), path, hybrid, dnn, base == CONTROL))
    tuning_reuse: dict = {}
    tunings = tune_scenes(specs, tuning_dir, workers=workers, progress=progress, reuse=tuning_reuse, client=client)
    if progress:
        print(f"Table II on {', '.join(f'{base}{suffix}' for base in scan_recipes)} ...", flush=True)
    frames = run_scan_tables(
        [
            _table(recipe, path, hybrid, max_frames, tunings.get(recipe.dataset.name), ablations)
            for recipe, path, hybrid, _, _ in specs
        ],
        workers=workers,
        progress=progress,
        client=client,
    )
    out = []
    for (recipe, path, hybrid, dnn, control), df in zip(specs, frames):
        sr = _results(
            recipe,
            path,
            recipe.scene.compensation,
            df,
            dnn if hybrid is not None else "",
            control,
            tunings.get(recipe.dataset.name),
        )
        sr.reuse = {"test": (df.attrs.get("rows_reused", 0), df.attrs.get("rows_computed", len(df)))}
        if recipe.dataset.name in tuning_reuse:
            sr.reuse["tuning"] = tuning_reuse[recipe.dataset.name]
        out.append(sr)
    return out


def kitti_recipe(
    folder: str | Path,
    out: Path,
    *,
    quick: bool,
    sequences: tuple[str, ...] | None = None,
    recipe_dir: Path | None = None,
) -> Path:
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
        raise KittiFormatError(
            f"{folder}: no sequences/ folder: not a KITTI odometry layout; download KITTI odometry "
            f"(velodyne laser data and ground-truth poses) from {KITTI_URL} and unpack both here"
        )
    recipe_dir = Path(recipe_dir) if recipe_dir is not None else default_generators()
    template = recipe_dir / f"{KITTI_RECIPE}{'-mini' if quick else ''}.toml"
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


def score_kitti_scan_table(
    recipe_path: Path,
    dataset_path: Path,
    *,
    hybrid=None,
    dnn: str = "",
    max_frames: int | None = None,
    progress: bool = True,
) -> ScanTableResults:
    """Table II on a kitti-family recipe's test pairs (:func:`voxbench.scan.kitti_table.run_kitti_scan_table`): the D2D rows,
    the pair peers and KISS-ICP's own pipeline over each test sequence."""
    from voxbench.scan.filters import standard_filters
    from voxbench.scan.kitti_table import run_kitti_scan_table
    from voxbench.recipes import load_recipe

    recipe = load_recipe(recipe_path)
    filters = standard_filters(hybrid, bias_threshold_m=recipe.dataset.bias_threshold_m)
    df = run_kitti_scan_table(recipe, "test", filters=filters, max_frames=max_frames, progress=progress)
    return _results(recipe, dataset_path, "as recorded", df, dnn if hybrid is not None else "")


def run_kitti(
    folder: str | Path,
    out: Path,
    *,
    quick: bool,
    checkpoints: Path,
    train_missing: bool,
    allow_untrained: bool = False,
    sequences: tuple[str, ...] | None = None,
    recipe_dir: Path | None = None,
    workers: int = 1,
    progress: bool = True,
    max_frames: int | None = None,
    baselines: str | Path | None = None,
) -> tuple[DatasetResults, ScanTableResults]:
    """The KITTI rows: the dataset of :func:`kitti_recipe` generated (or reused), scored as Table I's third
    dataset (:func:`score_dataset`), and Table II on its test pairs with its PointNet's hybrid filter
    (:func:`score_kitti_scan_table`, at most ``max_frames`` pairs)."""
    recipe_path = kitti_recipe(folder, out, quick=quick, sequences=sequences, recipe_dir=recipe_dir)
    path = ensure_dataset(recipe_path, workers=workers, progress=progress)
    name = recipe_path.stem
    if progress:
        print(f"scoring {name} ...", flush=True)
    result = score_dataset(
        name,
        path,
        quick=quick,
        checkpoints=checkpoints,
        train_missing=train_missing,
        allow_untrained=allow_untrained,
        progress=progress,
        baselines=baselines,
    )
    hybrid = result.arrays.get("hybrid")
    dnn = (
        f"the hybrid filter of {result.dataset_id}'s PointNet ({result.provenance.get('pointnet', '')}; "
        f"{result.provenance.get('hybrid_filter', '')})"
    )
    if progress:
        print(f"Table II on {name} ...", flush=True)
    return result, score_kitti_scan_table(
        recipe_path, path, hybrid=hybrid, dnn=dnn, max_frames=max_frames, progress=progress
    )
