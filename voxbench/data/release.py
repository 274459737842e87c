"""Canonical releases of a dataset's evaluation splits: :func:`publish` writes one, :func:`fetch` installs it.

Regenerating a dataset on another CPU may differ in the last bits, so the splits a leaderboard scores on are
distributed as files. A release folder holds, per dataset, ``<name>-v<N>.h5`` (a dataset file of the usual
format holding only the published splits; its metadata is the source's, ``counts`` naming the splits it holds
and ``release_of`` the source's content hash and counts) and one ``manifest.json``::

    {"format": "voxbench-release-v1", "voxbench_version": "...",
     "files": [{"name": "forest-mini-v2.h5", "size": 123456, "sha256": "<64 hex>",
                "dataset_id": "voxbench/forest-mini-v2", "content_hash": "<64 hex>",
                "definition_digest": "<hex>" | null, "splits": {"test": 10, "val": 5},
                "source_content_hash": "<64 hex>"}]}

:func:`fetch` downloads each file (http(s), resumed with a ``Range`` request, or copied from a local
folder) into ``<data dir>/releases/<name>-v<N>.h5.part``, checks its size, sha256, that it opens and its content
hash, renames it to ``<data dir>/releases/<name>-v<N>.h5`` (:func:`release_path`) and writes ``<that
file>.release.json`` (the manifest entry and where it came from), by which :func:`canonical_release` tells a
fetched canonical file from any other. Nothing appears under a final name unchecked or half written.

A release lives beside the dataset regenerated here, never in its place: ``voxbench generate`` and
``open_dataset("voxbench/<name>-v<N>")`` use ``<data dir>/voxbench/<name>-v<N>.h5`` (the full dataset, with the
``train`` split a release usually lacks), the release its own ``releases/`` folder, and neither writes the other's.

One concern: releases (publishing, fetching, telling a fetched file from a regenerated one).
"""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import re
import stat
import urllib.error
import urllib.parse
import urllib.request
from datetime import datetime, timezone
from pathlib import Path

import voxbench
from voxbench.data import hdf5
from voxbench.data.errors import DatasetError, ReleaseError
from voxbench.data.hashing import compute_file_hash
from voxbench.data.locks import folder_lock, hold_lock
from voxbench.data.metadata import DATASET_ID_RE, to_json
from voxbench.data.reader import open_dataset
from voxbench.data.registry import SUFFIX, dataset_dir
from voxbench.data.release_download import CHUNK_BYTES, _Interrupted, _download, _open_url, _regular_or_absent, _url
from voxbench.data.writer import stamp_created

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "voxbench-release-v1"
RECORD_FORMAT = "voxbench-release-record-v1"
SIDECAR_SUFFIX = ".release.json"
#: The folder of the data folder that fetched releases are installed in (beside ``voxbench/``, the generated datasets).
RELEASES_DIR = "releases"
PART_SUFFIX = ".part"
MAX_MANIFEST_BYTES = 4 << 20  # a manifest (or a sidecar) larger than this is refused unread
RETRIES = 3  # interrupted downloads resumed per file and call
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def release_file_name(dataset_id: str) -> str:
    """``voxbench/forest-mini-v2`` -> ``forest-mini-v2.h5``: the file's name in a release folder."""
    if not isinstance(dataset_id, str) or DATASET_ID_RE.match(dataset_id) is None:
        raise ReleaseError(f"invalid dataset id {dataset_id!r} in a release (expected voxbench/<name>-v<N>)")
    return dataset_id.split("/", 1)[1] + SUFFIX


def releases_dir(data_dir=None) -> Path:
    """``<data_dir>/releases`` (default data folder :func:`~voxbench.data.registry.dataset_dir`): where
    :func:`fetch` installs releases."""
    root = Path(data_dir).expanduser() if data_dir is not None else dataset_dir()
    return root / RELEASES_DIR


def release_path(dataset_id: str, data_dir=None) -> Path:
    """``voxbench/forest-v2`` -> ``<data_dir>/releases/forest-v2.h5``: where the fetched release of a dataset
    lies (it need not exist), beside the dataset generated here (``<data_dir>/voxbench/forest-v2.h5``)."""
    return releases_dir(data_dir) / release_file_name(dataset_id)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(CHUNK_BYTES), b""):
            h.update(block)
    return h.hexdigest()


def _write_json_atomically(path: Path, record: dict) -> None:
    """``path`` replaced by ``record`` as indented JSON, through ``<path>.tmp`` (never half written)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(record, f, indent=2, sort_keys=True)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    hdf5.fsync_path(path.parent)


def _read_regular(path: Path, limit: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes; ReleaseError naming it otherwise."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ReleaseError(f"{path}: no {what} there") from None
    if not stat.S_ISREG(st.st_mode):
        raise ReleaseError(f"{path}: the {what} is not a regular file")
    if st.st_size > limit:
        raise ReleaseError(f"{path}: the {what} is {st.st_size} bytes, more than the {limit} allowed")
    with open(path, "rb") as f:
        return f.read(limit + 1)[:limit]


# --------------------------------------------------------------------------------------
# the manifest
# --------------------------------------------------------------------------------------


def _is_count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def check_entry(entry, where: str) -> dict:
    """A manifest entry, checked: its keys' types, hex digests, and a ``name`` that is its dataset id's file name
    (so no entry can name a path outside the data folder). Returns a copy; ReleaseError naming the key."""
    if not isinstance(entry, dict):
        raise ReleaseError(f"{where}: expected a JSON object, got {type(entry).__name__}")
    checks = {
        "name": (lambda v: isinstance(v, str), "the file's name"),
        "size": (_is_count, "a non-negative integer (bytes)"),
        "sha256": (lambda v: isinstance(v, str) and _HEX64.match(v), "64 lowercase hex digits"),
        "dataset_id": (lambda v: isinstance(v, str) and DATASET_ID_RE.match(v), "a dataset id voxbench/<name>-v<N>"),
        "content_hash": (lambda v: isinstance(v, str) and _HEX64.match(v), "64 lowercase hex digits"),
        "definition_digest": (lambda v: v is None or (isinstance(v, str) and v != ""), "a hex string or null"),
        "splits": (
            lambda v: isinstance(v, dict) and v and all(isinstance(k, str) and _is_count(n) for k, n in v.items()),
            "an object {split: n_tasks}",
        ),
    }
    out = dict(entry)
    out.setdefault("definition_digest", None)
    for key, (ok, expected) in checks.items():
        if key not in out:
            raise ReleaseError(f"{where}: missing key {key!r}")
        if not ok(out[key]):
            raise ReleaseError(f"{where}: key {key!r} is {out[key]!r}, expected {expected}")
    if out["name"] != release_file_name(out["dataset_id"]):
        raise ReleaseError(
            f"{where}: name {out['name']!r} is not the file name of dataset {out['dataset_id']} "
            f"({release_file_name(out['dataset_id'])!r})"
        )
    return out


def parse_manifest(data: bytes, where: str) -> dict:
    """A manifest's bytes, checked (format, a non-empty ``files`` list of :func:`check_entry` entries, no name
    twice); ``where`` (its path or URL) names it in every error."""
    try:
        manifest = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ReleaseError(f"{where}: not a JSON manifest ({err})") from None
    if not isinstance(manifest, dict):
        raise ReleaseError(f"{where}: the manifest is not a JSON object")
    if manifest.get("format") != MANIFEST_FORMAT:
        raise ReleaseError(f"{where}: format is {manifest.get('format')!r}, this voxbench reads {MANIFEST_FORMAT!r}")
    files = manifest.get("files")
    if not isinstance(files, list) or not files:
        raise ReleaseError(f"{where}: 'files' must be a non-empty list of entries")
    entries = [check_entry(e, f"{where}: files[{i}]") for i, e in enumerate(files)]
    names = [e["name"] for e in entries]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ReleaseError(f"{where}: files {twice} are listed more than once")
    return {**manifest, "files": entries}


# --------------------------------------------------------------------------------------
# publish
# --------------------------------------------------------------------------------------


def publish(dataset, out_dir, splits=("test", "val")) -> dict:
    """Write the release of ``dataset`` (a .h5 or a dataset id) into the folder ``out_dir``: its ``splits`` as
    ``<name>-v<N>.h5`` and its entry in ``manifest.json`` (added, or replacing the entry of the same file).

    The source is verified first (its content hash recomputed). The new file holds the splits' groups as
    they are (same arrays, chunks and filters) and the source's metadata with ``counts`` of those splits,
    ``release_of`` {content_hash, counts} of the source, its own ``content_hash`` (and a per-split
    ``fingerprint`` cut to those splits); it is written as
    ``<name>.publishing`` and renamed only once it opens and its hash checks out. Returns the manifest entry.
    """
    splits = [splits] if isinstance(splits, str) else list(splits)
    if not splits or not all(isinstance(s, str) for s in splits) or len(set(splits)) != len(splits):
        raise ReleaseError(f"publish: splits must be distinct split names, got {splits!r}")
    out_dir = Path(out_dir).expanduser()
    # beside the folder, not in it: the release folder holds only what its manifest lists
    with hold_lock(out_dir.with_name(out_dir.name + ".lock"), f"the release folder {out_dir}"):
        return _publish(dataset, out_dir, splits)


def _publish(dataset, out_dir: Path, splits: list) -> dict:
    """:func:`publish`, holding the release folder's lock."""
    manifest_path = out_dir / MANIFEST_NAME
    entries = {}
    if manifest_path.exists():  # an earlier publish into this folder: its other entries stay
        old = parse_manifest(_read_regular(manifest_path, MAX_MANIFEST_BYTES, "manifest"), str(manifest_path))
        entries = {e["name"]: e for e in old["files"]}
    with open_dataset(dataset, verify=True) as src:
        missing = [s for s in splits if s not in src.splits]
        if missing:
            raise ReleaseError(f"{src.path}: no split {missing[0]!r} to publish; its splits are {list(src.splits)}")
        meta = dict(src.metadata)
        meta["counts"] = {s: src.metadata["counts"][s] for s in sorted(splits)}
        meta.setdefault("release_of", {"content_hash": src.content_hash, "counts": src.metadata["counts"]})
        fingerprint = meta.get("fingerprint")
        if isinstance(fingerprint, dict) and isinstance(fingerprint.get("splits"), dict):  # per split, not hashed
            meta["fingerprint"] = {
                **fingerprint,
                "splits": {s: v for s, v in fingerprint["splits"].items() if s in splits},
            }
        name = release_file_name(src.dataset_id)
        out_dir.mkdir(parents=True, exist_ok=True)
        final, tmp = out_dir / name, out_dir / (name + ".publishing")
        if final.resolve() == src.path.resolve():
            raise ReleaseError(f"{src.path}: publishing into its own folder would replace it; choose another --out")
        tmp.unlink(missing_ok=True)
        try:
            with hdf5.open_h5(tmp, "w") as out:
                for s in sorted(splits):
                    src.h5.copy(src.h5[s], out, name=s)
                meta["content_hash"] = compute_file_hash(out, meta, splits, tmp)
                stamp_created(meta)
                out.attrs[hdf5.METADATA_ATTR] = to_json(meta)
                hdf5.fsync_file(out)
            with open_dataset(tmp) as written:
                content_hash = written.verify()
                definition_digest = written.metadata.get("definition_digest")
            entry = {
                "name": name,
                "size": tmp.stat().st_size,
                "sha256": _sha256(tmp),
                "dataset_id": meta["dataset_id"],
                "content_hash": content_hash,
                "definition_digest": definition_digest,
                "splits": meta["counts"],
                "source_content_hash": meta["release_of"]["content_hash"],
            }
            os.replace(tmp, final)
            hdf5.fsync_path(out_dir)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    entries[name] = entry
    manifest = {
        "format": MANIFEST_FORMAT,
        "voxbench_version": voxbench.__version__,
        "files": [entries[n] for n in sorted(entries)],
    }
    _write_json_atomically(manifest_path, manifest)
    return entry


# --------------------------------------------------------------------------------------
# fetch
# --------------------------------------------------------------------------------------


def _source(source) -> tuple[str | Path, bool]:
    """(the release folder's URL without a trailing slash, or its local path; whether it is a URL)."""
    text = str(source)
    scheme = urllib.parse.urlsplit(text).scheme.lower()
    if scheme in ("http", "https"):
        if not urllib.parse.urlsplit(text).netloc:
            raise ReleaseError(f"{text}: not a URL of a release folder (no host)")
        return text.rstrip("/"), True
    if "://" in text:
        raise ReleaseError(f"{text}: unsupported URL scheme {scheme!r}: give an http(s) URL or a local release folder")
    path = Path(text).expanduser()
    if path.name == MANIFEST_NAME and path.is_file():
        path = path.parent
    if not path.is_dir():
        raise ReleaseError(f"{text}: no release folder there (neither a folder nor an http(s) URL)")
    return path, False


def read_manifest(source) -> tuple[dict, str | Path, bool]:
    """The checked manifest of a release (a URL or a local folder) and where its files are: (manifest, base, is_url)."""
    base, is_url = _source(source)
    if not is_url:
        path = Path(base) / MANIFEST_NAME
        return parse_manifest(_read_regular(path, MAX_MANIFEST_BYTES, "release manifest"), str(path)), base, False
    url = _url(base, MANIFEST_NAME)
    try:
        with _open_url(url) as resp:
            data = resp.read(MAX_MANIFEST_BYTES + 1)
    except _Interrupted as exc:
        raise ReleaseError(str(exc)) from None
    except (http.client.HTTPException, OSError) as err:
        raise ReleaseError(f"{url}: reading the manifest failed ({err})") from None
    if len(data) > MAX_MANIFEST_BYTES:
        raise ReleaseError(f"{url}: the manifest is larger than the {MAX_MANIFEST_BYTES} bytes allowed")
    return parse_manifest(data, url), base, True


def _differs(final: Path, entry: dict) -> str | None:
    """None when ``final`` holds exactly the release's bytes, else how it differs (one phrase)."""
    size = final.stat().st_size
    if size != entry["size"]:
        return f"{size} bytes, the release's {entry['name']} {entry['size']}"
    have = _sha256(final)
    if have != entry["sha256"]:
        return f"sha256 {have}, the release's {entry['name']} {entry['sha256']}"
    return None


def _check_fetched(path: Path, entry: dict, *, downloaded: bool = True) -> None:
    """Size, sha256, that the file opens as the entry's dataset, and its content hash; ReleaseError naming the
    file and both values at the first difference, the file deleted first when it is a download."""

    def refuse(why: str):
        if downloaded:
            path.unlink(missing_ok=True)
        fate = f"the download {path} was deleted" if downloaded else f"{path} is left as it is"
        raise ReleaseError(f"{entry['name']}: {why}; {fate}")

    size = path.stat().st_size
    if size != entry["size"]:
        refuse(f"{size} bytes arrived, the manifest says {entry['size']}")
    got = _sha256(path)
    if got != entry["sha256"]:
        refuse(
            f"sha256 of the download is {got}, the manifest says {entry['sha256']}: corrupted in transit or at the source"
        )
    try:
        with open_dataset(path) as ds:
            if ds.dataset_id != entry["dataset_id"]:
                refuse(f"it holds dataset {ds.dataset_id}, the manifest says {entry['dataset_id']}")
            computed = ds.compute_hash()
            if ds.metadata["counts"] != entry["splits"]:
                refuse(f"its splits are {ds.metadata['counts']}, the manifest says {entry['splits']}")
    except DatasetError as err:
        if isinstance(err, ReleaseError):
            raise
        refuse(f"it does not open as a dataset ({err})")
    if computed != entry["content_hash"] or computed != ds.content_hash:
        refuse(
            f"content hash of the arrays is {computed}, the manifest says {entry['content_hash']} "
            f"and the file's metadata {ds.content_hash}"
        )


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + SIDECAR_SUFFIX)


def _record(final: Path, entry: dict, base, is_url: bool) -> dict:
    """Write ``<final>.release.json``: the manifest entry, the release it came from, when; returns the record."""
    record = {
        "format": RECORD_FORMAT,
        "source": str(base),
        "file": _url(base, entry["name"]) if is_url else str(Path(base) / entry["name"]),
        "fetched": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "entry": entry,
    }
    _write_json_atomically(_sidecar(final), record)
    return record


def fetch(source, data_dir=None, *, progress: bool = True, retries: int = RETRIES) -> list[dict]:
    """Install the files of a release (``source``: an http(s) URL of a release folder, whose manifest is at
    ``<url>/manifest.json``, or a local release folder) into ``<data_dir>/releases/`` (``data_dir`` default
    :func:`~voxbench.data.registry.dataset_dir`) as ``<name>-v<N>.h5`` (:func:`release_path`) with their
    ``.release.json`` records. The datasets generated here (``<data_dir>/voxbench/<name>-v<N>.h5``) are not
    touched: a release of only the evaluation splits lies beside the full dataset, whose ``train`` split it lacks.

    Before anything is downloaded, every file already under a final name is compared: identical to the
    release's, it is kept (and recorded); different, the fetch is refused naming both. Each file is
    downloaded into ``<final>.part`` in chunks (resumed with an HTTP ``Range`` request, here up to
    ``retries`` times and by the next call; restarted when a server ignores Range), never past the
    manifest's size, then checked (size, sha256, it opens, its content hash) and renamed; a file that fails
    is deleted and refused with both hashes. Returns per file ``{"dataset_id", "path", "action"}`` (``"fetched"``
    or ``"present"``). Errors are :class:`ReleaseError` naming the file or URL.
    """
    manifest, base, is_url = read_manifest(source)
    # one fetch at a time into a data folder: a second stops at once, before comparing or downloading anything
    with folder_lock(releases_dir(data_dir), "the releases folder"):
        return _fetch(manifest, base, is_url, data_dir, progress, retries)


def _fetch(manifest: dict, base, is_url: bool, data_dir, progress: bool, retries: int) -> list[dict]:
    """:func:`fetch` of a read manifest, holding the releases folder's lock."""
    plan = []
    for entry in manifest["files"]:
        final = release_path(entry["dataset_id"], data_dir)
        part = final.with_name(final.name + PART_SUFFIX)
        _regular_or_absent(part)
        present = _regular_or_absent(final)
        if present:
            why = _differs(final, entry)
            if why is not None:
                raise ReleaseError(
                    f"{final} exists and differs from the release ({why}): another release of {entry['dataset_id']} "
                    "was fetched there before; move it away or fetch into another --data-dir"
                )
        plan.append((entry, final, part, present))
    done = []
    for entry, final, part, present in plan:
        if not present:
            final.parent.mkdir(parents=True, exist_ok=True)
            _download(base, is_url, entry, part, progress=progress, retries=retries)
        _check_fetched(final if present else part, entry, downloaded=not present)
        if not present:
            if os.path.lexists(final):  # appeared while downloading
                raise ReleaseError(f"{final} appeared during the download; the checked file is kept as {part}")
            os.replace(part, final)
            hdf5.fsync_path(final.parent)
        _record(final, entry, base, is_url)
        done.append(
            {"dataset_id": entry["dataset_id"], "path": str(final), "action": "present" if present else "fetched"}
        )
    return done


# --------------------------------------------------------------------------------------
# which files are canonical
# --------------------------------------------------------------------------------------


def canonical_release_file(path, *, verify: bool = False) -> dict | None:
    """The release record of the dataset file ``path`` when it is a fetched canonical release, else None.

    It is one when ``<path>.release.json`` (written by :func:`fetch`) exists and the file is still the one
    fetched: a regular file of the recorded size whose metadata's content hash is the recorded one (a file
    written over it since is not); ``verify`` also compares its sha256. The record: ``source``, ``file``,
    ``fetched``, ``entry`` (the manifest entry), ``path``.
    """
    path = Path(path)
    try:
        record = json.loads(_read_regular(_sidecar(path), MAX_MANIFEST_BYTES, "release record"))
        entry = check_entry(record["entry"], str(_sidecar(path)))
        if not _regular_or_absent(path) or path.stat().st_size != entry["size"]:
            return None
        with open_dataset(path) as ds:
            if ds.content_hash != entry["content_hash"] or ds.dataset_id != entry["dataset_id"]:
                return None
        if verify and _sha256(path) != entry["sha256"]:
            return None
    except (DatasetError, OSError, ValueError, KeyError, TypeError):
        return None
    return {**record, "entry": entry, "path": str(path)}


def canonical_release(dataset_id: str, data_dir=None, *, verify: bool = False) -> dict | None:
    """:func:`canonical_release_file` of the dataset's fetched release, :func:`release_path` (``<data_dir>/releases/
    <name>-v<N>.h5``, ``data_dir`` default the data folder); None when none was fetched there. The dataset generated
    here (``<data_dir>/voxbench/<name>-v<N>.h5``, what ``open_dataset(dataset_id)`` opens) is never a release."""
    return canonical_release_file(release_path(dataset_id, data_dir), verify=verify)
