"""The ``voxbench`` command: generate datasets, inspect them, render scans, train, evaluate, rank.

:mod:`~voxbench.cli.entry` holds the console script's :func:`main`, :mod:`~voxbench.cli.parser` the command line
(one ``_add_<command>`` per subcommand) and :mod:`~voxbench.cli.commands` what each subcommand does.
"""

from __future__ import annotations

from voxbench.cli.commands import leaderboard_options, resume_command, scene_compensation
from voxbench.cli.entry import main, unexpected_error_line
from voxbench.cli.parser import build_parser

__all__ = [
    "main",
    "build_parser",
    "unexpected_error_line",
    "leaderboard_options",
    "resume_command",
    "scene_compensation",
]
