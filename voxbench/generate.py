"""``voxbench generate``: build a dataset from a recipe, in shards, over worker processes or a Dask cluster.

Shards are contiguous blocks of units. Each shard is built independently (from the
recipe's seed and its own index) and written as it finishes; the writer orders them by
index, so the dataset and its content hash do not depend on the number of workers or on
the executor (``processes``: local worker processes; ``dask``: tasks of a dask.distributed
cluster whose results are written here). An interrupted run resumes from its finished
shards: SIGINT and SIGTERM keep them, cancel the rest and end the workers, which also die
with their parent when it is killed. One run at a time writes an output (``<output>.lock``).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
import uuid
import warnings
from collections import deque
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

import voxbench
from voxbench.definition import definition_metadata
from voxbench.pool import WorkerDied as PoolWorkerDied
from voxbench.pool import Workers
from voxbench.recipes import Recipe, load_recipe
from voxbench.tasks import FRAME_FAMILIES, Unit, build_unit, concatenate_units, object_classes


@dataclass
class GenerateSummary:
    """What a generation run produced."""

    path: Path
    dataset_id: str
    content_hash: str
    tasks: dict = field(default_factory=dict)  # split -> tasks
    biased: dict = field(default_factory=dict)  # split -> share of biased tasks
    dropped: dict = field(default_factory=dict)  # reason -> count
    shards_built: int = 0
    shards_resumed: int = 0
    seconds: float = 0.0  # the whole run
    first_shard_s: float | None = None  # from the start until the first built shard was staged
    last_shard_s: float | None = None  # ... until the last one was
    finalize_seconds: float = 0.0  # consolidating, compressing and hashing the staged shards

    def format(self) -> str:
        """A short human-readable report."""
        lines = [f"{self.dataset_id} -> {self.path}"]
        for split, n in self.tasks.items():
            lines.append(f"  {split:<6} {n:>8} tasks, {100 * self.biased.get(split, 0.0):5.1f}% biased")
        if self.dropped:
            lines.append(
                "  dropped: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in sorted(self.dropped.items()))
            )
        timing = f"{self.seconds:.1f} s"
        if self.last_shard_s is not None:
            timing += f" (last shard staged at {self.last_shard_s:.1f} s, finalised in {self.finalize_seconds:.1f} s)"
        lines.append(f"  shards: {self.shards_built} built, {self.shards_resumed} resumed; {timing}")
        lines.append(f"  content hash: {self.content_hash}")
        return "\n".join(lines)


def shard_plan(recipe: Recipe) -> list[tuple[str, int, range]]:
    """Every shard of the dataset: (split, shard index, unit indices).

    ``splits.shard_size`` units a shard, numbered in unit order; a scene recipe's shards also end
    where a sequence ends (a shard across two sequences makes its worker build both scenes).
    The shards' order is the units' order, so the dataset does not depend on where they are cut.
    """
    plan = []
    size = recipe.splits.shard_size
    per_sequence = recipe.scene.frames_per_sequence if recipe.dataset.family == "scene" else None
    for split, n_units in recipe.split_sizes.items():
        step = per_sequence or max(n_units, 1)
        starts = [
            (start, min(start + size, first + step, n_units))
            for first in range(0, n_units, step)
            for start in range(first, min(first + step, n_units), size)
        ]
        plan.extend((split, shard, range(lo, hi)) for shard, (lo, hi) in enumerate(starts))
    return plan


def _discard_stale_shards(writer, recipe: Recipe, plan: list) -> None:
    """Forget the staged shards that this plan does not cut the same way (a run of an older voxbench
    cut scene shards every ``shard_size`` units, across sequences; its shards recorded no range):
    they are built again."""
    size = recipe.splits.shard_size
    planned = {(s, i): (u.start, u.stop) for s, i, u in plan}
    for split, n_units in recipe.split_sizes.items():
        old = writer.shard_units(split)
        legacy = {i: (i * size, min((i + 1) * size, n_units)) for i in old}
        bad = sorted(i for i, units in old.items() if planned.get((split, i)) != (units or legacy[i]))
        if bad:
            warnings.warn(
                f"{writer.tmp_path}: {len(bad)} staged {split} shards were cut otherwise than this plan cuts "
                "them (an older voxbench's run); building them again",
                RuntimeWarning,
                stacklevel=3,
            )
            writer.discard_shards(split, bad)


def build_shard(recipe: Recipe, split: str, units: range) -> Unit:
    """Build and concatenate the units of one shard."""
    built = [build_unit(recipe, split, i) for i in units]
    return concatenate_units(built, recipe.dataset.points_per_voxel, recipe.dataset.family in FRAME_FAMILIES)


def shard_group(recipe: Recipe, split: str, units: range):
    """The key of the state a shard's worker reuses: (split, sequence) for a scene recipe (the
    scene, its BVH and trajectory are built once per worker per sequence), None otherwise."""
    if recipe.dataset.family != "scene":
        return None
    return split, units.start // recipe.scene.frames_per_sequence


class ShardQueue:
    """Hands out shards so that a worker keeps its sequence.

    ``next_for(group)`` returns the next shard of ``group`` (the one the worker last built) while
    that group has shards left; else the first shard of a group no worker has started; else the
    last shard of the group with the most left (a worker steals from the end, where the owner
    arrives last), if that group has more than ``switch_cost`` shards left: a worker that changes
    group first builds the group's scene, and stealing one of the owner's last few shards ends the
    run later than leaving them to it. Shards are (split, shard index, unit range); groups come
    from :func:`shard_group`.
    """

    def __init__(self, recipe: Recipe, todo: list[tuple[str, int, range]]):
        self._groups: dict = {}
        for item in todo:
            self._groups.setdefault(shard_group(recipe, item[0], item[2]), []).append(item)
        self._started: set = set()

    def __len__(self) -> int:
        return sum(len(v) for v in self._groups.values())

    def next_for(self, group=None, switch_cost: Callable[[], float] | None = None):
        """(group, shard) for a worker whose last shard was of ``group``; (None, None) when nothing is
        left for it. switch_cost: what changing group costs, in shards of work (:meth:`SwitchCost.shards`),
        asked only when the worker would steal; None: nothing."""
        if self._groups.get(group):
            return group, self._groups[group].pop(0)
        fresh = [g for g, items in self._groups.items() if items and g not in self._started]
        if fresh:
            self._started.add(fresh[0])
            return fresh[0], self._groups[fresh[0]].pop(0)
        busy = max((g for g, items in self._groups.items() if items), key=lambda g: len(self._groups[g]), default=None)
        if busy is None or len(self._groups[busy]) <= (switch_cost() if switch_cost is not None else 0.0):
            return None, None
        return busy, self._groups[busy].pop()


class SwitchCost:
    """What a worker's change of group costs, in shards, from the shards' measured times.

    ``done(worker, group, submitted_s, done_s)`` records a finished shard; a worker builds its shards
    one after the other, so a shard ran from its submission or the worker's previous shard, whichever
    is later. A shard of another group than the worker's previous one (or its first) pays the group's
    set-up (the scene and its BVH, and the worker's start for its first). ``shards()`` is
    ``(median switching shard - median other shard) / median other shard``, 0 until both were seen.
    """

    def __init__(self):
        self._last: dict = {}  # worker -> (group, done_s) of its latest shard
        self._switching: list[float] = []
        self._steady: list[float] = []

    def done(self, worker, group, submitted_s: float, done_s: float) -> None:
        last_group, last_done = self._last.get(worker, (_NO_GROUP, -np.inf))
        seconds = done_s - max(submitted_s, last_done)
        (self._steady if group == last_group else self._switching).append(seconds)
        self._last[worker] = (group, done_s)

    def shards(self) -> float:
        if not (self._switching and self._steady):
            return 0.0
        steady = float(np.median(self._steady))
        return max(0.0, (float(np.median(self._switching)) - steady) / steady) if steady > 0 else 0.0


_NO_GROUP = object()


class GenerationInterrupted(Exception):
    """A run stopped by SIGINT or SIGTERM. Its finished shards are kept in the staging file
    ``staging`` and a run of the same recipe into the same output resumes from them (no staging
    file: the run was interrupted after the dataset was written)."""

    def __init__(self, message: str, signal_number: int, output: Path, staging: Path, shards_kept: int):
        super().__init__(message)
        self.signal_number = signal_number
        self.output = output
        self.staging = staging
        self.shards_kept = shards_kept


class OutputInUse(FileExistsError):
    """Another run is generating into the same output (its lock file is held)."""


class WorkerDied(RuntimeError):
    """A worker process ended while building a shard (killed, out of memory); the finished shards are kept."""


class MissingExtra(ImportError):
    """An executor needs an optional extra that is not installed."""


class _Stop(BaseException):
    """Raised in the main thread by the SIGINT/SIGTERM handler (a BaseException: no ``except Exception`` eats it)."""

    def __init__(self, signal_number: int):
        super().__init__(signal_number)
        self.signal_number = signal_number


@contextmanager
def output_lock(output: Path):
    """Hold ``<output>.lock`` (an exclusive ``flock``) for the run; raise :class:`OutputInUse` if held.

    Taken before the staging file is opened or discarded, so a second run (``--no-resume``
    included) never touches the first run's files. The lock dies with its process (kill -9
    included); the file is removed on release. No-op where ``fcntl`` is missing (Windows).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: HDF5's own file lock is the only guard
        yield
        return
    lock_path = output.with_name(output.name + ".lock")
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise OutputInUse(
                f"{output} is being generated by another run (pid {holder}, lock {lock_path}); "
                "wait for it to finish or stop it first"
            ) from None
        try:  # a run that just finished may have unlinked the file between our open and flock
            same = os.fstat(fd).st_ino == os.stat(lock_path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    try:
        yield
    finally:
        lock_path.unlink(missing_ok=True)
        os.close(fd)


@contextmanager
def _stop_on_signals(state: dict):
    """SIGINT and SIGTERM raise :class:`_Stop` in the main thread, deferred while a shard is being
    written (``state["writing"]``) so that no shard is left half-written. Main thread only."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if state.get("writing") or state.get("stopping"):  # after the first signal: cleaning up
            state["pending"] = signum
        else:
            state["stopping"] = True
            raise _Stop(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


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


EXECUTORS = ("processes", "dask")
COMPRESSIONS: tuple[str, ...] = ("gzip", "lzf", "none")  # of the final file (shards are staged unfiltered)
DASK_CONNECT_TIMEOUT_S = 20  # how long --scheduler ADDRESS may take to answer


def dataset_metadata(recipe: Recipe) -> dict:
    """The metadata record written beside the arrays (Minari-style)."""
    meta = {
        "dataset_id": recipe.dataset_id,
        "family": recipe.dataset.family,
        "recipe": recipe.text,
        "recipe_resolved": recipe.as_dict(used_only=True),
        "voxbench_version": voxbench.__version__,
        "seed": recipe.dataset.seed,
        "points_per_voxel": recipe.dataset.points_per_voxel,
        "bias_threshold_m": recipe.dataset.bias_threshold_m,
        "grid": recipe.as_dict()["grid"] if recipe.dataset.family == "scene" else {"kind": "object-box"},
        "sensor": {"preset": recipe.sensor.preset, "overrides": recipe.sensor.overrides}
        if recipe.dataset.family != "modelnet-uniform"
        else None,
        "class_names": list(object_classes(recipe)) if recipe.dataset.family != "scene" else None,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "description": recipe.dataset.description,
        **definition_metadata(recipe),  # definition_digest, generator_version: the identity; both hashed
    }
    if recipe.dataset.family == "scene":
        from voxbench.scenes.base import SEMANTIC_CLASSES

        meta["class_names"] = list(SEMANTIC_CLASSES)
    if recipe.dataset.family == "kitti":
        meta.update(kitti_metadata(recipe))
    return meta


def kitti_metadata(recipe: Recipe) -> dict:
    """The metadata fields of a kitti-family dataset: its grid, the label space's class names, no simulated sensor,
    the causes it cannot compute, and the source folder's own record (an export's voxbench.json) when it has one."""
    import json

    from voxbench.data.kitti import VOXBENCH_JSON, label_space
    from voxbench.tasks import kitti_root

    root = kitti_root(recipe)
    record = json.loads((root / VOXBENCH_JSON).read_text()) if (root / VOXBENCH_JSON).is_file() else None
    return {
        "grid": recipe.as_dict()["grid"],
        "sensor": None,
        "class_names": list(label_space(root).names),
        "unavailable_causes": ["overlap", "sweep_smear_m"],
        "kitti_source": {
            "voxbench_export": None
            if record is None
            else {k: record.get(k) for k in ("dataset_id", "content_hash", "split", "compensation", "sensor")}
        },
        "provenance": {"kitti_folder": str(root)},
    }  # the folder's path is not part of the content hash


def default_output(recipe: Recipe) -> Path:
    """Where a dataset goes when no output is given: ``$VOXBENCH_DATA_DIR/<id>.h5``."""
    from voxbench.data import dataset_path

    return dataset_path(recipe.dataset_id)


def generate(
    recipe: Recipe | str | Path,
    output: str | Path | None = None,
    *,
    workers: int = 1,
    executor: str = "processes",
    scheduler: str | None = None,
    resume: bool = True,
    overwrite: bool = False,
    progress: bool = True,
    compression: str = "gzip",
) -> GenerateSummary:
    """Generate the dataset of ``recipe`` into ``output`` (default: the dataset directory).

    workers: processes building shards (``processes``: 1 builds in this process; ``dask``: the
    size of the LocalCluster started when no ``scheduler`` is given). executor: ``"processes"``
    or ``"dask"`` (needs the ``dask`` extra). scheduler: a dask.distributed scheduler address
    (``tcp://host:8786``); its workers build the shards and send them back, this process writes
    them. The result is identical for any executor and number of workers. resume: continue an
    interrupted run from its finished shards (False discards them, once this run holds the lock).
    compression: of the final file, ``"gzip"`` (level 4, readable by any HDF5 tool), ``"lzf"``
    (h5py's filter: finalizing about 3x faster, files about 10% larger) or ``"none"`` (the fastest,
    files about 19% larger than gzip: float32 point clouds barely compress); the content hash is the same.

    Raises ValueError (bad ``workers``/``executor``, ``output`` a directory), FileExistsError
    (``output`` exists without ``overwrite``), :class:`OutputInUse` (another run writes
    ``output``), :class:`MissingExtra` (``dask`` not installed), all before any work, and
    :class:`GenerationInterrupted` after SIGINT/SIGTERM (finished shards kept).
    """
    from voxbench.data import DatasetWriter

    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer of at least 1, got {workers!r}")
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {', '.join(map(repr, COMPRESSIONS))}, got {compression!r}")
    if scheduler is not None and executor != "dask":
        raise ValueError(f"a scheduler address ({scheduler!r}) needs executor='dask' (--executor dask)")
    if executor == "dask":
        _require_dask()
    if not isinstance(recipe, Recipe):
        recipe = load_recipe(recipe)
    output = Path(output) if output is not None else default_output(recipe)
    if output.is_dir():
        raise ValueError(
            f"output {output} is a directory; name the file to write, e.g. {output / (recipe.dataset.name + '.h5')}"
        )
    if output.exists() and not overwrite:
        raise FileExistsError(f"{output} exists; pass overwrite=True (--overwrite) to replace it")
    output.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with output_lock(output), ExitStack() as stack:
        # a Dask client (and its LocalCluster) before the staging file: an unreachable scheduler stages nothing
        client = stack.enter_context(dask_client(scheduler, workers)) if executor == "dask" else None
        writer = DatasetWriter(
            output,
            dataset_metadata(recipe),
            resume=resume,
            overwrite=overwrite,
            compression=None if compression == "none" else compression,
        )
        plan = shard_plan(recipe)
        _discard_stale_shards(writer, recipe, plan)
        todo = [(s, i, u) for s, i, u in plan if i not in writer.done_shards(s)]
        units = {(s, i): (u.start, u.stop) for s, i, u in todo}
        sizes = {(s, i): len(u) for s, i, u in todo}
        summary = GenerateSummary(output, recipe.dataset_id, "", shards_resumed=len(plan) - len(todo))
        bar = tqdm(total=sum(sizes.values()), unit="unit", desc=recipe.dataset.name, disable=not progress)
        state: dict = {"writing": False, "pending": None}

        def record(split: str, shard: int, unit: Unit) -> None:
            state["writing"] = True  # a signal now waits for the shard to be on disk
            try:
                writer.write_shard(
                    split, shard, unit.tasks, unit.frames, dropped=unit.dropped, units=units[(split, shard)]
                )
            finally:
                state["writing"] = False
            summary.shards_built += 1
            summary.last_shard_s = time.perf_counter() - start
            if summary.first_shard_s is None:
                summary.first_shard_s = summary.last_shard_s
            bar.update(sizes[(split, shard)])
            if state["pending"] is not None:
                state["stopping"] = True
                raise _Stop(state["pending"])

        def interrupted(stop: BaseException, when: str = "") -> GenerationInterrupted:
            signum = getattr(stop, "signal_number", int(signal.SIGINT))
            kept = sum(len(writer.done_shards(s)) for s in recipe.split_sizes)
            return GenerationInterrupted(
                f"interrupted by {signal.Signals(signum).name}{when}: {kept} of {len(plan)} shards kept in "
                f"{writer.tmp_path}",
                signum,
                output,
                writer.tmp_path,
                kept,
            )

        def complete() -> GenerationInterrupted:  # interrupted once the dataset is in place: nothing to resume
            return GenerationInterrupted(
                f"interrupted by SIGINT after writing {output}: the dataset is complete",
                int(signal.SIGINT),
                output,
                writer.tmp_path,
                len(plan),
            )

        try:
            with _stop_on_signals(state):
                try:
                    if executor == "dask":
                        _run_dask(recipe, todo, client, record)
                    elif workers == 1:
                        _run_serial(recipe, todo, record)
                    else:
                        _run_processes(recipe, todo, workers, record)
                except WorkerDied as err:
                    kept = sum(len(writer.done_shards(s)) for s in recipe.split_sizes)
                    raise WorkerDied(
                        f"{err}; {kept} of {len(plan)} shards kept in {writer.tmp_path}: run the same "
                        "command again to resume"
                    ) from None
                except (_Stop, KeyboardInterrupt) as stop:
                    raise interrupted(stop) from None
            finalizing = time.perf_counter()
            try:
                summary.content_hash = writer.finalize(require_tasks=True)  # an empty split fails, naming why
            except KeyboardInterrupt as stop:  # the staging file stays whole: the next run only finalises
                raise (interrupted(stop, " while finalising") if writer.tmp_path.exists() else complete()) from None
            summary.finalize_seconds = time.perf_counter() - finalizing
        finally:
            bar.close()
            writer.close()
    summary.seconds = time.perf_counter() - start
    from voxbench.data import open_dataset

    try:
        with open_dataset(output) as ds:
            summary.dropped = dict(ds.metadata.get("dropped", {}))
            for split in ds.splits:
                labels = ds[split].arrays(["bias_label"])["bias_label"]
                summary.tasks[split] = int(len(labels))
                summary.biased[split] = float(np.mean(labels)) if len(labels) else 0.0
    except KeyboardInterrupt:
        raise complete() from None
    return summary
