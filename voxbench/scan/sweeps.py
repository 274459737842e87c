"""Findings (d) and (e): Table II's D2D rows along one recipe parameter (the forest's speed, its crown leaf size).

A sweep is a list of scene recipes that differ in one parameter only (:func:`swept_parameter`
finds it and refuses recipes that differ in more). :func:`run_sweep` runs the scan table
(:func:`voxbench.scan.table.run_scan_table`, the D2D rows only: no rejection, 2-sigma,
2-sigma + DNN, the oracle) on each recipe's test split and gives per recipe and method the RMS
forward error with a 95 % bootstrap interval over frames, the share of voxels the filter
rejected, and the RMS ratios to the no-rejection and 2-sigma rows with paired intervals (the
gain the paper's finding (e) says grows with speed and fuzziness). :func:`~voxbench.plots.tables.plot_sweep` draws RMS
forward against the swept value, one line per method. ``voxbench sweep speed|foliage`` runs
the shipped sweeps (:data:`SWEEPS`) and writes a CSV, a PNG and a Markdown table:

    df = run_sweep(["generators/forest-speed-05.toml", "generators/forest-speed-30.toml"], max_frames=5)
    plot_sweep(df, "speed.png", x_label="sensor speed (m/s)")
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from voxbench import evaluation as ev
from voxbench.evaluation import BOOTSTRAP_SEED
from voxbench.plots.tables import plot_sweep

#: The methods of a sweep (short names) and the scan table's D2D rows they are.
METHOD_ROWS = {
    "none": "D2D no rejection",
    "2sigma": "D2D 2-sigma",
    "2sigma+dnn": "D2D 2-sigma + DNN",
    "oracle": "D2D oracle",
}
DEFAULT_METHODS = tuple(METHOD_ROWS)
#: Recipe fields that name a dataset and are never the swept parameter.
_IDENTITY_FIELDS = ("dataset.name", "dataset.description")


@dataclass(frozen=True)
class SweepSpec:
    """A shipped sweep: ``recipes`` (names of ``generators/<name>.toml``; ``<name>-mini`` for a quick run),
    the label of the swept value's axis, and ``base``: the recipe whose PointNet the DNN filter uses."""

    name: str
    recipes: tuple[str, ...]
    x_label: str
    base: str = "forest"
    what: str = ""

    def recipe_paths(self, generators: Path, *, quick: bool = False) -> list[Path]:
        """The recipe files in ``generators`` (the ``-mini`` forms with ``quick``)."""
        return [Path(generators) / f"{n}{'-mini' if quick else ''}.toml" for n in self.recipes]


SWEEPS = {
    "speed": SweepSpec(
        "speed",
        ("forest-speed-05", "forest-speed-10", "forest-speed-20", "forest-speed-30"),
        "sensor speed (m/s)",
        what="the forest driven at a constant 5, 10, 20 and 30 m/s (`ego` compensation, the same four terrains, 25 frames each)",
    ),
    "foliage": SweepSpec(
        "foliage",
        ("forest-foliage-15cm", "forest-foliage-30cm", "forest-foliage-45cm", "forest-foliage-60cm"),
        "crown leaf size (m); leaf area per tree grows as its square",
        what="the forest's crown leaves 15, 30 (the default), 45 and 60 cm long at 20 m/s: the same trees and "
        "leaf positions, leaf area per tree 0.25x to 4x the default's",
    ),
}


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def _load(recipe):
    from voxbench.recipes import Recipe, load_recipe

    return recipe if isinstance(recipe, Recipe) else load_recipe(recipe)


def swept_parameter(recipes: Sequence) -> tuple[str, list[float]]:
    """The one recipe field in which ``recipes`` (Recipe objects or paths, at least 2) differ, and its values.

    Fields are compared as the dataset metadata records them (``Recipe.as_dict(used_only=True)``,
    scene parameters as ``scene.params.<name>``), leaving out the dataset's name and description.
    A pair of equal values (``scene.speed_mps = [v, v]``: a constant speed) is reported as ``v``.
    Returns (dotted field name, one float per recipe). Raises ValueError naming the recipes when
    they differ in no field, in more than one, or in a field that is not one number per recipe.
    """
    rs = [_load(r) for r in recipes]
    if len(rs) < 2:
        raise ValueError(f"swept_parameter: a sweep needs at least 2 recipes, got {len(rs)}")
    flat = [_flatten(r.as_dict(used_only=True)) for r in rs]
    keys = sorted(set().union(*flat) - set(_IDENTITY_FIELDS))
    differ = [k for k in keys if len({repr(f.get(k)) for f in flat}) > 1]
    names = ", ".join(r.path or r.dataset.name for r in rs)
    if len(differ) != 1:
        what = "no field" if not differ else f"{len(differ)} fields ({', '.join(differ)})"
        raise ValueError(f"swept_parameter: the recipes {names} differ in {what}; a sweep varies exactly one")
    key = differ[0]
    values = []
    for r, f in zip(rs, flat):
        v = f.get(key)
        if isinstance(v, tuple) and len(v) and all(x == v[0] for x in v):
            v = v[0]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"swept_parameter: {r.path or r.dataset.name}: {key} = {f.get(key)!r} is not one number")
        values.append(float(v))
    return key, values


def _ratio(a: pd.DataFrame, b: pd.DataFrame, rng_seed: int) -> tuple[float, float, float]:
    """RMS forward of frames ``a`` over ``b`` (the same frames, paired), with its 95 % interval over frames."""
    m = a.merge(b, on="frame", suffixes=("_a", "_b"))
    m = m[np.isfinite(m["forward_m_a"]) & np.isfinite(m["forward_m_b"])]
    if len(m) < 2 or not np.any(m["forward_m_b"].to_numpy() != 0):
        return np.nan, np.nan, np.nan
    r = ev.bootstrap_rms_ratio(
        m["forward_m_a"].to_numpy(), m["forward_m_b"].to_numpy(), m["frame"].to_numpy(), np.random.default_rng(rng_seed)
    )
    return r["ratio"], r["low"], r["high"]


def run_sweep(
    recipes: Sequence,
    *,
    estimator=None,
    methods: Iterable[str] = DEFAULT_METHODS,
    max_frames: int | None = None,
    datasets: Sequence | None = None,
    check_regeneration: bool = True,
    monitor_threshold_m: float | None = None,
    split: str = "test",
    progress: bool = False,
    seed: int = BOOTSTRAP_SEED,
    workers: int = 1,
) -> pd.DataFrame:
    """Table II's D2D rows on each recipe of a sweep: one row per (recipe, method).

    recipes: scene recipes (Recipe objects or paths) that differ in one field only
    (:func:`swept_parameter`). estimator: the DNN of the ``2sigma+dnn`` row: a hybrid filter
    (``baselines/hybrid_filter``, its threshold) or a translation estimator such as the PointNet
    of ``load("baselines/pointnet", dataset=<the forest dataset>)``, thresholded at
    ``monitor_threshold_m`` (default 0.05 m, :func:`voxbench.scan.filters.standard_filters`); None
    leaves that row out and says so in ``df.attrs["notes"]``. methods: of :data:`METHOD_ROWS`.
    max_frames: the first that many frames of each split. datasets: the stored dataset of each
    recipe (paths or ids, default each recipe's default output) the regenerated scan pairs are
    checked against (``check_regeneration=False``: no check, no dataset needed). seed: the filter
    batches' sampling and the bootstrap resamples. workers: processes the pairs of all the recipes are
    spread over (:func:`voxbench.scan.table.run_scan_tables`; the same rows for any number).

    Columns: ``parameter`` (the swept field), ``value`` (its value), ``dataset``, ``method``,
    ``frames``, ``failures``; ``rms_forward_m`` with ``rms_forward_m_low`` / ``_high`` (95 %
    bootstrap over frames, m); ``rms_translation_m`` (m); ``rejected_share`` (voxels the filter
    rejected / voxels it saw, summed over frames; 0 for ``none``); ``ratio_to_none`` and
    ``ratio_to_2sigma`` (RMS forward of the row over that row's on the same frames, with
    ``_low`` / ``_high``: the paired 95 % interval; NaN where that row is absent). The per-frame
    table (:func:`voxbench.scan.table.run_scan_table`'s rows with ``parameter`` and ``value``) is
    ``pd.DataFrame(df.attrs["frames"])``; ``df.attrs["notes"]`` says what was left out.
    """
    from voxbench.scan.table import run_scan_tables

    rs = [_load(r) for r in recipes]
    parameter, values = swept_parameter(rs)
    methods, notes = _checked_methods(tuple(methods), estimator, datasets, len(rs))
    tables = [
        _sweep_table(
            recipe,
            None if datasets is None else datasets[i],
            methods,
            estimator,
            monitor_threshold_m,
            dict(split=split, max_frames=max_frames, check_regeneration=check_regeneration, seed=seed),
        )
        for i, recipe in enumerate(rs)
    ]
    summaries, frames = [], []
    for recipe, value, df in zip(rs, values, run_scan_tables(tables, workers=workers, progress=progress)):
        short = {v: k for k, v in METHOD_ROWS.items()}
        df["method"] = df["method"].map(short)
        df.insert(0, "value", value)
        df.insert(0, "parameter", parameter)
        frames.append(df)
        summaries += _summary_rows(df, recipe, parameter, value, methods, seed)
    out = pd.DataFrame(summaries)
    out.attrs["frames"] = pd.concat(frames, ignore_index=True).to_dict(
        "records"
    )  # records: attrs are copied and compared
    out.attrs["notes"] = notes
    return out


def _checked_methods(methods: tuple, estimator, datasets, n_recipes: int) -> tuple[tuple, list[str]]:
    """The sweep's methods, checked (and the datasets' count), without ``2sigma+dnn`` when there is no estimator;
    (methods, notes saying what was left out)."""
    unknown = [m for m in methods if m not in METHOD_ROWS]
    if unknown or not methods:
        raise ValueError(
            f"run_sweep: unknown method {unknown[0]!r}; known: {', '.join(METHOD_ROWS)}"
            if unknown
            else "run_sweep: give at least one method"
        )
    if datasets is not None and len(datasets) != n_recipes:
        raise ValueError(f"run_sweep: {len(datasets)} datasets for {n_recipes} recipes")
    notes = []
    if "2sigma+dnn" in methods and estimator is None:
        methods = tuple(m for m in methods if m != "2sigma+dnn")
        notes.append("no DNN estimator given: the 2sigma+dnn row is left out")
    return methods, notes


def _sweep_table(recipe, dataset, methods: tuple, estimator, monitor_threshold_m, common: dict) -> dict:
    """The :func:`voxbench.scan.table.run_scan_tables` spec of one recipe of a sweep: its D2D rows of ``methods``, no
    peers (``common``: split, max_frames, check_regeneration, seed)."""
    from voxbench.scan.filters import standard_filters

    everything = standard_filters(
        estimator if "2sigma+dnn" in methods else None,
        bias_threshold_m=recipe.dataset.bias_threshold_m,
        monitor_threshold_m=monitor_threshold_m,
    )
    return dict(
        recipe=recipe,
        split=common["split"],
        filters={METHOD_ROWS[m]: everything[METHOD_ROWS[m]] for m in methods},
        peers=(),
        max_frames=common["max_frames"],
        dataset=dataset,
        check_regeneration=common["check_regeneration"],
        seed=common["seed"],
    )


def _summary_rows(df: pd.DataFrame, recipe, parameter: str, value, methods: tuple, seed: int) -> list[dict]:
    """One sweep row per method of one recipe's table ``df`` (short method names): the summary, the rejected share and
    the paired ratios to the ``none`` and ``2sigma`` rows."""
    from voxbench.scan.summary import summarize

    s = summarize(df, seed=seed).set_index("method")
    rows = []
    for m in methods:
        g = df[df["method"] == m]
        seen = (g["n_voxels"] + g["n_rejected"]).sum()
        row = {
            "parameter": parameter,
            "value": value,
            "dataset": recipe.dataset.name,
            "method": m,
            "frames": int(s.loc[m, "frames"]),
            "failures": int(s.loc[m, "failures"]),
            "rms_forward_m": s.loc[m, "rms_forward_m"],
            "rms_forward_m_low": s.loc[m, "rms_forward_m_low"],
            "rms_forward_m_high": s.loc[m, "rms_forward_m_high"],
            "rms_translation_m": s.loc[m, "rms_translation_m"],
            "rejected_share": float(g["n_rejected"].sum() / seen) if seen > 0 else np.nan,
        }
        for ref in ("none", "2sigma"):
            if ref in methods and ref != m:
                r = _ratio(g[["frame", "forward_m"]], df[df["method"] == ref][["frame", "forward_m"]], seed)
            else:
                r = (np.nan, np.nan, np.nan)
            row.update({f"ratio_to_{ref}": r[0], f"ratio_to_{ref}_low": r[1], f"ratio_to_{ref}_high": r[2]})
        rows.append(row)
    return rows


def _interval_cm(v, lo, hi) -> str:
    return "-" if not np.isfinite(v) else f"{100 * v:.2f} [{100 * lo:.2f}, {100 * hi:.2f}]"


def _ratio_text(v, lo, hi) -> str:
    return "-" if not np.isfinite(v) else f"{v:.2f} [{lo:.2f}, {hi:.2f}]"


def sweep_markdown(df: pd.DataFrame, *, title: str, what: str = "", plot: str | None = None) -> str:
    """A short Markdown section of a :func:`run_sweep` frame: one row per (value, method), RMS forward (cm)
    with its interval, the paired ratios to no rejection and to 2-sigma, the rejected share; notes after."""
    rows = [
        {
            "value": f"{r.value:g}",
            "dataset": r.dataset,
            "method": r.method,
            "frames": r.frames,
            "RMS forward (cm) [95%]": _interval_cm(r.rms_forward_m, r.rms_forward_m_low, r.rms_forward_m_high),
            "/ none [95%]": _ratio_text(r.ratio_to_none, r.ratio_to_none_low, r.ratio_to_none_high),
            "/ 2sigma [95%]": _ratio_text(r.ratio_to_2sigma, r.ratio_to_2sigma_low, r.ratio_to_2sigma_high),
            "rejected": f"{100 * r.rejected_share:.1f}%",
        }
        for r in df.itertuples()
    ]
    lines = [f"### {title}", ""]
    if what:
        lines += [what, ""]
    lines += [pd.DataFrame(rows).to_markdown(index=False), ""]
    lines += [
        f"`{df['parameter'].iloc[0]}` is the swept field. Intervals: 95% percentile bootstrap over frames "
        "(`/ none`, `/ 2sigma`: the RMS ratio to that row on the same frames, paired). `rejected`: voxels the "
        "filter rejected at ICET's iteration 7 over the voxels it saw.",
        "",
    ]
    lines += [f"- {n}" for n in df.attrs.get("notes", [])]
    if plot:
        lines += ["", f"![{title}]({plot})"]
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------------------
# the shipped sweeps: the files
# --------------------------------------------------------------------------------------


def write_sweep(df: pd.DataFrame, out, spec: SweepSpec, *, quick: bool = False) -> dict[str, Path]:
    """Write a :func:`run_sweep` frame as ``<out>/<name>.csv`` (one row per value and method),
    ``<name>-frames.csv`` (one row per frame and method), ``<name>.png`` (:func:`~voxbench.plots.tables.plot_sweep`) and
    ``<name>.md`` (:func:`sweep_markdown`); returns the paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    name = spec.name
    paths = {
        "csv": out / f"{name}.csv",
        "frames": out / f"{name}-frames.csv",
        "png": out / f"{name}.png",
        "md": out / f"{name}.md",
    }
    df.to_csv(paths["csv"], index=False)
    if df.attrs.get("frames"):
        pd.DataFrame(df.attrs["frames"]).to_csv(paths["frames"], index=False)
    plot_sweep(df, paths["png"], spec.x_label)
    title = f"{spec.name.capitalize()} sweep" + (" (quick: -mini recipes)" if quick else "")
    paths["md"].write_text(sweep_markdown(df, title=title, what=spec.what, plot=paths["png"].name))
    return paths
