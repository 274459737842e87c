"""voxbench.pool: every call's result reaches ``on_result``; a failed, interrupted or broken run
leaves no live worker process and no thread for an exit handler to join, within a bound."""

import os
import signal
import threading
import time

import pytest

from voxbench.pool import JOIN_S, WorkerDied, Workers, run_calls

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="reads the process tree from /proc")

BOUND_S = 2 * JOIN_S  # from the failure to the end of the run
SLEEP_S = 600  # the abandoned calls: a run that waited for them would take this long


def _square(x):
    return x * x


def _fail(message):
    raise ValueError(message)


def _sleep(seconds):
    time.sleep(seconds)


def _big(n_bytes):
    return b"x" * n_bytes


def live_children() -> set[int]:
    """The live (non-zombie) processes whose parent is this one, but multiprocessing's resource tracker."""
    out = set()
    for stat in os.scandir("/proc"):
        if stat.name.isdigit():
            try:
                fields = open(f"/proc/{stat.name}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == os.getpid() and fields[0] != "Z":
                out.add(int(stat.name))
    return {p for p in out if b"resource_tracker" not in _cmdline(p)}


def _cmdline(pid: int) -> bytes:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read()
    except OSError:
        return b""


@pytest.fixture
def no_leftovers():
    """After the test: no live child process, no thread more than before."""
    threads = set(threading.enumerate())
    yield
    assert not live_children(), "a worker outlived the run"
    assert set(threading.enumerate()) <= threads, "a thread outlived the run"


def test_every_result_and_the_calls_it_hands_back_reach_on_result(no_leftovers):
    got = {}

    def on_result(key, result):
        got[key] = result
        if isinstance(key, int):
            return [(("again", key), _square, (result,))]

    run_calls([(k, _square, (k,)) for k in range(6)], 2, on_result)
    assert got == {**{k: k * k for k in range(6)}, **{("again", k): k**4 for k in range(6)}}


def test_a_call_that_raises_ends_the_run_and_its_busy_workers_within_a_bound(no_leftovers):
    calls = [("fail", _fail, ("bad input 7",))] + [(k, _sleep, (SLEEP_S,)) for k in range(3)]
    t0 = time.monotonic()
    with pytest.raises(ValueError, match="bad input 7") as err:
        run_calls(calls, 2, lambda key, result: None)
    assert time.monotonic() - t0 < SLEEP_S / 4  # the workers' start-up (torch imported) included
    assert "_fail" in str(err.value.__cause__)  # the worker's traceback


def test_a_keyboard_interrupt_from_on_result_ends_the_busy_workers_within_a_bound(no_leftovers):
    interrupted = []

    def on_result(key, result):
        interrupted.append(time.monotonic())
        raise KeyboardInterrupt

    calls = [("quick", _square, (3,))] + [(k, _sleep, (SLEEP_S,)) for k in range(3)]
    with pytest.raises(KeyboardInterrupt):
        run_calls(calls, 2, on_result)
    assert time.monotonic() - interrupted[0] < BOUND_S


def test_a_worker_killed_while_sending_its_result_raises_worker_died_not_a_wait(no_leftovers):
    # concurrent.futures' manager thread waited forever on such a result: here this
    # process holds no copy of the worker's end of the pipe, so the cut message reads as closed
    with Workers(1, _square, (0,)) as team:
        team.send(0, _big, (64 << 20,))  # far more than a pipe holds: the worker blocks sending it
        time.sleep(1.0)
        os.kill(team._procs[0].pid, signal.SIGKILL)
        t0 = time.monotonic()
        with pytest.raises(WorkerDied, match="a worker process ended"):
            team.wait()
        assert time.monotonic() - t0 < BOUND_S


def test_a_call_sent_to_a_dead_worker_raises_worker_died(no_leftovers):
    with Workers(1, _square, (0,)) as team:
        os.kill(team._procs[0].pid, signal.SIGKILL)
        team._procs[0].join(JOIN_S)
        with pytest.raises(WorkerDied):
            team.send(0, _square, (2,))
