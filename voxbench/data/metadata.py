"""The metadata record of a voxbench dataset: dataset ids, required keys, canonical JSON.

Modelled on Minari's: one JSON record per dataset (stored in the HDF5 root attribute
``metadata``) that names the dataset (``voxbench/<name>-v<N>``) and says how it was made.
Keys (see docs/interfaces.md):

- given by the generator: ``dataset_id``, ``recipe`` (full TOML text), ``seed``, ``family``,
  ``sensor`` (None for families without a lidar), ``grid``, ``points_per_voxel``, ``bias_threshold_m`` (m), optionally
  ``dropped`` {reason: n}, ``class_names`` (list indexed by ``class_id``, or {id: name}) and
  ``provenance`` (free-form: host, timings, git commit; not part of the content hash);
  :func:`voxbench.generate.generate` also writes ``definition_digest`` (64 hex digits, the dataset's identity:
  :func:`voxbench.definition.definition_digest`) and ``generator_version`` (int,
  :data:`voxbench.definition.GENERATOR_VERSION`); both define the content and enter the hash;
- filled by :class:`voxbench.data.DatasetWriter`: ``format_version``, ``voxbench_version``,
  ``counts`` {split: n_tasks}, ``dropped`` (summed over shards), ``content_hash``, ``created`` and
  ``fingerprint`` (per-split counts and per-field means and RMS, :mod:`voxbench.data.fingerprint`;
  derived from the arrays, so not hashed).

Every key except :data:`HASH_EXCLUDED_KEYS` defines the content and enters the hash.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import PurePath

import numpy as np

from voxbench.data.schema import FORMAT_VERSION, FRAMELESS_FORMAT_VERSION

#: Formats read: the current one, and the frameless format (the object families' files, the same in both).
READABLE_FORMAT_VERSIONS = (FRAMELESS_FORMAT_VERSION, FORMAT_VERSION)

# ``voxbench/<name>-v<N>``: name in lowercase words joined by '-' or '_', N without leading zeros.
DATASET_ID_RE = re.compile(r"^voxbench/(?P<name>[a-z0-9]+(?:[-_][a-z0-9]+)*)-v(?P<version>0|[1-9][0-9]*)$")

REQUIRED_KEYS: tuple[str, ...] = (
    "dataset_id",
    "recipe",
    "seed",
    "family",
    "sensor",
    "grid",
    "points_per_voxel",
    "bias_threshold_m",
)
WRITER_KEYS: tuple[str, ...] = ("format_version", "voxbench_version", "counts", "dropped", "content_hash", "created")
# Provenance, not content: two files that differ only in these hold the same dataset. The fingerprint is
# derived from the arrays (computed while they are hashed), so it adds nothing the hash does not already pin.
HASH_EXCLUDED_KEYS: frozenset[str] = frozenset(
    {"content_hash", "created", "voxbench_version", "provenance", "fingerprint"}
)


def parse_dataset_id(dataset_id: str) -> tuple[str, int]:
    """Split ``voxbench/<name>-v<N>`` into ``(name, N)``; raises ``ValueError`` naming a bad id."""
    m = DATASET_ID_RE.match(dataset_id) if isinstance(dataset_id, str) else None
    if m is None:
        raise ValueError(
            f"invalid dataset id {dataset_id!r}: expected 'voxbench/<name>-v<N>' with a lowercase name "
            "of letters and digits joined by '-' or '_' and a version N without leading zeros, e.g. 'voxbench/forest-mini-v0'"
        )
    return m.group("name"), int(m.group("version"))


def validate_dataset_id(dataset_id: str) -> str:
    """Return ``dataset_id`` unchanged if it is a valid voxbench id, else raise ``ValueError`` naming it."""
    parse_dataset_id(dataset_id)
    return dataset_id


def _json_default(obj):
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON-serialisable: {obj!r}")


def _nonfinite_key(obj, where: str = "") -> str | None:
    """The key path (``a.b[2]``) of the first NaN or infinity in a JSON-like value, or None."""
    if isinstance(obj, (float, np.floating)):
        return where if not math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return where if obj.dtype.kind == "f" and not np.isfinite(obj).all() else None
    if isinstance(obj, dict):
        items = ((f"{where}.{k}" if where else str(k), v) for k, v in obj.items())
    elif isinstance(obj, (list, tuple)):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(obj))
    else:
        return None
    for key, value in items:
        found = _nonfinite_key(value, key)
        if found is not None:
            return found
    return None


def to_json(metadata: dict) -> str:
    """Serialise a metadata record: sorted keys, strict JSON (no NaN), numpy scalars/arrays as plain values."""
    try:
        return json.dumps(
            metadata, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False, default=_json_default
        )
    except ValueError:  # NaN / inf
        key = _nonfinite_key(metadata)
        raise ValueError(f"metadata key {key!r} is NaN or infinite, which JSON cannot store") from None


def normalize_metadata(metadata: dict) -> dict:
    """A plain-JSON copy of ``metadata`` (tuples become lists, numpy scalars Python numbers)."""
    if not isinstance(metadata, dict):
        raise TypeError(f"metadata must be a dict, got {type(metadata).__name__}")
    return json.loads(to_json(metadata))


def content_metadata(metadata: dict) -> dict:
    """The keys of ``metadata`` that define the content: all but :data:`HASH_EXCLUDED_KEYS`."""
    return {k: v for k, v in metadata.items() if k not in HASH_EXCLUDED_KEYS}


def canonical_metadata_bytes(metadata: dict) -> bytes:
    """UTF-8 canonical JSON (sorted keys, no spaces) of :func:`content_metadata`, as hashed."""
    return to_json(content_metadata(normalize_metadata(metadata))).encode("utf-8")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def validate_metadata(metadata: dict, *, where: str = "metadata", complete: bool = False) -> dict:
    """Check a metadata record; return its normalised copy. Raises ``ValueError`` naming the key.

    ``complete=False`` checks what a generator passes to the writer; ``complete=True`` also
    checks the keys the writer fills (a finished dataset's record).
    """
    meta = normalize_metadata(metadata)
    if "format_version" in meta and meta["format_version"] not in READABLE_FORMAT_VERSIONS:
        raise ValueError(
            f"{where}: format_version is {meta['format_version']!r}, this voxbench reads {list(READABLE_FORMAT_VERSIONS)}"
        )
    required = REQUIRED_KEYS + (WRITER_KEYS if complete else ())
    missing = [k for k in required if k not in meta]
    if missing:
        raise ValueError(f"{where}: missing keys {missing}")
    try:
        validate_dataset_id(meta["dataset_id"])
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    checks = {
        "recipe": lambda v: isinstance(v, str),
        "seed": lambda v: _is_int(v) and v >= 0,
        "family": lambda v: isinstance(v, str) and v != "",
        "sensor": lambda v: v is None or isinstance(v, (str, dict)),
        "grid": lambda v: isinstance(v, (str, dict)),
        "points_per_voxel": lambda v: _is_int(v) and v >= 1,
        "bias_threshold_m": lambda v: (
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        ),
        "dropped": lambda v: (
            isinstance(v, dict) and all(isinstance(k, str) and _is_int(n) and n >= 0 for k, n in v.items())
        ),
        "counts": lambda v: (
            isinstance(v, dict) and all(isinstance(k, str) and _is_int(n) and n >= 0 for k, n in v.items())
        ),
        "content_hash": lambda v: isinstance(v, str) and re.fullmatch(r"[0-9a-f]{64}", v) is not None,
        "created": lambda v: isinstance(v, str),
        "voxbench_version": lambda v: isinstance(v, str),
        "class_names": lambda v: (
            v is None
            or (isinstance(v, list) and all(isinstance(s, str) for s in v))
            or (isinstance(v, dict) and all(isinstance(s, str) for s in v.values()))
        ),
        "definition_digest": lambda v: isinstance(v, str) and re.fullmatch(r"[0-9a-f]{64}", v) is not None,
        "generator_version": lambda v: _is_int(v) and v >= 0,
        "fingerprint": lambda v: isinstance(v, dict) and isinstance(v.get("splits"), dict),
    }
    expected = {
        "recipe": "a string (the recipe's TOML text)",
        "seed": "a non-negative integer",
        "family": "a non-empty string",
        "sensor": "a string, a dict or None (no lidar)",
        "grid": "a string or a dict",
        "points_per_voxel": "a positive integer",
        "bias_threshold_m": "a positive number of metres",
        "dropped": "a dict {reason: count}",
        "counts": "a dict {split: n_tasks}",
        "content_hash": "64 hex digits",
        "created": "a string",
        "voxbench_version": "a string",
        "class_names": "a list of names, a dict {id: name} or None",
        "definition_digest": "64 hex digits",
        "generator_version": "a non-negative integer",
        "fingerprint": "a dict with a 'splits' dict",
    }
    for key, ok in checks.items():
        if key in meta and not ok(meta[key]):
            raise ValueError(f"{where}: key {key!r} is {meta[key]!r}, expected {expected[key]}")
    return meta


def class_name_table(metadata: dict) -> dict[int, str] | None:
    """``{class_id: name}`` from the optional ``class_names`` key (list or dict), or None."""
    names = metadata.get("class_names")
    if names is None:
        return None
    if isinstance(names, list):
        return dict(enumerate(names))
    return {int(k): v for k, v in names.items()}
