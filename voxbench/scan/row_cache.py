"""Table II's rows, computed once and kept between runs, as Table I's predictions are.

Each row of a scan pair (the floor, a D2D row, a peer on the pair), each odometry run over a sequence and each run of
KISS-ICP's pipeline is stored under ``$VOXBENCH_CACHE_DIR/scan_rows`` (default ``~/.voxbench/cache/scan_rows``; an
empty variable turns every cache off) as a small JSON file, keyed by everything it depends on (:func:`entry_key`):

- the code it runs: the source of every voxbench module but the leaderboard's, the plots', the command line's, the
  environments', generation's and the worker pools' (:data:`_NOT_ROW_CODE`), and the versions of numpy, scipy, numba, embreex, trimesh, torch, small_gicp and kiss-icp
  (:func:`code_digest`);
- the table: the recipe's text (the dataset's definition), the split, the content hash of the stored dataset the
  pair is checked against, the filters' sampling seed, the solver options and the peers' settings;
- the row: its name, and its method and settings (:func:`token`): the filter or peer, its options, and for a filter
  around an estimator the estimator's weights, source and settings (:func:`estimator_digest`).

An unchanged row is read back as it was computed (its time too: the time it took when it ran). An entry that cannot
be read, or is not what this version writes, is computed again; one that cannot be written is skipped with a warning.
"""

from __future__ import annotations

import functools
import hashlib
import json
import pickle
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

_FORMAT = "voxbench scan rows 1"
#: The packages whose versions key every entry (those the rows' numbers come from).
_PACKAGES = ("numpy", "scipy", "numba", "embreex", "trimesh", "torch", "small_gicp", "kiss-icp")
#: Parts of voxbench whose source does not change a row: reporting, the command line, the environments, dataset
#: generation (a row is keyed by the stored dataset's content hash instead), where the calls run, the checkout.
_NOT_ROW_CODE = ("leaderboard", "plots", "cli", "envs", "generate", "pool.py", "dask_calls.py", "checkout.py")


def rows_dir() -> Path | None:
    """The rows cache folder, or None when ``$VOXBENCH_CACHE_DIR`` is set to an empty string."""
    from voxbench.scenes.mesh_cache import cache_root

    root = cache_root()
    return None if root is None else root / "scan_rows"


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """The digest of the code a row depends on: voxbench's modules (but :data:`_NOT_ROW_CODE`) and the versions of
    :data:`_PACKAGES`."""
    import voxbench

    root = Path(voxbench.__file__).resolve().parent
    h = hashlib.sha256(f"{_FORMAT}\0python {sys.version_info[:2]}".encode())
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if path.suffix not in (".py", ".toml") or rel.parts[0] in _NOT_ROW_CODE or "__pycache__" in rel.parts:
            continue
        h.update(f"\0{rel.as_posix()}\0".encode() + path.read_bytes())
    for package in _PACKAGES:
        try:
            version = metadata.version(package)
        except metadata.PackageNotFoundError:
            version = ""
        h.update(f"\0{package}={version}".encode())
    return h.hexdigest()


def _plain(value) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def estimator_digest(est) -> str:
    """What an estimator's predictions depend on besides its input: the weights file of it (or of the network it
    wraps), the source of its folder and of the voxbench modules it uses, and its plain settings (numbers, strings)."""
    from voxbench.estimators.sources import estimator_source_files as _source_files

    h = hashlib.sha256(type(est).__qualname__.encode())
    for obj in (est, getattr(est, "pointnet", None)):
        if obj is None:
            continue
        weights = getattr(obj, "weights_path", None)
        if weights is not None and Path(weights).is_file():
            h.update(b"\0weights\0" + Path(weights).read_bytes())
        try:
            files = _source_files(obj)
        except (TypeError, OSError):  # a class defined in no file (an interactive session)
            files = []
        for path in files:
            h.update(f"\0{path.name}\0".encode() + path.read_bytes())
        settings = {k: v for k, v in sorted(vars(obj).items()) if _plain(v)} if hasattr(obj, "__dict__") else {}
        h.update(json.dumps(settings, sort_keys=True, default=repr).encode())
    return h.hexdigest()


def token(obj) -> str:
    """A stable text of what a filter factory, a peer row or a setting does (the same object, the same text, in any
    process); ``obj.cache_token()`` when it has one, a function's qualified name, a ``functools.partial``'s parts,
    else the digest of its pickle (an object that does not pickle raises ``TypeError``: its rows are not cached)."""
    if obj is None or _plain(obj):
        return json.dumps(obj)
    if hasattr(obj, "cache_token"):
        return f"{type(obj).__qualname__}:{obj.cache_token()}"
    if isinstance(obj, functools.partial):
        kwargs = {k: token(v) for k, v in sorted(obj.keywords.items())}
        return f"partial({token(obj.func)}, {[token(a) for a in obj.args]}, {kwargs})"
    if callable(obj) and hasattr(obj, "__qualname__") and hasattr(obj, "__module__") and "<" not in obj.__qualname__:
        return f"{obj.__module__}.{obj.__qualname__}"
    if isinstance(obj, (tuple, list)):
        return f"[{', '.join(token(o) for o in obj)}]"
    if isinstance(obj, dict):
        return (
            "{" + ", ".join(f"{token(k)}: {token(v)}" for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))) + "}"
        )
    try:
        data = pickle.dumps(obj, protocol=4)
    except Exception as exc:
        raise TypeError(f"{obj!r:.80} cannot be keyed: {exc}") from None
    return f"{type(obj).__qualname__}:{hashlib.sha256(data).hexdigest()}"


def safe_token(obj) -> str | None:
    """:func:`token`, or None when ``obj`` cannot be keyed."""
    try:
        return token(obj)
    except TypeError:
        return None


def entry_key(*parts) -> str | None:
    """The key of one entry: the code digest and ``parts`` (each made a :func:`token`); None when a part cannot be
    keyed (the entry is then computed and not stored)."""
    try:
        text = "\0".join([code_digest(), *(token(p) for p in parts)])
    except TypeError:
        return None
    return hashlib.sha256(text.encode()).hexdigest()[:40]


def _encode(value):
    if isinstance(value, np.ndarray):
        return {"__array__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot store {type(value).__name__}")


def _decode(obj):
    if isinstance(obj, dict) and "__array__" in obj:
        return np.asarray(obj["__array__"], dtype=obj["dtype"])
    return obj


def load(key: str | None):
    """The value stored under ``key``, or None (no cache, no such entry, or one that does not read back whole)."""
    folder = rows_dir()
    if key is None or folder is None:
        return None
    try:
        doc = json.loads((folder / f"{key}.json").read_text(), object_hook=_decode)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT or "value" not in doc:
        return None
    return doc["value"]


def store(key: str | None, value) -> None:
    """Store ``value`` (rows: dicts of numbers, strings, arrays) under ``key``, atomically; skipped without a cache."""
    from voxbench.scenes.mesh_cache import store_atomically

    folder = rows_dir()
    if key is None or folder is None:
        return
    text = json.dumps({"format": _FORMAT, "value": value}, default=_encode, allow_nan=True)
    store_atomically(folder / f"{key}.json", lambda tmp: Path(tmp).write_text(text), what="Table II rows cache")
