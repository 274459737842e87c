"""Where a generation run's shards are built: in this process, in local worker processes, or on a Dask cluster.

The workers (:func:`_worker_init`) ignore Ctrl-C (the parent decides what to keep), use one BLAS thread and
one ray-casting thread each, and die with their parent. A worker that dies mid-shard is :class:`WorkerDied`;
the ``dask`` executor without its extra is :class:`MissingExtra`.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
import uuid
from collections import deque
from contextlib import contextmanager
from functools import lru_cache

from voxbench.generate.shards import ShardQueue, SwitchCost, build_shard, shard_group
from voxbench.pool import WorkerDied as PoolWorkerDied
from voxbench.pool import Workers
from voxbench.recipes import Recipe

EXECUTORS = ("processes", "dask")
DASK_CONNECT_TIMEOUT_S = 20  # how long --scheduler ADDRESS may take to answer


class WorkerDied(RuntimeError):
    """A worker process ended while building a shard (killed, out of memory); the finished shards are kept."""


class MissingExtra(ImportError):
    """An executor needs an optional extra that is not installed."""


def _die_with_parent(parent_pid: int) -> None:
    """End this worker process when its parent dies (SIGTERM, kill -9): Linux's PR_SET_PDEATHSIG
    where available, and a watchdog thread polling ``os.getppid()`` everywhere."""
    import threading

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # 1: PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl: the watchdog remains
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="voxbench-parent-watchdog", daemon=True).start()


def _worker_init(parent_pid: int) -> None:
    # Ctrl-C reaches the whole process group: the parent alone decides what to keep.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Workers use one thread each for ray casting: the processes already fill the cores.
    os.environ.setdefault("VOXBENCH_RAY_THREADS", "1")
    _one_blas_thread()
    _die_with_parent(parent_pid)


@lru_cache(maxsize=1)
def _one_blas_thread() -> None:
    """Limit this worker's BLAS pool to one thread, for good. The processes already fill the cores; a
    second OpenBLAS thread waits on a busy core, and a forest pair's (Q, 3) x (3, 3) products took 20 ms
    instead of 2 (a pair 1.4x slower). Each output element is computed the same way: the data is the same.
    Once per process (cached): a Dask worker calls it for every shard it builds."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")


def _worker_build(recipe_text: str, recipe_path: str, split: str, shard: int, units: range):
    """Build one shard in a worker (a process of the pool or a Dask worker) -> (split, shard, Unit)."""
    os.environ.setdefault("VOXBENCH_RAY_THREADS", "1")
    _one_blas_thread()  # a Dask worker runs no initializer of ours
    recipe = _worker_recipe(recipe_text, recipe_path)
    return split, shard, build_shard(recipe, split, units)


@lru_cache(maxsize=2)
def _worker_recipe(recipe_text: str, recipe_path: str) -> Recipe:
    """The parsed recipe of a worker's shards (parsed once per worker)."""
    from voxbench.recipes import parse_recipe

    return parse_recipe(recipe_text, path=recipe_path)


def _run_serial(recipe: Recipe, todo: list, record) -> None:
    for split, shard, units in todo:
        record(split, shard, build_shard(recipe, split, units))


def _run_processes(recipe: Recipe, todo: list, workers: int, record) -> None:
    """One worker process per ``workers``, two shards in flight each, fed by a :class:`ShardQueue`."""
    queue = ShardQueue(recipe, todo)
    n = min(workers, len(todo))
    group = [None] * n
    pending = [deque() for _ in range(n)]  # per worker: (group, submitted at) of its shards in flight, in order
    cost = SwitchCost()
    try:
        with Workers(n, _worker_init, (os.getpid(),)) as team:

            def feed(k: int) -> None:
                g, item = queue.next_for(group[k], cost.shards)
                if item is not None:
                    group[k] = g
                    team.send(k, _worker_build, (recipe.text, recipe.path, *item))
                    pending[k].append((g, time.monotonic()))

            for _ in range(2):
                for k in range(n):
                    feed(k)
            while any(pending):
                results = team.wait()
                now = time.monotonic()
                for k, result in sorted(results, key=lambda r: pending[r[0]][0][1]):  # in submission order
                    g, submitted = pending[k].popleft()
                    record(*result)
                    cost.done(k, g, submitted, now)
                    feed(k)
    except PoolWorkerDied:
        # seen in a result, or in sending a shard to a worker that has just died
        raise WorkerDied("a worker process ended while building a shard (killed, or out of memory?)") from None


def _require_dask() -> None:
    """Raise :class:`MissingExtra` naming the ``dask`` extra unless dask.distributed imports."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError as err:
        raise MissingExtra(
            f"--executor dask needs the optional extra 'dask' (dask[distributed]): pip install 'voxbench[dask]' ({err})"
        ) from None


@contextmanager
def dask_client(scheduler: str | None, workers: int):
    """A ``dask.distributed`` Client of ``scheduler`` (an address), or of a new LocalCluster of
    ``workers`` processes with one thread each, closed (with its cluster) on exit. Raises
    ValueError naming the address when no scheduler answers within ``DASK_CONNECT_TIMEOUT_S``."""
    _require_dask()
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client, cluster = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S), None
        except (OSError, TimeoutError) as err:
            raise ValueError(
                f"--scheduler {scheduler}: no dask scheduler answered within {DASK_CONNECT_TIMEOUT_S} s "
                f"({type(err).__name__}: {err})"
            ) from None
    else:
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR
        )  # a cancelled shard is not a warning
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run_dask(recipe: Recipe, todo: list, client, record) -> None:
    """Every shard a task of a dask.distributed cluster; the results are written here as they arrive.

    Scene shards of one sequence go to one worker (a loose restriction: any worker takes them if
    that one is gone). A worker that dies mid-shard has its task rerun by the scheduler.
    """
    from dask.distributed import as_completed

    futures = []
    try:
        addresses = sorted(client.scheduler_info()["workers"])
        owner: dict = {}
        for split, shard, units in todo:
            g, hint = shard_group(recipe, split, units), {}
            if g is not None and addresses:
                owner.setdefault(g, addresses[len(owner) % len(addresses)])
                hint = {"workers": [owner[g]], "allow_other_workers": True}
            futures.append(
                client.submit(
                    _worker_build,
                    recipe.text,
                    recipe.path,
                    split,
                    shard,
                    units,
                    pure=False,
                    key=f"voxbench-shard-{split}-{shard}-{uuid.uuid4().hex[:8]}",
                    **hint,
                )
            )
        for fut in as_completed(futures):
            record(*fut.result())
            fut.release()
    finally:
        client.cancel(futures)
