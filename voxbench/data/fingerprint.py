"""A dataset's statistical fingerprint: per split, its counts and the mean and RMS of the fields that characterise it.

The content hash says whether two files hold the same bytes; the fingerprint says whether they hold the same data to
within a tolerance, which is what a dataset regenerated on another machine can promise (the same definition,
:mod:`voxbench.definition`, gives the same arrays up to the last bits of a few values, and a voxel or two kept or
dropped where a point lies on a boundary). :class:`voxbench.data.DatasetWriter` computes it while it finalises (from
the rows it reads and hashes anyway: one pass, no extra read) and stores it in the metadata under ``fingerprint``
(derived from the arrays, so not part of the content hash). :func:`compute_fingerprint` recomputes it from a file.

Per split (``fingerprint["splits"][split]``):

- ``tasks``: the task count; ``frames``: rows of the frames table (-1 without one); ``bias_share``: the share of
  tasks labelled biased;
- ``fields``: for each of :data:`TASK_FINGERPRINT_FIELDS` and :data:`FRAME_FINGERPRINT_FIELDS`, ``{"n": rows with
  every component finite, "mean": ..., "rms": ...}`` over those rows, a number for a scalar field and a list of 3 for
  a vector field (``None`` when no row is finite, e.g. ``overlap`` of a KITTI dataset).

:func:`compare_fingerprints` sets two fingerprints side by side. The tolerance (:class:`FingerprintTolerance`,
:data:`DEFAULT_TOLERANCE`):

- a mean, an RMS or the bias share agrees when ``|a - b| <= max(absolute, relative * max(|a|, |b|))``, by default
  1 % relative with an absolute floor of 1e-4 (in the field's unit: m, m^2, points, rad; the floor keeps quantities
  whose mean is near zero, such as ``t_true``, from failing on noise);
- a count (``tasks``, ``frames``, a field's ``n``) agrees when ``|a - b| <= count_relative * max(a, b)``, by default
  0.1 %: exact below 1,000, one in a thousand above (a regenerated dataset may keep or drop a few voxels);
- a quantity present in one fingerprint only (a split, a field) disagrees.

A fingerprint is a check of the data, not an identity: two seeds of one recipe have nearly the same statistics, and
only the definition digest tells them apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FINGERPRINT_VERSION = 1

#: The task fields whose mean and RMS characterise a dataset: the truth, both D2D estimates and their errors, the
#: voxel shape, the point counts and the causes.
TASK_FINGERPRINT_FIELDS: tuple[str, ...] = (
    "t_true",
    "d2d_full",
    "d2d_sampled",
    "err_full",
    "err_sampled",
    "err_full_compact",
    "err_sampled_compact",
    "eigvals",
    "count_ref",
    "count_new",
    "range_m",
    "incidence_rad",
    "moving_share",
    "overlap",
    "foliage_share",
    "sweep_smear_m",
)
#: The frames-table fields of a scene (or KITTI) split that enter it.
FRAME_FINGERPRINT_FIELDS: tuple[str, ...] = ("speed_mps", "n_voxels", "n_dropped")


@dataclass(frozen=True)
class FingerprintTolerance:
    """How far two fingerprints may differ (see the module docstring): ``relative`` and ``absolute`` for means, RMS
    and the bias share, ``count_relative`` for counts."""

    relative: float = 0.01
    absolute: float = 1e-4
    count_relative: float = 0.001

    def __post_init__(self):
        for name in ("relative", "absolute", "count_relative"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                raise ValueError(f"FingerprintTolerance.{name} must be a number >= 0, got {v!r}")

    def allowed(self, a: float, b: float, *, count: bool) -> float:
        """The largest ``|a - b|`` that agrees."""
        if count:
            return self.count_relative * max(abs(a), abs(b))
        return max(self.absolute, self.relative * max(abs(a), abs(b)))


DEFAULT_TOLERANCE = FingerprintTolerance()


class _Moments:
    """Streaming sum and sum of squares (float64) over the finite rows of one field."""

    __slots__ = ("n", "total", "squares")

    def __init__(self, width: int):
        self.n = 0
        self.total = np.zeros(width)
        self.squares = np.zeros(width)

    def add(self, rows: np.ndarray) -> None:
        a = np.asarray(rows, dtype=np.float64)
        a = a.reshape(len(a), int(np.prod(a.shape[1:], dtype=np.int64)))
        finite = np.isfinite(a).all(axis=1)
        if not finite.all():
            a = a[finite]
        self.n += len(a)
        self.total += a.sum(axis=0)
        self.squares += np.square(a).sum(axis=0)

    def result(self, vector: bool) -> dict:
        if self.n == 0:
            mean = rms = None
        else:
            m, r = self.total / self.n, np.sqrt(self.squares / self.n)
            mean, rms = (m.tolist(), r.tolist()) if vector else (float(m[0]), float(r[0]))
        return {"n": int(self.n), "mean": mean, "rms": rms}


class FingerprintAccumulator:
    """Builds a fingerprint from rows fed in any blocks: ``add(split, group, name, rows)`` for the fields it knows
    (others are ignored), ``result()`` the JSON-ready dict. :class:`~voxbench.data.DatasetWriter` feeds it the rows it
    hashes; :func:`compute_fingerprint` the rows of a file."""

    def __init__(self):
        self._splits: dict[str, dict] = {}

    def _split(self, split: str) -> dict:
        return self._splits.setdefault(split, {"tasks": 0, "frames": -1, "biased": 0, "fields": {}, "vector": {}})

    def add(self, split: str, group: str, name: str, rows) -> None:
        s = self._split(split)
        rows = np.asarray(rows)
        if group == "tasks" and name == "bias_label":
            s["tasks"] += len(rows)
            s["biased"] += int(np.count_nonzero(rows))
            return
        if group == "frames" and name == "time_s":  # one row per frame; any frame field would do
            s["frames"] = max(s["frames"], 0) + len(rows)
        wanted = TASK_FINGERPRINT_FIELDS if group == "tasks" else FRAME_FINGERPRINT_FIELDS
        if name not in wanted:
            return
        key = name if group == "tasks" else f"frames.{name}"
        width = int(np.prod(rows.shape[1:], dtype=np.int64))
        if key not in s["fields"]:
            s["fields"][key] = _Moments(width)
            s["vector"][key] = rows.ndim > 1
        s["fields"][key].add(rows)

    def result(self) -> dict:
        splits = {}
        for split in sorted(self._splits):
            s = self._splits[split]
            splits[split] = {
                "tasks": int(s["tasks"]),
                "frames": int(s["frames"]),
                "bias_share": float(s["biased"] / s["tasks"]) if s["tasks"] else 0.0,
                "fields": {k: m.result(s["vector"][k]) for k, m in sorted(s["fields"].items())},
            }
        return {"version": FINGERPRINT_VERSION, "splits": splits}


def compute_fingerprint(dataset) -> dict:
    """The fingerprint of a dataset file (a path, an id or an open :class:`~voxbench.data.VoxelDataset`), read in
    chunk-aligned blocks; equal, to float rounding, to the one its writer stored."""
    from voxbench.data.hashing import block_rows
    from voxbench.data.reader import VoxelDataset, open_dataset

    own = not isinstance(dataset, VoxelDataset)
    ds = open_dataset(dataset) if own else dataset
    try:
        acc = FingerprintAccumulator()
        for split in ds.splits:
            g = ds.h5[split]
            groups = [("tasks", ("bias_label", *TASK_FINGERPRINT_FIELDS))]
            if "frames" in g:
                groups.append(("frames", ("time_s", *FRAME_FINGERPRINT_FIELDS)))
            for group, names in groups:
                for name in names:
                    dset = g[group][name]
                    step = block_rows(dset)
                    if dset.shape[0] == 0:
                        acc.add(split, group, name, dset[()])
                    for lo in range(0, dset.shape[0], step):
                        acc.add(split, group, name, dset[lo : lo + step])
        return acc.result()
    finally:
        if own:
            ds.close()


def dataset_fingerprint(dataset) -> dict:
    """The fingerprint stored in an open dataset's metadata, else computed from its arrays (older files)."""
    stored = dataset.metadata.get("fingerprint")
    return stored if isinstance(stored, dict) else compute_fingerprint(dataset)


@dataclass(frozen=True)
class FingerprintRow:
    """One quantity of a comparison: ``split``, ``quantity`` (``tasks``, ``t_true.mean[0]``, ...), the two values
    (None: absent on that side), the largest difference that agrees and whether they agree."""

    split: str
    quantity: str
    a: float | None
    b: float | None
    allowed: float
    within: bool

    @property
    def difference(self) -> float | None:
        return None if self.a is None or self.b is None else abs(self.a - self.b)


@dataclass
class FingerprintComparison:
    """The result of :func:`compare_fingerprints`: ``rows`` (every quantity), ``ok`` (all within tolerance),
    ``outside`` (the rows that are not) and :meth:`format`."""

    rows: list[FingerprintRow]
    tolerance: FingerprintTolerance = field(default_factory=FingerprintTolerance)
    labels: tuple[str, str] = ("a", "b")

    @property
    def outside(self) -> list[FingerprintRow]:
        return [r for r in self.rows if not r.within]

    @property
    def ok(self) -> bool:
        return not self.outside

    def summary(self) -> str:
        """One line: how many quantities agree under which tolerance (the first line of :meth:`format`)."""
        t = self.tolerance
        a, b = self.labels
        return (
            f"fingerprints {a} vs {b}: {len(self.rows) - len(self.outside)} of {len(self.rows)} quantities within "
            f"tolerance (means and RMS {100 * t.relative:g}% relative or {t.absolute:g} absolute, counts "
            f"{100 * t.count_relative:g}%)"
        )

    def format(self, *, limit: int = 12) -> str:
        """A few lines: how many quantities agree under which tolerance, then the rows outside it (at most ``limit``)
        or, when all agree, the ``limit`` closest to their tolerance."""
        a, b = self.labels
        head = self.summary()
        if self.outside:
            shown, title = self.outside, "outside tolerance"
        else:

            def closeness(r):
                return (r.difference or 0.0) / r.allowed if r.allowed else float(bool(r.difference))

            shown, title = sorted(self.rows, key=closeness, reverse=True), "closest to their tolerance"
        lines = [head, f"  {title}:"]

        def num(v):
            return "absent" if v is None else f"{v:.6g}"

        for r in shown[:limit]:
            diff = "" if r.difference is None else f", differ by {r.difference:.3g} (allowed {r.allowed:.3g})"
            lines.append(f"    {r.split} {r.quantity}: {a} {num(r.a)}, {b} {num(r.b)}{diff}")
        if len(shown) > limit:
            lines.append(f"    ... and {len(shown) - limit} more")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format()


def _flatten(split_fp: dict) -> dict[str, tuple[float | None, bool]]:
    """``{quantity: (value, is_count)}`` of one split's fingerprint."""
    out: dict[str, tuple[float | None, bool]] = {
        "tasks": (split_fp.get("tasks"), True),
        "frames": (split_fp.get("frames"), True),
        "bias_share": (split_fp.get("bias_share"), False),
    }
    for name, stats in (split_fp.get("fields") or {}).items():
        out[f"{name}.n"] = (stats.get("n"), True)
        for kind in ("mean", "rms"):
            v = stats.get(kind)
            if isinstance(v, list):
                for i, x in enumerate(v):
                    out[f"{name}.{kind}[{i}]"] = (x, False)
            else:
                out[f"{name}.{kind}"] = (v, False)
    return out


def compare_fingerprints(
    a: dict,
    b: dict,
    *,
    tolerance: FingerprintTolerance = DEFAULT_TOLERANCE,
    labels: tuple[str, str] = ("a", "b"),
    splits=None,
) -> FingerprintComparison:
    """Every quantity of two fingerprints side by side, each within ``tolerance`` or not (the rule: module docstring:
    means, RMS and the bias share ``max(1e-4, 1 % of the larger)``; counts 0.1 % of the larger; a quantity on one
    side only disagrees). labels: how :meth:`FingerprintComparison.format` names the two.

    splits: None, every split of either side (one on one side only disagrees: a whole dataset against a whole
    dataset); else only these splits (a split named here and absent on one side still disagrees), e.g. the splits
    a release holds against the fingerprint of the full dataset it was cut from."""
    if not isinstance(a, dict) or not isinstance(b, dict):
        raise TypeError("compare_fingerprints: expected two fingerprint dicts")
    sa, sb = a.get("splits") or {}, b.get("splits") or {}
    names = set(sa) | set(sb) if splits is None else {splits} if isinstance(splits, str) else set(splits)
    rows = []
    for split in sorted(names):
        fa, fb = _flatten(sa.get(split, {})), _flatten(sb.get(split, {}))
        for quantity in list(dict.fromkeys([*fa, *fb])):
            va, count = fa.get(quantity, (None, False))
            vb, count_b = fb.get(quantity, (None, False))
            count = count or count_b
            if va is None or vb is None:
                # both absent (no finite row on either side) agree; one side only does not
                rows.append(FingerprintRow(split, quantity, va, vb, 0.0, va is None and vb is None))
                continue
            allowed = tolerance.allowed(float(va), float(vb), count=count)
            rows.append(FingerprintRow(split, quantity, va, vb, allowed, abs(float(va) - float(vb)) <= allowed))
    return FingerprintComparison(rows, tolerance, labels)


def format_fingerprint(fingerprint: dict, *, indent: str = "  ") -> str:
    """The fingerprint as text, a block per split (counts, then each field's mean and RMS), as ``voxbench info``
    prints it."""

    def num(v):
        if v is None:
            return "-"
        if isinstance(v, list):
            return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        return f"{v:.4g}"

    lines = []
    for split, s in (fingerprint.get("splits") or {}).items():
        frames = f", {s['frames']} frames" if s.get("frames", -1) >= 0 else ""
        lines.append(f"{indent}{split}: {s.get('tasks')} tasks{frames}, bias share {num(s.get('bias_share'))}")
        for name, stats in (s.get("fields") or {}).items():
            lines.append(
                f"{indent}  {name:<22} mean {num(stats.get('mean'))}  rms {num(stats.get('rms'))}"
                + (
                    f"  ({stats['n']} finite)"
                    if stats.get("n") != s.get("tasks") and not name.startswith("frames.")
                    else ""
                )
            )
    return "\n".join(lines)
