"""Table II on a ``kitti``-family recipe's scan pairs (real scans, or an export): the D2D rows, the pair peers and
KISS-ICP's own pipeline over each test sequence, scored as :func:`voxbench.scan.table.run_scan_table`'s rows."""

from __future__ import annotations

import time
from typing import Iterable, Mapping

import pandas as pd

from voxbench.evaluation import BOOTSTRAP_SEED
from voxbench.scan import peers as peer_methods
from voxbench.scan.filters import FilterFactory
from voxbench.scan.names import COLUMNS
from voxbench.scan.rows import _d2d_rows, _peer_rows, one_thread


def run_kitti_scan_table(
    recipe,
    split: str = "test",
    *,
    filters: Mapping[str, FilterFactory | None],
    peers: Iterable[str] = peer_methods.METHODS,
    kiss_pipeline: bool = True,
    max_frames: int | None = None,
    progress: bool = True,
    settings=None,
    seed: int = BOOTSTRAP_SEED,
    dataloader: str = "generic",
) -> pd.DataFrame:
    """Table II on the scan pairs of a ``kitti``-family recipe's split (real scans, or an export): one row per (frame, method).

    The pairs are :func:`voxbench.tasks.kitti_pair` (the folder's scans and ground-truth poses, the
    same placements as the scene family's): the D2D rows of ``filters`` and the pair peers of
    ``peers`` (:data:`voxbench.scan.peers.METHODS`) from each pair's ``T_init``, as :func:`run_scan_table`;
    and, with ``kiss_pipeline``, KISS-ICP's own pipeline over each sequence's scans
    (:func:`voxbench.scan.peers.kiss_pipeline_rows`, row :data:`voxbench.scan.peers.KISS_PIPELINE_ROW`; its
    ``dataloader``), scored on the same pairs. There is nothing to regenerate: the rows say
    ``regeneration_checked`` False. frames: the first ``max_frames`` of the split (default all).
    A peer not installed is left out and named in ``df.attrs["missing_peers"]``.
    Returns a DataFrame with the columns of :data:`COLUMNS`.
    """
    from voxbench.tasks import kitti_pair, kitti_root, kitti_sequences

    from voxbench.scan.table import _resolve_recipe

    recipe = _resolve_recipe(recipe)
    if recipe.dataset.family != "kitti":
        raise ValueError(
            f"{recipe.path}: run_kitti_scan_table needs a kitti-family recipe, got {recipe.dataset.family!r}"
        )
    wanted = {m: peer_methods.missing_message(m) for m in (*peers, *(["kiss-icp"] if kiss_pipeline else []))}
    missing = {
        (peer_methods.KISS_PIPELINE_ROW if m == "kiss-icp" and m not in peers else m): msg
        for m, msg in wanted.items()
        if msg is not None
    }
    pair_peers = [m for m in peers if m not in missing]
    chosen = list(range(getattr(recipe.splits, split)))[:max_frames]
    src, rows = recipe.source, []
    with one_thread():
        for frame in chosen:
            pair = kitti_pair(recipe, split, frame)
            info = {
                "dataset": recipe.dataset.name,
                "compensation": "as recorded",
                "split": split,
                "frame": frame,
                "sequence": pair.sequence,
                "speed_mps": pair.speed_mps,
                "regeneration_checked": False,
            }
            start = time.perf_counter()
            pair.grid.fit(pair.points_ref)  # the keyframe's voxelisation, counted in every D2D row's time
            fit_ms = 1e3 * (time.perf_counter() - start)
            frame_rows = _d2d_rows(pair, filters, fit_ms, seed, {}) + _peer_rows(pair, pair_peers, settings)
            rows += [{**info, **r} for r in frame_rows]
            if progress:
                print(
                    f"{recipe.dataset.name} {split} frame {frame}: forward error (cm) "
                    + ", ".join(f"{r['method']} {100 * r['forward_m']:+.2f}" for r in frame_rows),
                    flush=True,
                )
        if kiss_pipeline and peer_methods.KISS_PIPELINE_ROW not in missing:
            sequences = kitti_sequences(recipe, split)
            for which in sorted({f // src.frames_per_sequence for f in chosen}):
                mine = [f for f in chosen if f // src.frames_per_sequence == which]
                last = mine[-1] % src.frames_per_sequence + src.frame_stride
                odo = peer_methods.kiss_pipeline_rows(
                    kitti_root(recipe),
                    sequences[which],
                    settings,
                    stride=src.frame_stride,
                    dataloader=dataloader,
                    n_scans=last + 1,
                )
                for f in mine:
                    r = odo[f % src.frames_per_sequence]
                    rows.append(
                        {
                            **r,
                            "dataset": recipe.dataset.name,
                            "compensation": "as recorded",
                            "split": split,
                            "frame": f,
                            "regeneration_checked": False,
                        }
                    )
    df = pd.DataFrame(rows).reindex(columns=list(COLUMNS))
    df.attrs["missing_peers"] = missing
    return df
