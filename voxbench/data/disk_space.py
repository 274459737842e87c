"""Running out of disk space: whether a write failed for want of space, quota or the file size limit, the free
space to report, and the bytes a file may still grow by (the writer refuses a shard that cannot fit)."""

from __future__ import annotations

import errno
import shutil
from pathlib import Path


_NO_SPACE = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is a write that ran out of space, quota or the file size limit (HDF5 reports it as
    an OSError whose text carries the errno of the failed write)."""
    if not isinstance(exc, OSError):
        return False
    if exc.errno in _NO_SPACE:
        return True
    text = str(exc)
    return (
        any(f"errno = {code}," in text for code in _NO_SPACE)
        or "No space left on device" in text
        or "File too large" in text
    )


def free_space_text(path: Path) -> str:
    """The free space of the file system holding ``path`` (or its nearest existing parent), e.g. ``"12.3 MB free"``."""
    probe = Path(path)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        return f"{shutil.disk_usage(probe).free / 1e6:.1f} MB free on {probe}"
    except OSError:
        return "free space unknown"


def room_bytes(path: Path) -> int:
    """Bytes that may still be written to ``path``: the free space of its file system, and under a file
    size limit (``RLIMIT_FSIZE``) what the limit leaves above the file's current size."""
    probe = Path(path)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    room = shutil.disk_usage(probe).free
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    except (ImportError, OSError, ValueError):
        return room
    if soft != resource.RLIM_INFINITY:
        room = min(room, soft - (Path(path).stat().st_size if Path(path).exists() else 0))
    return max(0, room)


SPACE_MARGIN_BYTES = 64 << 10  # HDF5's metadata for one shard's groups and datasets, with room to spare
