"""The entry point of the ``voxbench`` console script: :func:`main` runs a subcommand and turns every error into one
line on stderr (:func:`unexpected_error_line` for those no subcommand names), never a traceback for bad input.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from voxbench.cli.parser import build_parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``voxbench`` console script."""

    from voxbench.data.errors import DatasetError
    from voxbench.data.locks import LockBusy
    from voxbench.estimators import CheckFailed, EstimatorLoadError
    from voxbench.pool import CallFailed

    args = build_parser().parse_args(argv)
    try:
        debug = debug_enabled()
    except ValueError as exc:  # checked before the command runs: a misspelt value writes nothing
        print(f"voxbench {args.command}: error: {exc}", file=sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except (
        FileNotFoundError,
        FileExistsError,
        ValueError,
        KeyError,
        DatasetError,
        EstimatorLoadError,
        CheckFailed,
        LockBusy,
        CallFailed,
    ) as exc:
        if debug:
            raise
        print(f"voxbench {args.command}: error: {exc} (VOXBENCH_DEBUG=1 for the traceback)", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the one top-level handler: bad input never prints a traceback
        if debug:
            raise
        print(
            f"voxbench {args.command}: error: {unexpected_error_line(exc)} (VOXBENCH_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 2


#: The values of ``VOXBENCH_DEBUG`` (case and surrounding blanks ignored) that turn the tracebacks off and on.
DEBUG_OFF = ("", "0", "false", "no", "off")
DEBUG_ON = ("1", "true", "yes", "on")


def debug_enabled() -> bool:
    """Whether ``VOXBENCH_DEBUG`` asks for tracebacks: unset or one of :data:`DEBUG_OFF` is off, one of
    :data:`DEBUG_ON` is on; any other value is a ValueError naming it (was: any non-empty value, ``0`` too, on)."""
    raw = os.environ.get("VOXBENCH_DEBUG", "")
    value = raw.strip().lower()
    if value in DEBUG_OFF or value in DEBUG_ON:
        return value in DEBUG_ON
    shown = ", ".join(v for v in DEBUG_OFF if v)
    raise ValueError(f"VOXBENCH_DEBUG={raw!r}: expected 1, true, yes or on (tracebacks), or {shown} or empty (none)")


def unexpected_error_line(exc: BaseException) -> str:
    """One line for an error no subcommand turned into a message: its type, its text and where it was raised.

    ``OSError`` keeps its file name and errno text (``disk full``, ``permission denied``);
    others read ``<Type>: <message> (in <module>.<function>)``: the innermost frame of voxbench
    or of a plug-in (not of numpy or the standard library), else the innermost frame.
    """
    import traceback

    where = ""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [
        f
        for f in frames
        if "site-packages" not in f.filename
        and not f.filename.startswith((sys.prefix, sys.base_prefix))
        and not (f.filename == __file__ and f.name == "main")
    ]
    frame = (ours or frames or [None])[-1]
    if frame is not None:
        where = f" (in {Path(frame.filename).with_suffix('').name}.{frame.name})"
    text = str(exc) or repr(exc)
    if isinstance(exc, OSError) and exc.filename is not None and str(exc.filename) not in text:
        text = f"{exc.filename}: {text}"
    return f"{type(exc).__name__}: {text}{where}"
