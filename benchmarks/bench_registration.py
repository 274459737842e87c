"""Benchmark of the scan-level D2D solver that re-bins (ICET), against small_gicp VGICP on the same pairs, one thread.

For every scan pair of the chosen recipes' split (``voxbench.tasks.scan_pair``: motion
compensated as the recipe says, from the pair's ``T_init``) it measures

- time per pair, one thread, best of ``--repeats`` interleaved runs:
  ``solve_scan_points`` (keyframe statistics + every re-binning step, no filter; the keyframe's
  ``grid.fit`` is timed apart, as ``fit``), the fixed-correspondence solver (``scan_voxels_at`` at
  ``T_init`` + ``solve_scan``), and small_gicp VGICP and GICP through ``voxbench.scan.peers.register_pair``
  (their preprocessing of both scans included, settings from ``voxbench/scan/peers.toml``);
- the forward error (keyframe x) of each: fixed and re-binned, with no rejection and with the
  2-sigma filter (after 7 steps when re-binning, after the preliminary convergence when fixed),
  re-binned with ICET's moving-object rejection (``remove_moving``, from step 4), and of GICP
  and VGICP.

The time ratio ``rebin / VGICP`` (per pair, then the median) is the figure to compare across
machines; ``(fit + rebin) / VGICP`` counts the keyframe voxelisation too (VGICP builds its
voxel map inside its time).

    python benchmarks/bench_registration.py                                   # forest-mini and city-mini, test split
    python benchmarks/bench_registration.py --recipes generators/forest.toml --pairs 30 --out bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("VOXBENCH_RAY_THREADS", "1")

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from voxbench.scan import peers  # noqa: E402
from voxbench.recipes import load_recipe  # noqa: E402
from voxbench.scan.rebin import keyframe_voxels, scan_voxels_at  # noqa: E402
from voxbench.scan.covariance import pair_errors  # noqa: E402
from voxbench.scan.frames import register_scan_pair  # noqa: E402
from voxbench.scan.filters import sigma2_filter  # noqa: E402
from voxbench.scan.solver import solve_scan  # noqa: E402
from voxbench.scan.icet import solve_scan_points  # noqa: E402
from voxbench.tasks import scan_pair  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_RECIPES = ("generators/forest-mini.toml", "generators/city-mini.toml")
PEERS = ("small_gicp-vgicp", "small_gicp-gicp")


def best_ms(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls of ``fn``, ms."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * min(times)


def time_pair(pair, repeats: int) -> dict:
    """Interleaved best-of timings (ms) of the solvers on one pair."""
    ref, new, vox, T0 = pair.points_ref, pair.points_new, pair.voxelization, pair.T_init

    def fixed():
        voxels, _ = scan_voxels_at(ref, new, vox, T0)
        return solve_scan(voxels)

    runs = {
        "fit": lambda: pair.grid.fit(ref),
        "rebin": lambda: solve_scan_points(ref, new, vox, T0),
        "fixed": fixed,
        **{m: (lambda m=m: peers.register_pair(m, ref, new, T0)) for m in PEERS},
    }
    out = {k: np.inf for k in runs}
    for _ in range(repeats):  # interleaved: load on the machine hurts every method alike
        for k, fn in runs.items():
            out[k] = min(out[k], best_ms(fn, 1))
    return out


def accuracy_pair(pair) -> dict:
    """Forward errors (m) and solver details of one pair."""
    row = {}
    for label, kw in (("fixed", {"rebin": False}), ("rebin", {"rebin": True})):
        for fname, filt in (("none", None), ("2sigma", sigma2_filter)):
            sol, err = register_scan_pair(pair, voxel_filter=filt, **kw)
            row[f"{label}_{fname}_forward_m"] = err.forward_m
            row[f"{label}_{fname}_translation_m"] = err.translation_m
            if label == "rebin":
                row[f"rebin_{fname}_iterations"] = sol.iterations
                row[f"rebin_{fname}_converged"] = bool(sol.converged)
                row[f"rebin_{fname}_kept"] = int(sol.kept.sum())
    sol, err = register_scan_pair(pair, remove_moving=True)
    row["rebin_moving_forward_m"], row["rebin_moving_translation_m"] = err.forward_m, err.translation_m
    for m in PEERS:
        res = peers.register_pair(m, pair.points_ref, pair.points_new, pair.T_init)
        err = pair_errors(res.T, pair.T_key_new)
        row[f"{m}_forward_m"], row[f"{m}_translation_m"] = err.forward_m, err.translation_m
    return row


def rms_cm(rows, key) -> float:
    return float(100 * np.sqrt(np.mean([r[key] ** 2 for r in rows])))


def summarise(name: str, rows: list[dict]) -> dict:
    ratio = [r["rebin_ms"] / r["small_gicp-vgicp_ms"] for r in rows]
    ratio_fit = [(r["fit_ms"] + r["rebin_ms"]) / r["small_gicp-vgicp_ms"] for r in rows]
    out = {
        "recipe": name,
        "pairs": len(rows),
        "points_new_median": float(np.median([r["points_new"] for r in rows])),
        "voxels_median": float(np.median([r["voxels"] for r in rows])),
    }
    for k in ("fit", "rebin", "fixed", *PEERS):
        out[f"{k}_ms_median"] = float(np.median([r[f"{k}_ms"] for r in rows]))
    out["rebin_over_vgicp_median"] = float(np.median(ratio))
    out["fit_rebin_over_vgicp_median"] = float(np.median(ratio_fit))
    for label in ("fixed", "rebin"):
        for f in ("none", "2sigma"):
            out[f"{label}_{f}_rms_forward_cm"] = rms_cm(rows, f"{label}_{f}_forward_m")
    out["rebin_moving_rms_forward_cm"] = rms_cm(rows, "rebin_moving_forward_m")
    for m in PEERS:
        out[f"{m}_rms_forward_cm"] = rms_cm(rows, f"{m}_forward_m")
    out["rebin_iterations_median"] = float(np.median([r["rebin_none_iterations"] for r in rows]))
    return out


def markdown(summaries: list[dict]) -> str:
    lines = [
        "| recipe | pairs | fixed none / 2σ (fwd cm) | re-binned none / 2σ / moving (fwd cm) | GICP | VGICP |"
        " re-binned ms | VGICP ms | ratio | with fit | fixed ms |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for s in summaries:
        lines.append(
            f"| {s['recipe']} | {s['pairs']} | {s['fixed_none_rms_forward_cm']:.2f} / {s['fixed_2sigma_rms_forward_cm']:.2f} "
            f"| {s['rebin_none_rms_forward_cm']:.2f} / {s['rebin_2sigma_rms_forward_cm']:.2f} / {s['rebin_moving_rms_forward_cm']:.2f} "
            f"| {s['small_gicp-gicp_rms_forward_cm']:.2f} | {s['small_gicp-vgicp_rms_forward_cm']:.2f} "
            f"| {s['rebin_ms_median']:.0f} | {s['small_gicp-vgicp_ms_median']:.0f} | {s['rebin_over_vgicp_median']:.2f}x "
            f"| {s['fit_rebin_over_vgicp_median']:.2f}x | {s['fixed_ms_median']:.0f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recipes", nargs="+", default=list(DEFAULT_RECIPES))
    ap.add_argument("--split", default="test")
    ap.add_argument("--pairs", type=int, default=None, help="first N pairs of the split (default: all)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    for m in PEERS:
        if not peers.available(m):
            print(peers.missing_message(m), file=sys.stderr)
            return 2
    summaries, all_rows = [], {}
    with threadpool_limits(1):
        for path in args.recipes:
            recipe = load_recipe(ROOT / path if not Path(path).is_absolute() else path)
            n = getattr(recipe.splits, args.split)
            n = n if args.pairs is None else min(n, args.pairs)
            rows = []
            for i in range(n):
                pair = scan_pair(recipe, args.split, i)
                row = {
                    "pair": i,
                    "points_new": len(pair.points_new),
                    "voxels": int(keyframe_voxels(pair.points_ref, pair.voxelization).usable.sum()),
                }
                row.update({f"{k}_ms": v for k, v in time_pair(pair, args.repeats).items()})
                row.update(accuracy_pair(pair))
                rows.append(row)
                print(
                    f"{recipe.dataset.name} pair {i}: rebin {row['rebin_ms']:.0f} ms, VGICP {row['small_gicp-vgicp_ms']:.0f} ms, "
                    f"fwd fixed {100 * row['fixed_none_forward_m']:+.2f} / rebin {100 * row['rebin_none_forward_m']:+.2f} "
                    f"/ rebin 2σ {100 * row['rebin_2sigma_forward_m']:+.2f} / GICP {100 * row['small_gicp-gicp_forward_m']:+.2f} cm",
                    flush=True,
                )
            summaries.append(summarise(recipe.dataset.name, rows))
            all_rows[recipe.dataset.name] = rows
    print(markdown(summaries))
    if args.out:
        args.out.write_text(
            json.dumps(
                {
                    "machine": platform.processor() or platform.machine(),
                    "python": sys.version,
                    "summaries": summaries,
                    "pairs": all_rows,
                },
                indent=1,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
