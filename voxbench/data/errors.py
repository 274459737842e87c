"""Errors raised when a voxbench dataset file is damaged, malformed or of another format."""

from __future__ import annotations


class DatasetError(Exception):
    """Base class of the dataset errors; the message names the file and the problem."""


class DatasetCorruptError(DatasetError):
    """The file cannot be read (truncated, not HDF5, a damaged chunk) or its content hash differs."""


class DatasetFormatError(DatasetError):
    """The file reads but is not a voxbench dataset of this format (missing field, wrong format_version)."""


class DiskFullError(DatasetError, OSError):
    """Writing a dataset ran out of space (or into the file size limit); the message names the path and the
    free space. The staging file keeps the shards finished before: run the same command again to resume."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class DatasetLockedError(DatasetError):
    """The file is open for writing in another process (HDF5's file lock): not damaged, busy."""


class ReleaseError(DatasetError):
    """A release cannot be published or fetched; the message names the file, URL or manifest entry."""
