"""Calls spread over a dask.distributed cluster: :func:`voxbench.pool.run_calls`' contract on dask workers.

``voxbench leaderboard --executor dask [--scheduler ADDRESS]`` runs Table II's scan pairs, its tuning candidates and
its odometry runs here (:func:`run_calls_dask`), as ``voxbench generate --executor dask`` runs shards: each call a task
of the cluster (one thread a worker, the plug-in folders imported before a worker's first call), results handed to
``on_result`` as they complete, the calls it hands back submitted next. The results are the same as on local
processes (the calls are the same functions of the same arguments); only the times differ.
"""

from __future__ import annotations

import pickle
import uuid
from multiprocessing.reduction import ForkingPickler
from pathlib import Path
from typing import Callable, Iterable, Sequence

from voxbench.pool import Call

_READY: set = set()  # per worker process: the plug-in folders already imported


def _on_worker(call: bytes, folders: tuple[str, ...]):
    """Run a pickled ``(fn, args)`` on a dask worker, its threads and plug-in folders set up first (once per
    process): the call is unpickled only then, since its arguments may hold a plug-in's objects (Table II's DNN
    filter), whose modules exist under their generated names only once the folders are imported."""
    if folders not in _READY:
        from voxbench.pool import _worker_init

        _worker_init(list(folders))
        _READY.add(folders)
    fn, args = pickle.loads(call)
    return fn(*args)


def run_calls_dask(
    calls: Iterable[Call],
    client,
    on_result: Callable[[object, object], Iterable[Call] | None],
    *,
    folders: Sequence[Path] = (),
) -> None:
    """Run ``calls`` on the cluster of ``client`` (a ``dask.distributed.Client``); ``on_result(key, result)`` gets each
    result as it completes and may return more calls, submitted at once. An error in a call is raised here (the
    others cancelled); a worker that dies has its call rerun by the scheduler."""
    from dask.distributed import as_completed

    shared = tuple(str(f) for f in folders)
    keys: dict = {}
    pending = as_completed()

    def submit(batch) -> None:
        for key, fn, args in batch:
            name = getattr(fn, "__name__", "call").strip("_")
            call = ForkingPickler.dumps((fn, args)).tobytes()
            fut = client.submit(_on_worker, call, shared, pure=False, key=f"voxbench-{name}-{uuid.uuid4().hex}")
            keys[fut.key] = key
            pending.add(fut)

    submitted = []
    try:
        submit(calls)
        for fut in pending:
            submitted.append(fut)
            result = fut.result()  # raises the call's error
            more = on_result(keys.pop(fut.key), result)
            fut.release()
            if more:
                submit(more)
    finally:
        client.cancel(list(pending.futures) + submitted)
