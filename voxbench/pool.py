"""Calls spread over worker processes: the units of Table II (:mod:`voxbench.scan.table`) on ``--workers`` cores.

:func:`run_calls` runs ``fn(*args)`` calls, in this process for one worker, else on a pool of
``workers`` spawned processes (one BLAS / torch / ray thread each: the processes fill the cores).
A finished call may hand back more calls (work that waited on it, e.g. a sequence's odometry
once its pairs are done). Results are handed to the caller as they come, in completion order;
the caller keys them. Interrupted or failed, the pool's processes are killed before the error
propagates, so no worker outlives the run.

:class:`Workers` is the pool (``voxbench generate``'s too): plain processes and pipes, with no
thread or exit handler of this process waiting on them, so that ending it cannot block
(``concurrent.futures``' manager thread could).

Plug-in estimators are modules imported from a folder under a generated name
(:func:`voxbench.estimators.loading.plugin_folders`); a worker imports the same folders
before it unpickles a call, so a filter holding a plug-in's object (Table II's DNN filter)
crosses to it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
import traceback
from collections import deque
from multiprocessing.connection import wait
from multiprocessing.reduction import ForkingPickler
from pathlib import Path
from queue import SimpleQueue
from typing import Callable, Iterable, Sequence

#: A call: (key, function, arguments). The function and arguments are pickled for a worker.
Call = tuple[object, Callable, tuple]

#: Seconds :meth:`Workers.close` waits for each worker to end, before and after killing it.
JOIN_S = 10.0


class WorkerDied(RuntimeError):
    """A worker process ended while running a call (killed, or out of memory)."""


class CallFailed(RuntimeError):
    """A call of :func:`run_calls` given ``describe`` failed: the message names it (``describe(key)``) and the error;
    ``key`` is the call's key, ``__cause__`` the error itself (with the worker's traceback as its cause)."""

    def __init__(self, message: str, key: object):
        super().__init__(message)
        self.key = key


class CallTimedOut(CallFailed):
    """A call ran past :func:`run_calls`' per-call time limit; its worker (and every other) was killed."""


#: The environment variable giving :func:`run_calls` a per-call time limit in seconds when the caller sets none.
CALL_TIMEOUT_ENV = "VOXBENCH_CALL_TIMEOUT_S"


def call_timeout_from_env() -> float | None:
    """``$VOXBENCH_CALL_TIMEOUT_S`` as seconds (unset or empty: None, no limit); ValueError naming it unless it is
    a finite number > 0."""
    import math

    text = os.environ.get(CALL_TIMEOUT_ENV, "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{CALL_TIMEOUT_ENV}={text!r}: expected a finite number of seconds > 0 (or unset: no limit)")
    return value


class _RemoteTraceback(Exception):
    """The traceback of a call's error in its worker (the error's ``__cause__``)."""

    def __str__(self) -> str:
        return self.args[0]


#: What a worker sends once it is initialised, before any result.
_READY = ("ready",)


def _serve(calls, results, initializer: Callable, initargs: tuple) -> None:
    """A worker: run the calls received in order, send back ``(True, result)`` or ``(False, error, traceback)``."""
    initializer(*initargs)
    results.send(_READY)  # the per-call clock starts here, not while the worker spawns and imports
    received: SimpleQueue = SimpleQueue()

    def read() -> None:  # drained at once: the parent never blocks sending while this worker sends a result
        try:
            while True:
                received.put(calls.recv_bytes())
        except (EOFError, OSError):  # the parent closed the pipe (or died): end after the calls received
            received.put(None)

    threading.Thread(target=read, name="voxbench-calls", daemon=True).start()
    while (data := received.get()) is not None:
        fn, args = ForkingPickler.loads(data)
        try:
            reply = (True, fn(*args))
        except BaseException as exc:
            reply = (False, exc, traceback.format_exc())
        try:
            results.send(reply)
        except Exception as exc:  # the result or the error does not pickle
            what = "result" if reply[0] else f"error ({reply[1]!r})"
            results.send((False, RuntimeError(f"{fn.__qualname__}: its {what} could not be sent back: {exc!r}"), ""))


class Workers:
    """``n`` spawned worker processes; each runs the calls sent to it one after another, in order.

    :meth:`close` (the end of a ``with`` block) kills the workers with calls in flight (an
    interrupted or failed run abandons them), lets the idle ones end, and joins each within
    :data:`JOIN_S`. A worker's ends of its pipes are closed here once it is started, so a
    worker that dies reads as a closed pipe: :class:`WorkerDied`, never a wait.
    """

    def __init__(self, n: int, initializer: Callable, initargs: tuple = ()):
        ctx = mp.get_context("spawn")
        self.busy = [0] * n  # calls in flight, per worker
        self.began = [0.0] * n  # when each worker's current call (the first of those in flight) began
        self.current: int | None = None
        self.ready = [False] * n  # initialised (sent _READY): only then does a call's time count
        self._procs: list = []
        self._calls: list = []
        self._results: list = []
        try:
            for _ in range(n):
                call_r, call_w = ctx.Pipe(duplex=False)
                result_r, result_w = ctx.Pipe(duplex=False)
                self._calls.append(call_w)
                self._results.append(result_r)
                self._procs.append(
                    ctx.Process(target=_serve, args=(call_r, result_w, initializer, initargs), name="voxbench-worker")
                )
                try:
                    self._procs[-1].start()
                finally:
                    call_r.close()
                    result_w.close()
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def send(self, k: int, fn: Callable, args: tuple) -> None:
        """Queue ``fn(*args)`` on worker ``k``."""
        try:
            self._calls[k].send((fn, args))
        except OSError:  # its pipe's reader is gone: the worker died
            raise WorkerDied("a worker process ended while running a call (killed, or out of memory?)") from None
        if not self.busy[k] and self.ready[k]:
            self.began[k] = time.monotonic()
        self.busy[k] += 1

    def wait(self, timeout: float | None = None) -> list[tuple[int, object]]:
        """Wait for results -> ``[(worker, result)]``, one for each worker that has one (none when ``timeout``
        seconds pass first); a call's error is raised here."""
        busy = [k for k, n in enumerate(self.busy) if n]
        if not busy:
            return []
        ready = set(wait([self._results[k] for k in busy] + [self._procs[k].sentinel for k in busy], timeout))
        out = []
        for k in busy:
            if self._results[k] not in ready and self._procs[k].sentinel not in ready:
                continue
            self.current = k  # the worker whose reply is read: an error raised here is its call's
            reply = self._reply(k)
            if reply == _READY:
                self.ready[k] = True
                self.began[k] = time.monotonic()
                if self._results[k].poll(0) or not self._procs[k].is_alive():  # a result already, or died
                    reply = self._reply(k)
                else:
                    continue
            self.began[k] = time.monotonic()  # its next call, if any, starts now
            self.busy[k] -= 1
            if not reply[0]:
                if reply[2]:
                    reply[1].__cause__ = _RemoteTraceback(reply[2])
                raise reply[1]
            out.append((k, reply[1]))
        return out

    def _reply(self, k: int):
        try:
            return self._results[k].recv()
        except (EOFError, OSError):  # died, perhaps while sending: its pipe reads as closed
            raise WorkerDied("a worker process ended while running a call (killed, or out of memory?)") from None

    def close(self) -> None:
        """Kill the workers with calls in flight, end the others, join each within :data:`JOIN_S`."""
        started = [(k, p) for k, p in enumerate(self._procs) if p.pid is not None]
        for k, proc in started:
            if self.busy[k]:
                proc.kill()
        for conn in self._calls:  # an idle worker ends when its pipe closes
            conn.close()
        for _, proc in started:
            proc.join(JOIN_S)
            if proc.exitcode is None:
                proc.kill()
                proc.join(JOIN_S)
        for conn in self._results:
            conn.close()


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
    call_timeout_s: float | None = None,
    describe: Callable[[object], str] | None = None,
) -> None:
    """Run ``calls``; ``on_result(key, result)`` gets each result as it comes and may return more calls, run next.

    workers: 1 runs everything here, in order (then the arguments are not pickled); more runs the
    calls on that many spawned processes, the pending ones in the order given (put the longest
    first). folders: plug-in folders every worker imports first (default: none). A worker that dies
    raises :class:`WorkerDied`; an error in a call is raised here, and the other calls are abandoned.
    call_timeout_s: the most seconds one call may run (default ``$VOXBENCH_CALL_TIMEOUT_S``, else no
    limit); a call past it raises :class:`CallTimedOut` once every worker is killed. A limit runs even
    one worker's calls in a spawned process, the only way to end a hung call. describe: ``describe(key)``
    names a call (``"estimator 'x' on frame 3"``); given, a call's error is raised as :class:`CallFailed`
    naming it, caused by the error itself.
    """
    if call_timeout_s is None:
        call_timeout_s = call_timeout_from_env()
    elif not (isinstance(call_timeout_s, (int, float)) and 0 < call_timeout_s < float("inf")):
        raise ValueError(f"call_timeout_s must be a finite number of seconds > 0 or None, got {call_timeout_s!r}")
    queue = deque(calls)
    if workers <= 1 and call_timeout_s is None:
        while queue:
            key, fn, args = queue.popleft()
            queue.extendleft(reversed(list(on_result(key, _named(describe, key, fn, args)) or ())))
        return
    workers = max(workers, 1)
    keys = [deque() for _ in range(workers)]  # per worker: the (key, function) of its calls in flight, in order
    with Workers(workers, _worker_init, ([str(f) for f in folders],)) as team:

        def feed() -> None:  # keep every worker busy and one call queued beside it, no more (the rest stay ordered)
            while queue:
                k = min(range(workers), key=lambda j: len(keys[j]))
                if len(keys[k]) >= 2:
                    return
                key, fn, args = queue.popleft()
                team.send(k, fn, args)
                keys[k].append((key, fn))

        feed()
        while any(keys):
            timeout = None if call_timeout_s is None else _time_left(team, call_timeout_s)
            try:
                results = team.wait(timeout)
            except Exception as exc:
                if describe is None or team.current is None:
                    raise
                key, fn = keys[team.current][0]
                raise CallFailed(_failure(describe, key, fn, exc), key) from exc
            for k, result in results:
                queue.extendleft(reversed(list(on_result(keys[k].popleft()[0], result) or ())))
            if call_timeout_s is not None:
                _check_overdue(team, keys, call_timeout_s, describe)
            feed()


def _named(describe, key, fn: Callable, args: tuple):
    """``fn(*args)`` here; with ``describe``, its error raised as :class:`CallFailed` naming the call."""
    if describe is None:
        return fn(*args)
    try:
        return fn(*args)
    except Exception as exc:
        raise CallFailed(_failure(describe, key, fn, exc), key) from exc


def _failure(describe, key, fn: Callable, exc: BaseException) -> str:
    return f"{describe(key)}: {getattr(fn, '__qualname__', fn)} failed: {type(exc).__name__}: {exc}"


def _time_left(team: Workers, limit: float) -> float | None:
    """Seconds until the first busy worker's current call reaches ``limit`` (at least 0; None: none is ready)."""
    now = time.monotonic()
    left = [team.began[k] + limit - now for k, n in enumerate(team.busy) if n and team.ready[k]]
    return max(0.0, min(left)) if left else None


def _check_overdue(team: Workers, keys: list, limit: float, describe) -> None:
    """:class:`CallTimedOut` for the first worker whose current call has run ``limit`` seconds."""
    now = time.monotonic()
    for k, n in enumerate(team.busy):
        if n and team.ready[k] and now - team.began[k] >= limit:
            key, fn = keys[k][0]
            what = describe(key) if describe is not None else f"call {key!r}"
            raise CallTimedOut(
                f"{what}: {getattr(fn, '__qualname__', fn)} ran past the per-call limit of {limit:g} s "
                f"(call_timeout_s, ${CALL_TIMEOUT_ENV}); its worker and the others were killed",
                key,
            )
