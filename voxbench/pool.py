"""Calls spread over worker processes: the units of Table II (:mod:`voxbench.scan_table`) on ``--workers`` cores.

:func:`run_calls` runs ``fn(*args)`` calls, in this process for one worker, else on a pool of
``workers`` spawned processes (one BLAS / torch / ray thread each: the processes fill the cores).
A finished call may hand back more calls (work that waited on it, e.g. a sequence's odometry
once its pairs are done). Results are handed to the caller as they come, in completion order;
the caller keys them. Interrupted or failed, the pool's processes are killed before the error
propagates, so no worker outlives the run.

Plug-in estimators are modules imported from a folder under a generated name
(:func:`voxbench.estimators.loading.plugin_folders`); a worker imports the same folders
before it unpickles a call, so a filter holding a plug-in's object (Table II's DNN filter)
crosses to it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable, Iterable, Sequence

#: A call: (key, function, arguments). The function and arguments are pickled for a worker.
Call = tuple[object, Callable, tuple]


class WorkerDied(RuntimeError):
    """A worker process ended while running a call (killed, or out of memory)."""


def _worker_init(folders: Sequence[str]) -> None:
    """One thread for BLAS, torch and the ray caster in this worker; the plug-in folders imported."""
    os.environ.setdefault("VOXBENCH_RAY_THREADS", "1")
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    from voxbench.estimators.loading import import_plugin_folders

    import_plugin_folders([Path(f) for f in folders])


def run_calls(
    calls: Iterable[Call],
    workers: int,
    on_result: Callable[[object, object], Iterable[Call] | None],
    *,
    folders: Sequence[Path] = (),
) -> None:
    """Run ``calls``; ``on_result(key, result)`` gets each result as it comes and may return more calls, run next.

    workers: 1 runs everything here, in order (then the arguments are not pickled); more runs the
    calls on that many spawned processes, the pending ones in the order given (put the longest
    first). folders: plug-in folders every worker imports first (default: none). A worker that dies
    raises :class:`WorkerDied`; an error in a call is raised here, and the other calls are abandoned.
    """
    queue = deque(calls)
    if workers <= 1:
        while queue:
            key, fn, args = queue.popleft()
            queue.extendleft(reversed(list(on_result(key, fn(*args)) or ())))
        return
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_worker_init,
        initargs=([str(f) for f in folders],),
    )
    pending: dict = {}
    try:

        def feed() -> None:  # keep every worker busy and one call queued beside it, no more (the rest stay ordered)
            while queue and len(pending) < 2 * workers:
                key, fn, args = queue.popleft()
                pending[pool.submit(fn, *args)] = key

        feed()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                key = pending.pop(fut)
                queue.extendleft(reversed(list(on_result(key, fut.result()) or ())))
            feed()
    except BrokenProcessPool:
        raise WorkerDied("a worker process ended while running a call (killed, or out of memory?)") from None
    finally:
        procs = list((getattr(pool, "_processes", None) or {}).values()) if pending else []
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:  # interrupted or failed: the running calls are abandoned and their workers ended now
            proc.kill()
        pool.shutdown(wait=True)
