"""The checks the writer runs before it stages anything: the compression asked for, a shard's arrays against the
schema (fields, ranks, the shard-local ``frame`` index), its ``dropped`` counts and its ``units`` range."""

from __future__ import annotations

import numpy as np

from voxbench.data.schema import validate_arrays


def check_compression(compression, compression_opts):
    if compression == "gzip":
        level = 4 if compression_opts is None else compression_opts
        if not isinstance(level, int) or not 0 <= level <= 9:
            raise ValueError(f"gzip compression_opts must be a level 0..9, got {compression_opts!r}")
        return "gzip", level
    if compression in ("lzf", None):
        if compression_opts is not None:
            raise ValueError(f"compression {compression!r} takes no compression_opts, got {compression_opts!r}")
        return compression, None
    raise ValueError(f"compression must be 'gzip', 'lzf' or None, got {compression!r}")


def prevalidate(arrays, fields, where: str) -> dict[str, np.ndarray]:
    """numpy arrays with at least the field's rank, so schema.validate_arrays can index their shapes."""
    if not isinstance(arrays, dict):
        raise TypeError(f"{where}: expected a dict of arrays, got {type(arrays).__name__}")
    out = {}
    for f in fields:
        if f.name not in arrays:
            continue
        a = np.asarray(arrays[f.name])
        if a.ndim != 1 + len(f.shape):
            raise ValueError(
                f"{where}: field {f.name!r} has shape {a.shape}, expected {1 + len(f.shape)} dimensions "
                f"(items, {', '.join(map(str, f.shape))})"
            )
        out[f.name] = a
    out.update({k: v for k, v in arrays.items() if k not in out})
    validate_arrays(out, fields, where=where)
    return out


def check_frame_index(tasks: dict, frames: dict | None, n_tasks: int, n_frames: int, where: str) -> None:
    """Raise ValueError unless the tasks' shard-local ``frame`` indexes the shard's frames (or, without frames, its
    tasks)."""
    limit = n_frames if frames is not None else n_tasks
    fr = tasks["frame"]
    if n_tasks and (fr.min() < 0 or fr.max() >= limit):
        what = f"its {n_frames} frames" if frames is not None else f"its {n_tasks} tasks (no frames given)"
        raise ValueError(
            f"{where} tasks: field 'frame' holds values {fr.min()}..{fr.max()}, it must index {what} (shard-local)"
        )


def checked_dropped(dropped: dict | None, where: str) -> dict[str, int]:
    """``dropped`` as {reason: int count}; ValueError unless it maps names to non-negative counts."""
    dropped = dict(dropped or {})
    for reason, count in dropped.items():
        if (
            not isinstance(reason, str)
            or isinstance(count, bool)
            or not isinstance(count, (int, np.integer))
            or count < 0
        ):
            raise ValueError(
                f"{where}: dropped must map reason names to non-negative counts, got {reason!r}: {count!r}"
            )
    return {k: int(v) for k, v in dropped.items()}


def checked_units(units, where: str) -> tuple[int, int] | None:
    """``units`` as an int range ``(start, stop)`` (None stays None); ValueError unless 0 <= start <= stop."""
    if units is not None:
        units = tuple(int(u) for u in units)
        if len(units) != 2 or not 0 <= units[0] <= units[1]:
            raise ValueError(f"{where}: units must be a range (start, stop) with 0 <= start <= stop, got {units}")
    return units
