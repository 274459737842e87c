"""A disk cache of parsed mesh files: each OFF file is parsed once per machine, not once per task.

A ModelNet40 recipe draws about 100k tasks from about 9,800 meshes, and parsing a text OFF file
(50 ms for 20k faces) costs more than a task's rays. :func:`cached_arrays` keeps the parsed
vertices (float64) and faces (int64) of a file as an uncompressed ``.npz`` under
``$VOXBENCH_CACHE_DIR/meshes`` (default ``~/.voxbench/cache/meshes``; an empty variable turns the
cache off), keyed by the file's resolved path, size and modification time, so an edited file is
parsed again. The arrays are stored exactly: a cached load is the parsed mesh, bit for bit.
"""

from __future__ import annotations

import hashlib
import os
import uuid
import warnings
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np

CACHE_DIR_ENV = "VOXBENCH_CACHE_DIR"
_FORMAT = b"voxbench mesh cache 1\0"
_warned: set = set()


def cache_root() -> Path | None:
    """voxbench's cache folder, ``$VOXBENCH_CACHE_DIR`` (default ``~/.voxbench/cache``), or None when that
    variable is set to an empty string (no cache)."""
    env = os.environ.get(CACHE_DIR_ENV)
    if env is not None and not env.strip():
        return None
    return Path(env).expanduser() if env else Path.home() / ".voxbench" / "cache"


def cache_dir() -> Path | None:
    """The mesh cache folder, or None when ``$VOXBENCH_CACHE_DIR`` is set to an empty string."""
    root = cache_root()
    return None if root is None else root / "meshes"


def cache_path(path: Path, folder: Path) -> Path:
    """Where the arrays of mesh file ``path`` (as it is now: its size and modification time) are cached."""
    st = path.stat()
    key = _FORMAT + f"{path.resolve()}\0{st.st_size}\0{st.st_mtime_ns}".encode()
    return folder / f"{hashlib.sha256(key).hexdigest()[:32]}.npz"


def _well_formed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether a cache entry holds what :func:`cached_arrays` writes: (V, 3) float64, (F, 3) int64 in range."""
    return (
        vertices.dtype == np.float64
        and vertices.ndim == 2
        and vertices.shape[1] == 3
        and faces.dtype == np.int64
        and faces.ndim == 2
        and faces.shape[1] == 3
        and len(faces) > 0
        and int(faces.min()) >= 0
        and int(faces.max()) < len(vertices)
    )


def cached_arrays(path, parse: Callable[[Path], tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of mesh file ``path``: from the cache, else
    ``parse(path)`` (which raises for a bad file: nothing is cached then), stored for next time.

    A cache entry that cannot be read or does not hold such arrays (a crash while another process
    wrote it, a full disk, an edit) is parsed and written again; a cache folder that cannot be written is warned about once and skipped.
    """
    path = Path(path)
    folder = cache_dir()
    if folder is None:
        return parse(path)
    where = cache_path(path, folder)
    try:
        with np.load(where, allow_pickle=False) as z:
            vertices, faces = z["vertices"], z["faces"]
        if _well_formed(vertices, faces):
            return vertices, faces
    except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile):  # EOFError: an empty (truncated) entry
        pass  # not cached yet, or an unreadable entry: parse and (re)write it
    vertices, faces = parse(path)
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    store_atomically(where, lambda tmp: np.savez(tmp, vertices=vertices, faces=faces), what="mesh cache")
    return vertices, faces


def store_atomically(where: Path, save: Callable[[Path], None], *, what: str) -> bool:
    """Write a cache entry at ``where`` through ``save(tmp)`` and an atomic rename (a reader sees the whole entry or
    none); a folder that cannot be written is warned about once (naming ``what`` and how to set the cache folder)
    and skipped. Returns whether the entry was written."""
    folder = where.parent
    tmp = where.with_name(f"{where.stem}.{uuid.uuid4().hex}.tmp{where.suffix}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        save(tmp)
        os.replace(tmp, where)
        return True
    except OSError as err:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:  # the folder itself is not there (a file in its way)
            pass
        if str(folder) not in _warned:
            _warned.add(str(folder))
            warnings.warn(
                f"{what} {folder} cannot be written ({err.strerror or err}); computing it every time "
                f"(set {CACHE_DIR_ENV} to a writable folder, or to '' to turn the cache off)",
                RuntimeWarning,
                stacklevel=3,
            )
        return False
