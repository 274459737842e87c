"""Downloading a release's files: byte ranges from an http(s) URL or a local release folder, resumed after an
interruption, copied into a ``.part`` file checked against the manifest's size, retried.
"""

from __future__ import annotations

import http.client
import os
import re
import stat
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import voxbench
from voxbench.data.errors import ReleaseError

CHUNK_BYTES = 1 << 20
PROGRESS_MIN_BYTES = 16 << 20  # a progress bar only for files at least this large
TIMEOUT_S = 60.0
RETRY_WAIT_S = 1.0  # before the k-th resume, k times this
_CONTENT_RANGE = re.compile(r"^bytes (\d+)-(\d+)/(\d+|\*)$")


class _WrongBytes(ReleaseError):
    """The source serves bytes other than the manifest's file (its length, its range): the part is deleted."""


class _Interrupted(Exception):
    """A download that stopped before its end (connection closed or reset, a timeout): resumable."""


def _url(base: str, name: str) -> str:
    return f"{base}/{urllib.parse.quote(name)}"


def _open_url(url: str, offset: int = 0):
    """The HTTP response for ``url`` from byte ``offset`` (a Range request when > 0); ReleaseError for an HTTP
    error status, :class:`_Interrupted` when the server cannot be reached."""
    headers = {"User-Agent": f"voxbench/{voxbench.__version__}"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    try:
        return urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=TIMEOUT_S)
    except urllib.error.HTTPError as err:
        err.close()
        if err.code == 416 and offset:  # the server's file ends before the part: not a prefix of it
            raise _WrongBytes(f"{url}: HTTP 416, no byte {offset} to resume from") from None
        raise ReleaseError(f"{url}: HTTP {err.code} {err.reason}") from None
    except (urllib.error.URLError, http.client.HTTPException, OSError) as err:
        raise _Interrupted(f"{url}: cannot connect ({getattr(err, 'reason', err)})") from None
    except ValueError as err:  # a malformed URL
        raise ReleaseError(f"{url}: {err}") from None


def _regular_or_absent(path: Path) -> bool:
    """True when ``path`` is a regular file (not a link), False when absent; ReleaseError for anything else."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(st.st_mode):
        raise ReleaseError(f"{path} exists and is not a regular file (a link, a folder or a device): move it away")
    return True


def _open_stream(base, is_url: bool, entry: dict, offset: int):
    """(a readable stream of the entry's bytes, the offset it starts at, what to call it in errors).

    The start is ``offset`` when the source resumes there, 0 when an HTTP server ignored the Range request."""
    if not is_url:
        path = Path(base) / entry["name"]
        st = os.stat(path) if path.exists() else None
        if st is None or not stat.S_ISREG(st.st_mode):
            raise ReleaseError(f"{path}: the release's file is missing or not a regular file")
        f = open(path, "rb")
        f.seek(offset)
        return f, offset, str(path)
    url = _url(base, entry["name"])
    resp = _open_url(url, offset)
    size, start = entry["size"], 0
    if resp.status == 206:
        m = _CONTENT_RANGE.match(resp.headers.get("Content-Range", ""))
        if m is None or int(m.group(1)) != offset or m.group(3) not in ("*", str(size)):
            resp.close()
            raise _WrongBytes(
                f"{url}: answered the Range request for bytes {offset}- with Content-Range "
                f"{resp.headers.get('Content-Range')!r} (the manifest's size is {size})"
            )
        start = offset
    elif resp.status != 200:
        resp.close()
        raise ReleaseError(f"{url}: HTTP {resp.status} {resp.reason}")
    length = resp.headers.get("Content-Length")
    if length is not None and length.isdigit() and start + int(length) != size:
        resp.close()
        raise _WrongBytes(
            f"{url}: serves {start + int(length)} bytes, the manifest says {size}: not the file the manifest lists"
        )
    return resp, start, url


def _copy_into(stream, where: str, part: Path, start: int, size: int, bar) -> int:
    """Write ``stream`` into ``part`` from byte ``start`` (truncating there), never past ``size``; returns the
    bytes the part holds. A stream that breaks off raises :class:`_Interrupted` (what arrived is kept)."""
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(part, flags, 0o644)
    with os.fdopen(fd, "wb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise ReleaseError(f"{part}: not a regular file")
        f.truncate(start)
        f.seek(start)
        done = start
        bar.reset(total=size)
        bar.update(start)
        try:
            while True:
                try:  # one byte more than the manifest allows: a longer body is caught, never stored
                    chunk = stream.read(min(CHUNK_BYTES, size - done + 1))
                except (http.client.HTTPException, OSError) as err:
                    raise _Interrupted(f"{where}: the transfer broke off at byte {done} ({err})") from None
                if not chunk:
                    break
                if done + len(chunk) > size:
                    raise _WrongBytes(f"{where}: sends more than the manifest's {size} bytes")
                f.write(chunk)
                done += len(chunk)
                bar.update(len(chunk))
        finally:
            f.flush()
            os.fsync(f.fileno())
    if done < size:
        raise _Interrupted(f"{where}: the transfer ended at byte {done} of {size}")
    return done


def _download(base, is_url: bool, entry: dict, part: Path, *, progress: bool, retries: int) -> None:
    """Bring ``part`` to the entry's full size, resuming what it holds; ReleaseError after ``retries`` resumes."""
    from tqdm.auto import tqdm

    size = entry["size"]
    last = None
    with tqdm(
        total=size, unit="B", unit_scale=True, desc=entry["name"], disable=not progress or size < PROGRESS_MIN_BYTES
    ) as bar:
        for attempt in range(retries + 1):
            if attempt:
                time.sleep(RETRY_WAIT_S * attempt)
            have = part.stat().st_size if _regular_or_absent(part) else 0
            if have > size:  # not a prefix of this file
                part.unlink()
                have = 0
            if have == size:
                return
            try:
                stream, start, where = _open_stream(base, is_url, entry, have)
                with stream:
                    _copy_into(stream, where, part, start, size, bar)
                return
            except _Interrupted as exc:
                if not is_url:  # a local file shorter than its manifest says: resuming cannot help
                    part.unlink(missing_ok=True)
                    raise ReleaseError(f"{exc}: the release folder's file is shorter than its manifest says") from None
                last = exc
            except _WrongBytes:
                part.unlink(missing_ok=True)
                raise
    kept = part.stat().st_size if part.exists() else 0
    raise ReleaseError(
        f"{last}; {kept} of {size} bytes kept in {part} after {retries} resumes: run the same command again to resume"
    )
