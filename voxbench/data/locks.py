"""One process at a time in a folder, and files that appear whole: lock files and atomic replacement.

:func:`hold_lock` takes an exclusive ``flock`` on a lock file that says who holds it (pid, command,
since when). A second process is refused at once with :class:`LockBusy` naming the lock file and the
holder: it never waits. The lock dies with its process (``kill -9`` included), so a lock file left
behind never blocks a later run. :func:`replace_atomically` writes a file under a temporary name
beside it and renames it into place; :func:`staged_folder` does so for every file a function writes
into a folder. A crash at any moment leaves the old file or the new one under the final name, never a
part of one.
"""

from __future__ import annotations

import os
import shlex
import shutil
import sys
import tempfile
import time
import uuid
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Callable, Iterator

#: The name of the lock file :func:`folder_lock` holds in a folder.
LOCK_NAME = ".voxbench.lock"
#: The prefix of :func:`staged_folder`'s staging folders (any left by a killed run is removed by the next).
STAGING_PREFIX = ".voxbench-staging-"


class LockBusy(RuntimeError):
    """Another live process holds the lock: ``lock`` its file, ``holder`` what the file says of it."""

    def __init__(self, message: str, lock: Path, holder: str):
        super().__init__(message)
        self.lock, self.holder = lock, holder


def _holder_text() -> str:
    argv = list(sys.argv)
    if not argv or Path(argv[0]).name in ("__main__.py", "-c", ""):  # python -m / -c: the interpreter's command line
        argv = list(getattr(sys, "orig_argv", argv)) or ["python"]
    command = shlex.join([Path(argv[0]).name, *argv[1:]])
    return f"pid {os.getpid()}: {command[:300]} (since {time.strftime('%Y-%m-%d %H:%M:%S')})\n"


@contextmanager
def hold_lock(lock: str | Path, what: str) -> Iterator[Path]:
    """Hold the exclusive lock file ``lock`` for the block; :class:`LockBusy` at once if another process holds it.

    what: what the lock guards, for the message (``"the leaderboard folder out/"``). The file holds the
    holder's pid and command while held and is removed on release. No-op where ``fcntl`` is missing.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield Path(lock)
        return
    lock = Path(lock)
    lock.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 1024).decode(errors="replace").strip() or "a process that has not written its pid yet"
            os.close(fd)
            raise LockBusy(
                f"{what} is in use by another process ({holder}; lock {lock}): wait for it to end or stop it; "
                "nothing was written",
                lock,
                holder,
            ) from None
        try:  # the holder may have removed the file between our open and flock: lock the new one
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, _holder_text().encode())
        yield lock
    finally:
        lock.unlink(missing_ok=True)
        os.close(fd)


def folder_lock(folder: str | Path, what: str) -> AbstractContextManager[Path]:
    """:func:`hold_lock` on ``<folder>/.voxbench.lock`` (the folder made): one writer of the folder at a time."""
    return hold_lock(Path(folder) / LOCK_NAME, f"{what} {folder}")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def replace_atomically(path: str | Path, save: Callable[[Path], object]) -> Path:
    """Write ``path`` through ``save(tmp)``, ``tmp`` a fresh name beside it with the same suffix (a writer that
    reads the format from the suffix, as ``savefig`` does, still works), fsynced and renamed over ``path``;
    on any error the temporary file is removed and ``path`` left as it was. Returns ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        save(tmp)
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text_atomically(path: str | Path, text: str) -> Path:
    """``path`` replaced by ``text`` (UTF-8) through :func:`replace_atomically`."""
    return replace_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


@contextmanager
def staged_folder(folder: str | Path) -> Iterator[Path]:
    """A staging folder inside ``folder`` for the block to write into; at its end each file written there is
    fsynced and renamed to the same relative path under ``folder`` (each file whole: the old one or the new).

    An error in the block moves nothing. Hold the folder's lock (:func:`folder_lock`): staging folders
    of killed runs found in ``folder`` are removed first.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob(STAGING_PREFIX + "*"):
        shutil.rmtree(old, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=folder))
    try:
        yield staging
        for path in sorted(p for p in staging.rglob("*") if p.is_file()):
            final = folder / path.relative_to(staging)
            final.parent.mkdir(parents=True, exist_ok=True)
            _fsync(path)
            os.replace(path, final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
