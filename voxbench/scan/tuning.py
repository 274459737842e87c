"""Table II's validation protocol: every row's tunables chosen on the validation split, then fixed for test.

The grids are declared in ``voxbench/scan/tuning.toml`` (:data:`PROTOCOL_PATH`): for each peer row, dotted
paths into ``voxbench/scan/peers.toml`` and their candidate values; for each D2D row, options of
:func:`~voxbench.scan.icet.solve_scan_points`. Every candidate is a row of one Table II run on the
first ``frames`` pairs of the validation split (:func:`tuning_table`); the lowest ``criterion`` wins
(ties: the value listed first), and the choice is what the test table runs (:meth:`Tuning.peer_rows`,
:meth:`Tuning.d2d_options`)::

    protocol = load_protocol()
    (df,) = run_scan_tables([tuning_table(recipe, dataset, protocol, dnn=hybrid)])
    tuning = choose(df, protocol, dataset_id=..., content_hash=...)
    peers = tuning.peer_rows(PEERS)      # the tuned rows and, beside each, its "(defaults)" row
    filters = standard_filters(hybrid, options=tuning.d2d_options())
"""

from __future__ import annotations

import copy
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import pandas as pd

from voxbench.data.files import read_toml

PROTOCOL_PATH = Path(__file__).with_name("tuning.toml")
#: The suffix of a peer row run with ``voxbench/scan/peers.toml``'s settings, beside its tuned row.
DEFAULTS_SUFFIX = " (defaults)"
#: The D2D rows a protocol may tune (the peer rows: the methods of voxbench.scan.names.PEERS).
TUNABLE_D2D_ROWS = ("D2D Geman-McClure", "D2D 2-sigma", "D2D 2-sigma + DNN", "D2D consensus")


def defaults_row(row: str) -> str:
    """The name of a tuned peer row's default-settings twin: ``"small_gicp-gicp (defaults)"``."""
    return row + DEFAULTS_SUFFIX


@dataclass(frozen=True)
class Protocol:
    """A parsed ``tuning.toml``: ``split`` and the first ``frames`` pairs of it that every candidate runs on;
    ``criterion`` (a :data:`voxbench.scan.summary.SUMMARY_STATISTICS` name, lower is better); ``peers``: {row: {dotted
    path into peers.toml: candidate values}}; ``d2d``: {row: {solver option: candidate values}};
    ``keep_default_within_interval``: see :func:`choose`."""

    split: str
    frames: int
    criterion: str
    peers: dict
    d2d: dict
    source: str = "<protocol>"
    keep_default_within_interval: bool = True

    def grids(self) -> dict:
        """{row: {field: values}} of every tuned row, peers first, in the file's order."""
        return {**self.peers, **self.d2d}

    def candidates(self, row: str) -> list[tuple[str, dict]]:
        """(label, {field: value}) of every grid point of ``row``, in grid order (the first field varies slowest)."""
        grid = self.grids()[row]
        out = []
        for values in itertools.product(*grid.values()):
            chosen = dict(zip(grid, values))
            out.append((candidate_label(row, chosen), chosen))
        return out

    def scoring(self) -> str:
        """What decides a candidate's score (split, frames, criterion), as canonical JSON: a stored candidate's score
        is reused by any protocol alike in these (:func:`missing_candidates`)."""
        return json.dumps({"split": self.split, "frames": self.frames, "criterion": self.criterion}, sort_keys=True)

    def fingerprint(self) -> str:
        """What decides a tuning's outcome (split, frames, criterion, grids), as canonical JSON: a stored tuning is
        reused as it is only by the protocol that made it."""
        return json.dumps(
            {
                "split": self.split,
                "frames": self.frames,
                "criterion": self.criterion,
                "keep_default_within_interval": self.keep_default_within_interval,
                "grids": self.grids(),
            },
            sort_keys=True,
        )


def candidate_label(row: str, values: Mapping) -> str:
    """A candidate's row name in the tuning table: ``"small_gicp-gicp [downsampling_resolution_m=0.1, ...]"``."""
    return f"{row} [{', '.join(f'{short_name(k)}={v}' for k, v in values.items())}]"


def short_name(path: str) -> str:
    """The last part of a dotted settings path: ``"small_gicp.vgicp.voxel_resolution_m"`` -> ``"voxel_resolution_m"``."""
    return path.rsplit(".", 1)[-1]


def load_protocol(path: str | Path | None = None) -> Protocol:
    """The protocol of a ``tuning.toml`` (default :data:`PROTOCOL_PATH`), checked: a ``ValueError`` names the file
    and the field that is missing, unknown or out of range."""
    path = Path(PROTOCOL_PATH if path is None else path)
    return parse_protocol(read_toml(path, "tuning protocol"), source=str(path))


def parse_protocol(data: Mapping, source: str = "<protocol>") -> Protocol:
    """:func:`load_protocol` of a mapping of the file's fields."""
    from voxbench.scan import peers as peer_methods
    from voxbench.scan.settings import SOLVE_OPTIONS
    from voxbench.scan.names import CONSENSUS_OPTION, PEERS
    from voxbench.scan.summary import SUMMARY_STATISTICS

    known = ("split", "frames", "criterion", "keep_default_within_interval", "peers", "d2d")
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"{source}: unknown field {unknown[0]!r}; known: {', '.join(known)}")
    keep = data.get("keep_default_within_interval", True)
    if not isinstance(keep, bool):
        raise ValueError(f"{source}: keep_default_within_interval must be true or false, got {keep!r}")
    split = data.get("split")
    if split not in ("train", "val"):
        raise ValueError(f"{source}: split must be 'train' or 'val' (nothing is tuned on test), got {split!r}")
    frames = data.get("frames")
    if not isinstance(frames, int) or isinstance(frames, bool) or frames < 1:
        raise ValueError(f"{source}: frames must be an integer >= 1, got {frames!r}")
    criteria = [name for name, _, _ in SUMMARY_STATISTICS]
    if data.get("criterion") not in criteria:
        raise ValueError(f"{source}: criterion must be one of {criteria}, got {data.get('criterion')!r}")
    base = peer_methods.load_settings()
    peers = {}
    for row, grid in dict(data.get("peers", {})).items():
        if row not in PEERS:
            raise ValueError(f"{source}: [peers.{row!r}]: not a peer method; known: {', '.join(PEERS)}")
        peers[row] = _grid(grid, f"{source}: [peers.{row!r}]")
        for values in itertools.product(*peers[row].values()):
            try:
                peer_methods.validate_settings(apply_settings(base, dict(zip(peers[row], values))), source)
            except (KeyError, ValueError, TypeError) as err:
                raise ValueError(f"{source}: [peers.{row!r}]: {err}") from None
    d2d = {}
    for row, grid in dict(data.get("d2d", {})).items():
        if row not in TUNABLE_D2D_ROWS:
            raise ValueError(f"{source}: [d2d.{row!r}]: not a tunable D2D row; known: {', '.join(TUNABLE_D2D_ROWS)}")
        d2d[row] = _grid(grid, f"{source}: [d2d.{row!r}]")
        bad = [
            k
            for k in d2d[row]
            if (k not in SOLVE_OPTIONS and k != CONSENSUS_OPTION) or k in ("voxel_filter", "pre_filter")
        ]
        if bad:
            raise ValueError(f"{source}: [d2d.{row!r}]: {bad[0]!r} is not an option of solve_scan_points")
    return Protocol(split, frames, data["criterion"], peers, d2d, source, keep)


def _grid(grid, where: str) -> dict:
    if not isinstance(grid, Mapping) or not grid:
        raise ValueError(f"{where}: expected a table of fields and their candidate values")
    out = {}
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}: {key!r} must be a non-empty list of candidate values, got {values!r}")
        if len(set(map(repr, values))) < len(values):
            raise ValueError(f"{where}: {key!r} lists a value twice: {values}")
        out[key] = tuple(values)
    return out


def apply_settings(settings: Mapping, values: Mapping) -> dict:
    """A deep copy of peers.toml ``settings`` with each dotted path of ``values`` set; a path that names no field is a
    ``KeyError`` naming it (a typo would otherwise tune nothing)."""
    out = copy.deepcopy(dict(settings))
    for path, value in values.items():
        *tables, name = path.split(".")
        node = out
        for t in tables:
            if not isinstance(node.get(t), dict):
                raise KeyError(f"{path!r}: peers.toml has no table {t!r} there")
            node = node[t]
        if name not in node and not (tables and tables[-1] == "adaptive_threshold" and name == "fixed_threshold"):
            raise KeyError(f"{path!r}: peers.toml has no field {name!r} there")
        node[name] = value
    return out


def tuning_table(recipe, dataset, protocol: Protocol, *, dnn=None, settings=None, only=None) -> dict:
    """The :func:`voxbench.scan.table.run_scan_tables` spec that scores every candidate of ``protocol`` on its split:
    one peer row (:class:`~voxbench.scan.rows.PeerRow`) or D2D row per grid point, the first ``frames`` pairs,
    checked against ``dataset``. The ``D2D 2-sigma + DNN`` grid runs only with ``dnn`` (the hybrid filter).
    only: the candidate labels to score (default: all), e.g. :func:`missing_candidates`."""
    from voxbench.scan import peers as peer_methods
    from voxbench.scan.filters import standard_filters
    from voxbench.scan.rows import PeerRow

    base = peer_methods.resolve_settings(settings)
    peers = [
        PeerRow(label, row, apply_settings(base, values))
        for row in protocol.peers
        for label, values in protocol.candidates(row)
        if only is None or label in only
    ]
    standard = standard_filters(dnn, early_iterations=())
    filters = {}
    for row in protocol.d2d:
        if row not in standard:  # the DNN row without a DNN
            continue
        spec = standard[row]
        factory, options = spec if isinstance(spec, tuple) else (spec, {})
        for label, values in protocol.candidates(row):
            if only is None or label in only:
                filters[label] = (factory, {**options, **values})
    return dict(
        recipe=recipe,
        split=protocol.split,
        filters=filters,
        peers=peers,
        max_frames=protocol.frames,
        dataset=dataset,
        settings=base,
        kiss_pipeline=False,
    )


@dataclass
class Tuning:
    """One scene's choice: ``chosen`` {row: {field: value}}, made on ``frames`` pairs of ``split`` of the dataset
    ``dataset_id`` (``content_hash``) by ``criterion``; ``scores``: one row per candidate (row, candidate, the
    field values, the criterion with its interval, frames, chosen); ``protocol``: :meth:`Protocol.fingerprint`."""

    scene: str
    dataset_id: str
    content_hash: str
    split: str
    frames: int
    criterion: str
    chosen: dict
    scores: pd.DataFrame = field(repr=False)
    protocol: str = ""
    borrowed_from: str = ""  # a control's tuning: the scene whose choice it takes

    def peer_rows(self, peers, settings=None, *, with_defaults: bool = True) -> list:
        """The test table's rows of the methods ``peers``: a tuned one with its chosen settings and, beside it (with
        ``with_defaults``), its :func:`defaults_row` with ``settings`` (default ``voxbench/scan/peers.toml``); one
        without a choice (no grid, or no validation frame scored it) under its own name with ``settings``."""
        from voxbench.scan import peers as peer_methods
        from voxbench.scan.rows import PeerRow

        base = peer_methods.resolve_settings(settings)
        rows = []
        for method in peers:
            if method in self.chosen:
                rows.append(PeerRow(method, method, apply_settings(base, self.chosen[method])))
                if with_defaults:
                    rows.append(PeerRow(defaults_row(method), method, None))
            else:
                rows.append(PeerRow(method, method, None))
        return rows

    def d2d_options(self) -> dict:
        """{D2D row: solver options chosen for it} (:func:`voxbench.scan.filters.standard_filters`' ``options``)."""
        return {row: dict(values) for row, values in self.chosen.items() if row in TUNABLE_D2D_ROWS}

    def setting_text(self, row: str) -> str:
        """``"downsampling_resolution_m 0.1, ..."``: the chosen values of ``row`` ('' when it was not tuned)."""
        values = self.chosen.get(row)
        return ", ".join(f"{short_name(k)} {v}" for k, v in values.items()) if values else ""

    def for_control(self, control: str) -> "Tuning":
        """This choice, taken by the static ``control`` recipe (which has no validation split)."""
        return Tuning(
            control,
            self.dataset_id,
            self.content_hash,
            self.split,
            self.frames,
            self.criterion,
            copy.deepcopy(self.chosen),
            self.scores,
            self.protocol,
            borrowed_from=self.scene,
        )

    def to_json(self) -> str:
        return json.dumps(
            {
                "scene": self.scene,
                "dataset_id": self.dataset_id,
                "content_hash": self.content_hash,
                "split": self.split,
                "frames": self.frames,
                "criterion": self.criterion,
                "protocol": self.protocol,
                "chosen": self.chosen,
                "scores": json.loads(self.scores.to_json(orient="records")),
            },
            indent=1,
        )

    @classmethod
    def from_json(cls, text: str, source: str = "<tuning>") -> "Tuning":
        try:
            d = json.loads(text)
            return cls(
                d["scene"],
                d["dataset_id"],
                d["content_hash"],
                d["split"],
                int(d["frames"]),
                d["criterion"],
                d["chosen"],
                pd.DataFrame(d["scores"]),
                d["protocol"],
            )
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{source}: not a tuning record ({err})") from None


def candidate_scores(df: pd.DataFrame, protocol: Protocol) -> dict:
    """{candidate label: its score} of the tuning table ``df`` (:func:`tuning_table`'s rows): ``protocol.criterion``
    with its 95 % frame-bootstrap interval, ``median_ms`` and ``frames`` (the stored form, :meth:`Tuning.to_json`)."""
    from voxbench.scan.summary import summarize

    c = protocol.criterion
    return {
        r["method"]: {
            c: float(r[c]),
            f"{c}_low": float(r[f"{c}_low"]),
            f"{c}_high": float(r[f"{c}_high"]),
            "median_ms": float(r["median_ms"]),
            "frames": int(r["frames"]),
        }
        for r in summarize(df).to_dict("records")
    }


def stored_scores(tuning: "Tuning | None", protocol: Protocol, content_hash: str) -> dict:
    """{candidate label: score} of a stored ``tuning`` that ``protocol`` can reuse: made on the same dataset (its
    content hash) and scored alike (:meth:`Protocol.scoring`); {} otherwise."""
    if tuning is None or tuning.content_hash != content_hash or not len(tuning.scores):
        return {}
    scoring = json.loads(protocol.scoring())
    if (tuning.split, tuning.frames, tuning.criterion) != (scoring["split"], scoring["frames"], scoring["criterion"]):
        return {}
    keys = (tuning.criterion, f"{tuning.criterion}_low", f"{tuning.criterion}_high", "median_ms", "frames")
    return {r["candidate"]: {k: r[k] for k in keys} for r in tuning.scores.to_dict("records")}


def missing_candidates(protocol: Protocol, scores: Mapping, *, dnn: bool = True) -> set:
    """The candidate labels of ``protocol`` that ``scores`` lacks (the ``D2D 2-sigma + DNN`` grid only with ``dnn``)."""
    return {
        label
        for row in protocol.grids()
        if dnn or row != "D2D 2-sigma + DNN"
        for label, _ in protocol.candidates(row)
        if label not in scores
    }


def choose(df: pd.DataFrame, protocol: Protocol, *, scene: str, dataset_id: str, content_hash: str) -> Tuning:
    """The choice of every grid of ``protocol`` from the tuning table ``df`` (:func:`tuning_table`'s rows):
    :func:`choose_from_scores` of its :func:`candidate_scores`."""
    return choose_from_scores(
        candidate_scores(df, protocol), protocol, scene=scene, dataset_id=dataset_id, content_hash=content_hash
    )


def choose_from_scores(
    scores: Mapping, protocol: Protocol, *, scene: str, dataset_id: str, content_hash: str
) -> Tuning:
    """The choice of every grid of ``protocol`` from its candidates' ``scores`` ({label: :func:`candidate_scores`'
    record}): per row, the candidate with the lowest ``criterion`` (a candidate without a finite value never wins;
    ties: the first), unless ``protocol.keep_default_within_interval`` and the default's (the first candidate's)
    value lies inside the winner's 95 % interval over frames: then the default stays (a difference the frames cannot
    resolve is not a reason to move off the default; the one-standard-error rule's idea)."""
    records, chosen = [], {}
    for row in protocol.grids():
        best, best_value, best_record = None, math.inf, None
        for label, values in protocol.candidates(row):
            r = scores.get(label)
            if r is None:  # a grid whose row did not run (the DNN row without a DNN)
                continue
            value = float(r[protocol.criterion])
            records.append(
                {
                    "row": row,
                    "candidate": label,
                    **{short_name(k): v for k, v in values.items()},
                    protocol.criterion: value,
                    f"{protocol.criterion}_low": float(r[f"{protocol.criterion}_low"]),
                    f"{protocol.criterion}_high": float(r[f"{protocol.criterion}_high"]),
                    "median_ms": float(r["median_ms"]),
                    "frames": int(r["frames"]),
                }
            )
            if math.isfinite(value) and value < best_value:
                best, best_value, best_record = values, value, records[-1]
        if best is not None and protocol.keep_default_within_interval:
            default_label, default_values = protocol.candidates(row)[0]
            default = next((r for r in records if r["candidate"] == default_label), None)
            low, high = best_record[f"{protocol.criterion}_low"], best_record[f"{protocol.criterion}_high"]
            if default is not None and low <= default[protocol.criterion] <= high:
                best = default_values  # the winner is not better than the default beyond its interval
        if best is not None:
            chosen[row] = dict(best)
    scores = pd.DataFrame(records)
    if len(scores):
        scores["chosen"] = [
            chosen.get(rec["row"]) is not None and rec["candidate"] == candidate_label(rec["row"], chosen[rec["row"]])
            for rec in records
        ]
    return Tuning(
        scene,
        dataset_id,
        content_hash,
        protocol.split,
        protocol.frames,
        protocol.criterion,
        chosen,
        scores,
        protocol.fingerprint(),
    )
