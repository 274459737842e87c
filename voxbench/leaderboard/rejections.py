"""Why a submission is not scored: the error and the rejection the leaderboard lists (Table I's and Table II's)."""

from __future__ import annotations


class SubmissionError(ValueError):
    """A submission that cannot be scored; the message says why."""


class _Rejection(str):
    """A rejected submission: the text ``<folder>: <reason>``, with ``folder`` (its real name) and ``reason`` apart."""

    folder: str
    reason: str

    def __new__(cls, folder: str, reason: str):
        self = super().__new__(cls, f"{folder}: {reason}")
        self.folder, self.reason = folder, reason
        return self
