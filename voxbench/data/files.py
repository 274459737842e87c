"""Input files that cannot hang or exhaust a run: only regular files are opened.

Any path the program is handed (a submission's ``predictions.npz``, an OFF mesh, a KITTI scan, a
recipe) may be a FIFO, a device or a link to one: opening a FIFO blocks until a writer comes, and
reading ``/dev/zero`` never ends. :func:`regular_file` refuses such a path by name before it is
opened (links are followed: a link to a regular file is fine); readers then read no more than the
format announces.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


class NotARegularFile(ValueError):
    """A path that should be a file's is a FIFO, a device, a socket or a folder (the message names it)."""


_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def regular_file(path, what: str = "file") -> Path:
    """``path`` as a Path when it is (or links to) a regular file; else :class:`NotARegularFile` naming ``what``, the
    path and what it is, and ``FileNotFoundError`` when nothing is there. Nothing is opened."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode  # follows links: a link to /dev/zero is a device
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what}") from None
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        via = f" (a link to {os.path.realpath(path)})" if path.is_symlink() else ""
        raise NotARegularFile(f"{path}: {what} is {kind}{via}, not a regular file; refused before reading it")
    return path


def read_bytes(path, what: str = "file", *, max_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (:func:`regular_file`); a larger one is refused by name."""
    path = regular_file(path, what)
    size = path.stat().st_size
    if size > max_bytes:
        raise ValueError(
            f"{path}: {what} is {size} bytes, more than the {max_bytes} allowed; refused before reading it"
        )
    with open(path, "rb") as f:
        return f.read(max_bytes + 1)[:max_bytes]


def read_toml(path, what: str = "TOML file", *, max_bytes: int = 1 << 20) -> dict:
    """The table of a regular TOML file of at most ``max_bytes`` (:func:`read_bytes`): ``FileNotFoundError`` names
    ``what`` and the path when nothing is there, ``ValueError`` the path and the parser's message when it is not
    valid TOML."""
    import tomllib

    try:
        text = read_bytes(path, what, max_bytes=max_bytes).decode("utf-8", errors="replace")
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {path} does not exist") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML: {err}") from None
