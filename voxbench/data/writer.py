"""Writing a voxbench dataset shard by shard, resumably, into one HDF5 file renamed into place at the end.

The generator calls :meth:`DatasetWriter.write_shard` once per unit of work (e.g. one scan
pair or a block of objects), in any order; each shard is staged in ``<path>.tmp`` in its own
group and marked done only after its data is flushed to disk. An interrupted run reopens the
staging file and asks :meth:`DatasetWriter.done_shards` what to skip. :meth:`finalize`
consolidates the shards in shard order into ``<path>.finalizing``, computes the content hash,
writes the metadata and renames the file to ``<path>`` atomically.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import warnings
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

import voxbench
from voxbench.data import hdf5
from voxbench.data.consolidate import consolidate_shards, shard_layout
from voxbench.data.disk_space import SPACE_MARGIN_BYTES, free_space_text, is_disk_full, room_bytes
from voxbench.data.errors import DatasetCorruptError, DiskFullError
from voxbench.data.fingerprint import FingerprintAccumulator
from voxbench.data.hashing import ContentHasher, shard_digest
from voxbench.data.metadata import (
    content_metadata,
    to_json,
    validate_dataset_id,
    validate_metadata,
)
from voxbench.data.registry import is_dataset_id, resolve
from voxbench.data.schema import FORMAT_VERSION, FRAME_FIELDS, FRAMELESS_FORMAT_VERSION, TASK_FIELDS, validate_arrays
from voxbench.data.shard_checks import (
    check_compression,
    check_frame_index,
    checked_dropped,
    checked_units,
    prevalidate,
)

log = logging.getLogger(__name__)

# Shards are staged unfiltered: lzf saved about 9% on these float32 arrays, and its CPU in this process
# competed with the workers (forest, 2 workers: 10.2 -> 11.9 pairs/s with the final file unfiltered too).
# The final file is compressed as asked; a staging file of an older run (lzf) is read back all the same.
_STAGING_COMPRESSION = (None, None)


@dataclass(frozen=True)
class _Shard:
    """A finished shard as recorded in the staging file."""

    n_tasks: int
    n_frames: int  # -1: the shard has no frames table
    digest: str
    dropped: dict
    units: tuple[int, int] | None = None  # the generator's unit range [start, stop), if it gave one


def stamp_created(meta: dict) -> None:
    """Set ``meta["created"]`` to now (UTC, seconds): the moment a dataset file is finalised. The writers of dataset
    files (:class:`DatasetWriter`, :func:`voxbench.data.release.publish`) call it; nothing else sets the key."""
    meta["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")


def stamp_cpu(meta: dict) -> None:
    """Record in ``meta["provenance"]["cpu"]`` the kind of CPU the arrays were made on
    (:func:`voxbench.data.task_digests.cpu_kind`; provenance is not part of the content hash)."""
    from voxbench.data.task_digests import cpu_kind

    provenance = meta.get("provenance")
    if provenance is None or isinstance(provenance, dict):
        meta["provenance"] = {**(provenance or {}), "cpu": cpu_kind()}


class DatasetWriter:
    """Writes one dataset file from shards that may arrive in any order, resuming after a crash.

    path: the final file (``.h5``) or a dataset id ``voxbench/<name>-v<N>`` (placed by
        :func:`voxbench.data.registry.dataset_path`; must equal ``metadata["dataset_id"]``).
    metadata: the generator's record (see :mod:`voxbench.data.metadata`; ``dataset_id``, ``recipe``,
        ``seed``, ``family``, ``sensor``, ``grid``, ``points_per_voxel``, ``bias_threshold_m``, ...).
    resume: reopen ``<path>.tmp`` left by an interrupted run and keep its finished shards
        (its content metadata must equal ``metadata``); False discards it.
    overwrite: allow :meth:`finalize` to replace an existing ``<path>``; without it an existing
        final file raises ``FileExistsError`` here, before any work is done.
    compression: ``"gzip"`` (``compression_opts`` = level, default 4), ``"lzf"`` or None, for the final file.
    chunk_tasks: rows per chunk along the task axis in the final file.
    """

    def __init__(
        self,
        path,
        metadata: dict,
        *,
        resume: bool = True,
        overwrite: bool = False,
        compression="gzip",
        compression_opts=None,
        chunk_tasks: int = hdf5.CHUNK_TASKS,
    ):
        meta = validate_metadata(metadata, where="DatasetWriter metadata")
        if is_dataset_id(str(path)) and not Path(path).is_file():
            if str(path) != meta["dataset_id"]:
                raise ValueError(
                    f"DatasetWriter: path {path!r} is a dataset id other than metadata dataset_id "
                    f"{meta['dataset_id']!r}"
                )
            path = resolve(path, must_exist=False)
        validate_dataset_id(meta["dataset_id"])
        self.path = Path(path)
        self.tmp_path = self.path.with_name(self.path.name + ".tmp")
        self._final_tmp = self.path.with_name(self.path.name + ".finalizing")
        self.overwrite = bool(overwrite)
        self.compression, self.compression_opts = check_compression(compression, compression_opts)
        if not isinstance(chunk_tasks, int) or chunk_tasks < 1:
            raise ValueError(f"chunk_tasks must be a positive int, got {chunk_tasks!r}")
        self.chunk_tasks = chunk_tasks
        if self.path.exists() and not self.overwrite:
            raise FileExistsError(f"dataset file {self.path} exists; pass overwrite=True to replace it")
        meta.setdefault("dropped", {})
        for key in ("counts", "content_hash", "created", "fingerprint"):
            meta.pop(key, None)
        meta["format_version"] = FORMAT_VERSION
        meta["voxbench_version"] = voxbench.__version__  # the version that wrote the file: only a writer sets it
        self.metadata = meta
        self._done: dict[str, dict[int, _Shard]] = {}
        self._file: h5py.File | None = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.tmp_path.exists() and resume:
            self._resume()
        else:
            if self.tmp_path.exists():
                log.info("%s: discarding the staging file of an earlier run (resume=False)", self.tmp_path)
            self._start_afresh()

    # --- staging file ------------------------------------------------------------------------
    def _start_afresh(self) -> None:
        self.tmp_path.unlink(missing_ok=True)
        self._file = hdf5.open_h5(self.tmp_path, "w")
        self._file.attrs[hdf5.STAGING_ATTR] = hdf5.STAGING_VERSION
        self._file.attrs[hdf5.METADATA_ATTR] = to_json(self.metadata)
        self._file.create_group(hdf5.SHARDS_GROUP)
        hdf5.fsync_file(self._file)
        self._done = {}

    def _resume(self) -> None:
        """Reopen the staging file; keep the shards whose data checks out, salvage or restart otherwise."""
        try:
            f = hdf5.open_h5(self.tmp_path, "r+")
        except BlockingIOError as err:  # HDF5's file lock: a live writer, not a damaged file
            raise BlockingIOError(
                err.errno,
                f"{self.tmp_path} is open in another process (another writer "
                f"of this dataset still running?): {err.strerror}",
            ) from None
        except Exception as err:  # noqa: BLE001 - an unreadable file from a killed run
            warnings.warn(
                f"{self.tmp_path}: staging file from an interrupted run is unreadable ({err}); "
                "starting afresh: every shard will be written again",
                RuntimeWarning,
                stacklevel=3,
            )
            self._start_afresh()
            return
        try:
            if f.attrs.get(hdf5.STAGING_ATTR) != hdf5.STAGING_VERSION:
                raise ValueError("not a voxbench staging file of this version")
            old_meta = json.loads(f.attrs[hdf5.METADATA_ATTR])
            names = [(split, name) for split in f[hdf5.SHARDS_GROUP] for name in f[hdf5.SHARDS_GROUP][split]]
        except Exception as err:  # noqa: BLE001
            f.close()
            warnings.warn(
                f"{self.tmp_path}: staging file from an interrupted run is damaged ({err}); "
                "starting afresh: every shard will be written again",
                RuntimeWarning,
                stacklevel=3,
            )
            self._start_afresh()
            return
        old, new = content_metadata(old_meta), content_metadata(self.metadata)
        if old != new:
            f.close()
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise ValueError(
                f"{self.tmp_path}: staging file was written with other metadata (keys {diff} differ); "
                "pass resume=False to discard it"
            )
        good: dict[str, dict[int, _Shard]] = {}
        partial, corrupt = [], []
        for split, name in names:
            try:
                rec = self._check_staged(f[hdf5.SHARDS_GROUP][split][name])
            except Exception as err:  # noqa: BLE001
                corrupt.append(f"{split}/{name} ({err})")
                continue
            if rec is None:
                partial.append(f"{split}/{name}")
            else:
                good.setdefault(split, {})[int(name)] = rec
        self._file = f
        self._done = good
        if partial or corrupt:
            if corrupt:
                warnings.warn(
                    f"{self.tmp_path}: dropping staged shards that fail their checks: {', '.join(corrupt)}; "
                    "they will be written again",
                    RuntimeWarning,
                    stacklevel=3,
                )
            if partial:
                log.info("%s: dropping unfinished shards of an interrupted run: %s", self.tmp_path, ", ".join(partial))
            self._salvage()
        n = sum(len(v) for v in self._done.values())
        log.info("%s: resuming with %d finished shards", self.tmp_path, n)

    def _check_staged(self, g: h5py.Group) -> _Shard | None:
        """The record of a staged shard group; None if unfinished; raises if marked done but wrong."""
        if not bool(g.attrs.get("done", False)):
            return None
        int(g.name.rsplit("/", 1)[-1])
        n_tasks, n_frames = int(g.attrs["n_tasks"]), int(g.attrs["n_frames"])
        tasks = {f.name: g["tasks"][f.name][()] for f in TASK_FIELDS}
        frames = {f.name: g["frames"][f.name][()] for f in FRAME_FIELDS} if n_frames >= 0 else None
        if validate_arrays(tasks, TASK_FIELDS) != n_tasks:
            raise ValueError("task count differs from its record")
        if frames is not None and validate_arrays(frames, FRAME_FIELDS, where="frames") != n_frames:
            raise ValueError("frame count differs from its record")
        if tasks["points_ref"].shape[1] != self.metadata["points_per_voxel"]:
            raise ValueError("points per voxel differ from the metadata")
        digest = str(g.attrs["digest"])
        if shard_digest(tasks, frames) != digest:
            raise ValueError("data differ from the digest recorded when the shard was written")
        units = tuple(int(u) for u in g.attrs["units"]) if "units" in g.attrs else None
        return _Shard(n_tasks, n_frames, digest, json.loads(g.attrs["dropped"]), units)

    def _salvage(self) -> None:
        """Copy the checked shards into a fresh staging file (a killed run may leave a file unsafe to extend)."""
        old = self._file
        fresh = self.tmp_path.with_name(self.tmp_path.name + ".salvage")
        fresh.unlink(missing_ok=True)
        with hdf5.open_h5(fresh, "w") as out:
            out.attrs[hdf5.STAGING_ATTR] = hdf5.STAGING_VERSION
            out.attrs[hdf5.METADATA_ATTR] = to_json(self.metadata)
            root = out.create_group(hdf5.SHARDS_GROUP)
            for split, shards in self._done.items():
                dst = root.create_group(split)
                for idx in shards:
                    name = f"{idx:08d}"
                    old.copy(old[hdf5.SHARDS_GROUP][split][name], dst, name=name)
            hdf5.fsync_file(out)
        old.close()
        os.replace(fresh, self.tmp_path)
        self._file = hdf5.open_h5(self.tmp_path, "r+")

    # --- writing -----------------------------------------------------------------------------
    def done_shards(self, split: str) -> set[int]:
        """Indices of the shards of ``split`` already written (and checked): the ones to skip."""
        return set(self._done.get(split, {}))

    def shard_units(self, split: str) -> dict[int, tuple[int, int] | None]:
        """{shard index: the ``units`` range it was written with (None if none was given)} of ``split``'s finished shards."""
        return {i: rec.units for i, rec in self._done.get(split, {}).items()}

    def discard_shards(self, split: str, indices) -> None:
        """Forget finished shards of ``split`` (a generator whose shard plan changed writes them again)."""
        self._require_open()
        missing = [i for i in indices if i not in self._done.get(split, {})]
        if missing:
            raise ValueError(f"{self.tmp_path}: {split} shards {missing} are not written")
        if indices:
            self._drop_shards([f"{split}/{i}" for i in indices])

    @property
    def splits(self) -> tuple[str, ...]:
        """Splits with at least one finished shard, sorted."""
        return tuple(sorted(self._done))

    def _require_open(self) -> h5py.File:
        if self._file is None:
            raise RuntimeError(f"DatasetWriter for {self.path} is closed")
        return self._file

    def write_shard(
        self,
        split: str,
        shard_index: int,
        tasks: dict,
        frames: dict | None = None,
        *,
        dropped: dict | None = None,
        units: tuple[int, int] | None = None,
    ) -> None:
        """Stage one shard: ``tasks`` per TASK_FIELDS, ``frames`` per FRAME_FIELDS (or None for object families).

        tasks: {field: (n, *shape) array of the schema dtype}; ``frame`` is shard-local: an index
            into this shard's ``frames`` rows (or, without frames, the task's own index in the shard).
            :meth:`finalize` offsets it so that it indexes the split's frames table (or tasks).
        frames: {field: (m, *shape) array} or None; every shard of a split has frames or none has.
        dropped: {reason: count} of candidates this shard dropped; summed into metadata ``dropped``.
        units: the generator's ``[start, stop)`` of the units in this shard, recorded so that a resumed
            run can tell whether the shard was cut as its own plan cuts it (:meth:`shard_units`).
        Everything is checked before anything is written: a bad field raises ``ValueError`` naming it
        and leaves the shards already written intact. Rewriting a finished shard raises.
        """
        f = self._require_open()
        split = hdf5.validate_split_name(split)
        if isinstance(shard_index, bool) or not isinstance(shard_index, (int, np.integer)) or shard_index < 0:
            raise ValueError(f"shard_index must be a non-negative int, got {shard_index!r}")
        shard_index = int(shard_index)
        where = f"{split} shard {shard_index}"
        if shard_index in self._done.get(split, {}):
            raise ValueError(f"{where} is already written in {self.tmp_path}; skip the indices in done_shards()")
        tasks = prevalidate(tasks, TASK_FIELDS, f"{where} tasks")
        n_tasks = len(tasks["points_ref"])
        n_points = tasks["points_ref"].shape[1]
        if n_points != self.metadata["points_per_voxel"]:
            raise ValueError(
                f"{where} tasks: field 'points_ref' has {n_points} points per voxel, "
                f"metadata points_per_voxel is {self.metadata['points_per_voxel']}"
            )
        n_frames = -1
        if frames is not None:
            frames = prevalidate(frames, FRAME_FIELDS, f"{where} frames")
            n_frames = len(frames["T_correction"])
        others = self._done.get(split, {})
        if others:
            had_frames = next(iter(others.values())).n_frames >= 0
            if had_frames != (frames is not None):
                raise ValueError(
                    f"{where}: frames is {'None' if frames is None else 'given'} but the split's other "
                    f"shards {'have' if had_frames else 'have no'} frames"
                )
        check_frame_index(tasks, frames, n_tasks, n_frames, where)
        dropped = checked_dropped(dropped, where)
        units = checked_units(units, where)
        digest = shard_digest(tasks, frames)

        # HDF5 fails badly when a write hits a full disk (the data sit in its chunk cache and fail when flushed,
        # as objects are freed): refuse a shard that cannot fit before writing any of it
        need = sum(a.nbytes for a in tasks.values()) + sum(a.nbytes for a in (frames or {}).values())
        self._check_room(self.tmp_path, int(need * 1.05) + SPACE_MARGIN_BYTES, f"staging {where}")
        record = _Shard(n_tasks, n_frames, digest, dropped, units)
        self._stage(f, split, shard_index, where, tasks, frames, record)
        self._done.setdefault(split, {})[shard_index] = record

    def _stage(
        self, f: h5py.File, split: str, shard_index: int, where: str, tasks: dict, frames, record: _Shard
    ) -> None:
        """Write one checked shard into its group of the staging file, fsynced, then mark it done (a failed write
        removes the group; a full disk leaves the file for a resume and raises DiskFullError)."""
        root = f[hdf5.SHARDS_GROUP].require_group(split)
        name = f"{shard_index:08d}"
        if name in root:  # an unfinished leftover of a failed write in this session
            del root[name]
        g = root.create_group(name)
        try:
            for group, fields, arrays in (("tasks", TASK_FIELDS, tasks), ("frames", FRAME_FIELDS, frames)):
                if arrays is None:
                    continue
                sub = g.create_group(group)
                for fld in fields:
                    a = arrays[fld.name]
                    hdf5.create_array(
                        sub,
                        fld.name,
                        a.shape,
                        a.dtype,
                        compression=_STAGING_COMPRESSION[0],
                        compression_opts=_STAGING_COMPRESSION[1],
                        chunk_tasks=self.chunk_tasks,
                        data=a,
                    )
            hdf5.fsync_file(f)  # the data is on disk before the shard is marked done
            g.attrs["n_tasks"] = record.n_tasks
            g.attrs["n_frames"] = record.n_frames
            g.attrs["digest"] = record.digest
            g.attrs["dropped"] = json.dumps(record.dropped, sort_keys=True)
            if record.units is not None:
                g.attrs["units"] = np.asarray(record.units, dtype=np.int64)
            g.attrs["done"] = True
            hdf5.fsync_file(f)
        except BaseException as exc:
            if is_disk_full(exc):  # HDF5 cannot be trusted to write more into this file: leave it for a resume
                self._abandon()
                raise self._disk_full(exc, self.tmp_path, f"staging {where}") from None
            try:
                del root[name]
            except Exception:  # noqa: BLE001 - the write error is the one to report
                pass
            raise

    def _check_room(self, path: Path, need: int, doing: str) -> None:
        """Raise DiskFullError (nothing written) unless ``need`` bytes may still be written to ``path``."""
        room = room_bytes(path)
        if room < need:
            err = OSError(errno.ENOSPC, f"{need / 1e6:.1f} MB needed, {room / 1e6:.1f} MB may be written")
            raise self._disk_full(err, path, doing)

    def _abandon(self) -> None:
        """Drop the staging file handle after a failed write (closing may fail again: that is not reported)."""
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except Exception:  # noqa: BLE001 - the disk-full error is the one to report
                pass

    def _disk_full(self, exc: OSError, path: Path, doing: str) -> DiskFullError:
        n = sum(len(v) for v in self._done.values())
        err = DiskFullError(
            f"{path}: no space left while {doing} ({free_space_text(path)}; {str(exc).splitlines()[0][:200]}). "
            f"The staging file {self.tmp_path} keeps the {n} shards finished "
            "before: free some space and run the same command again to resume"
        )
        err.errno = exc.errno or errno.ENOSPC
        return err

    # --- finishing ---------------------------------------------------------------------------
    def finalize(
        self,
        *,
        overwrite: bool | None = None,
        expected_shards: dict[str, int] | None = None,
        allow_gaps: bool = False,
        require_tasks: bool = False,
        encode_threads: int | None = None,
    ) -> str:
        """Consolidate the shards in shard order into ``path``, atomically; return the content hash.

        expected_shards: {split: number of shards}; each split must then hold exactly shards
            0..n-1. Without it, shards 0..max must all be present unless ``allow_gaps``.
        overwrite: replace an existing final file (default: the writer's ``overwrite``).
        Task ``frame`` indices are offset by the frames (or tasks) of the shards before them.
        The file appears under ``path`` only complete (written as ``<path>.finalizing``, fsynced,
        then ``os.replace``); the staging file is removed afterwards.
        require_tasks: a split whose shards hold no task raises ``ValueError`` naming it and the
        ``dropped`` counts (why its candidates were dropped); the generator asks for this (an empty
        split of a recipe is a failed generation), the format itself allows empty splits. Running out of space raises
        :class:`~voxbench.data.errors.DiskFullError` naming the path and the free space; the staging
        file is left as it was, so a later ``finalize`` (or a resumed run) completes it.
        encode_threads: threads that encode gzip chunks (None: one per core, at most 8; 0: HDF5's own
        filters in this thread). The file's content is the same either way.
        The metadata's ``fingerprint`` (:mod:`voxbench.data.fingerprint`) is computed from the rows read here for
        the hash; it is not hashed.
        """
        if encode_threads is not None and (
            isinstance(encode_threads, bool) or not isinstance(encode_threads, (int, np.integer)) or encode_threads < 0
        ):
            raise ValueError(f"encode_threads must be None or an integer >= 0, got {encode_threads!r}")
        src = self._require_open()
        overwrite = self.overwrite if overwrite is None else overwrite
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"dataset file {self.path} exists; pass overwrite=True to replace it")
        order = shard_layout(self._done, expected_shards, allow_gaps, self.path)
        meta = dict(self.metadata)
        dropped = dict(self.metadata.get("dropped", {}))
        for split in order:
            for idx in order[split]:
                for reason, count in self._done[split][idx].dropped.items():
                    dropped[reason] = dropped.get(reason, 0) + count
        meta["dropped"] = dict(sorted(dropped.items()))
        meta["counts"] = {split: sum(self._done[split][i].n_tasks for i in order[split]) for split in sorted(order)}
        has_frames = any(self._done[split][i].n_frames >= 0 for split in order for i in order[split])
        meta["format_version"] = FORMAT_VERSION if has_frames else FRAMELESS_FORMAT_VERSION
        empty = [split for split, n in meta["counts"].items() if n == 0]
        if empty and require_tasks:
            why = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in meta["dropped"].items() if v) or "none recorded"
            raise ValueError(
                f"{self.path}: split {empty[0]!r} of dataset {meta['dataset_id']} has no tasks "
                f"({'splits ' + str(empty) + ' are' if len(empty) > 1 else 'it is'} empty; dropped: {why}); "
                "check the recipe (grid.min_points, the sensor, the meshes)"
            )
        hasher = ContentHasher(meta)
        fingerprint = FingerprintAccumulator()
        self._final_tmp.unlink(missing_ok=True)
        src.flush()
        # the final file is at most about the staging file's size (the same data, compressed at least as well)
        self._check_room(self._final_tmp, self.tmp_path.stat().st_size + SPACE_MARGIN_BYTES, "writing the final file")
        try:
            with hdf5.open_h5(self._final_tmp, "w") as out:
                digests = consolidate_shards(
                    src,
                    out,
                    order,
                    hasher,
                    encode_threads,
                    fingerprint,
                    done=self._done,
                    path=self.path,
                    points_per_voxel=self.metadata["points_per_voxel"],
                    compression=self.compression,
                    compression_opts=self.compression_opts,
                    chunk_tasks=self.chunk_tasks,
                )
                bad = [f"{s}/{i}" for (s, i), h in digests.items() if h.hexdigest() != self._done[s][i].digest]
                if bad:
                    self._drop_shards(bad)
                    raise DatasetCorruptError(
                        f"{self.tmp_path}: staged shards {bad} no longer match the data written; they were dropped "
                        "from the staging file: write them again and finalize"
                    )
                meta["content_hash"] = hasher.hexdigest()
                meta["fingerprint"] = fingerprint.result()  # derived from the arrays: not hashed
                stamp_created(meta)
                stamp_cpu(meta)
                out.attrs[hdf5.METADATA_ATTR] = to_json(meta)
                hdf5.fsync_file(out)
            os.replace(self._final_tmp, self.path)
            hdf5.fsync_path(self.path.parent)
        except BaseException as exc:
            self._final_tmp.unlink(missing_ok=True)
            if is_disk_full(exc):
                raise self._disk_full(exc, self._final_tmp, "writing the final file") from None
            raise
        self.close()
        self.tmp_path.unlink(missing_ok=True)
        self.metadata = meta
        return meta["content_hash"]

    def _drop_shards(self, names: list[str]) -> None:
        for item in names:
            split, idx = item.split("/")
            del self._file[hdf5.SHARDS_GROUP][split][f"{int(idx):08d}"]
            del self._done[split][int(idx)]
        hdf5.fsync_file(self._file)

    def close(self) -> None:
        """Close the staging file without finalizing (it stays for a later resume)."""
        if self._file is not None:
            try:
                self._file.close()
            finally:
                self._file = None

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        n = {s: len(v) for s, v in self._done.items()}
        return f"DatasetWriter({str(self.path)!r}, done shards {n})"
