"""Generation under signals and misuse: workers die with their parent, SIGINT/SIGTERM keep the
finished shards and say how to resume, one run at a time per output, bad options refused before
any work. Each test runs ``voxbench generate`` as a subprocess on a small modelnet40-lidar recipe."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from voxbench.data import DatasetWriter
from voxbench.generate import OutputInUse, dataset_metadata, generate, output_lock
from voxbench.recipes import parse_recipe

GENERATORS = Path(__file__).resolve().parents[1] / "generators"
ROOT = Path(__file__).resolve().parents[1]
N_SHARDS = 40

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")


# 10-task shards: object tasks take ~8 ms, so a run lasts a few seconds and a signal finds it mid-run
def lidar_recipe(tmp_path: Path, train: int = 10 * N_SHARDS, shard: int = 10) -> Path:
    text = (GENERATORS / "modelnet40-lidar-mini.toml").read_text()
    for key, value in (("train", train), ("val", 0), ("test", 0), ("shard_size", shard)):
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    path = tmp_path / "lidar.toml"
    path.write_text(text)
    return path


def descendants(pid: int) -> set[int]:
    """Every live (non-zombie) process below ``pid``, from /proc."""
    parent = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parent[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - found
        found |= frontier
    return found


def alive(pids: set[int]) -> set[int]:
    out = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.add(p)
    return out


EXIT_S = 30.0  # from a signal to the run's exit
STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def end_the_runs():
    """Whatever a test asserts, its runs end with it: each (in a session of its own) is killed with its
    process group, workers included, and reaped within a bound (a hung run once outlived its test)."""
    yield
    while STARTED:
        proc = STARTED.pop()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)


def start(recipe: Path, out: Path, *extra: str, code: str | None = None) -> tuple[subprocess.Popen, Path]:
    """Run ``voxbench generate`` (after ``code``, if given) in a session of its own -> (process, its stderr log)."""
    log = out.with_suffix(".log")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    argv = ["generate", str(recipe), "-o", str(out), *extra]
    # Ctrl-C as in a terminal: a parent run as a background job (`cmd &` in a script) hands its children SIGINT
    # ignored, and Python then installs no KeyboardInterrupt handler of its own
    terminal = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)"
    run = ["-c", f"{terminal}\n{code or ''}\nfrom voxbench.cli import main; raise SystemExit(main())"]
    with log.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, *run, *argv],
            stdout=subprocess.DEVNULL,
            stderr=err,
            env=env,
            cwd=ROOT,
            start_new_session=True,
        )
    STARTED.append(proc)
    return proc, log


def exit_code(proc: subprocess.Popen, log: Path, timeout_s: float = EXIT_S) -> int:
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"the run did not exit within {timeout_s} s: {log.read_text()}") from None


def wait_for_progress(proc: subprocess.Popen, log: Path, units: int, timeout_s: float = 60.0) -> set[int]:
    """Wait until the progress bar shows ``units`` built units; -> the run's worker processes then."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        done = [int(m) for m in re.findall(r"(\d+)/\d+ \[", log.read_text())]
        if done and done[-1] >= units:
            return descendants(proc.pid)
        time.sleep(0.05)
    raise AssertionError(f"no progress to {units} units in {timeout_s} s: {log.read_text()}")


def wait_gone(pids: set[int], timeout_s: float = 10.0) -> set[int]:
    deadline = time.monotonic() + timeout_s
    while alive(pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return alive(pids)


def messages(log: Path) -> list[str]:
    """The stderr lines that are not the progress bar's."""
    parts = re.split(r"[\r\n]", log.read_text())
    return [p for p in parts if p.strip() and not re.search(r"\d+/\d+ \[", p)]


@pytest.mark.parametrize("sig, name", [(signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")])
def test_a_signal_keeps_the_finished_shards_ends_the_workers_and_says_how_to_resume(tmp_path, sig, name):
    recipe, out = lidar_recipe(tmp_path), tmp_path / "out.h5"
    proc, log = start(recipe, out, "--workers", "2")
    workers = wait_for_progress(proc, log, 20)  # two shards
    assert len(workers) >= 2
    os.kill(proc.pid, sig)
    t0 = time.monotonic()
    rc = exit_code(proc, log)
    stopped_s = time.monotonic() - t0
    assert rc == 128 + sig, log.read_text()
    assert not wait_gone(workers), "workers outlived their parent"
    lines = messages(log)
    assert "Traceback" not in log.read_text()
    assert len(lines) == 1, lines
    m = re.fullmatch(
        rf"voxbench generate: interrupted by {name}: (\d+) of {N_SHARDS} shards kept in (.+); "
        r"to resume, run: voxbench generate (.+)",
        lines[0],
    )
    assert m, lines[0]
    kept = int(m.group(1))
    assert Path(m.group(2)) == out.with_name("out.h5.tmp") and f"-o {out}" in m.group(3)
    # the pending shards were cancelled, not built and thrown away
    assert 2 <= kept < N_SHARDS and stopped_s < 10
    assert not out.exists() and not out.with_name("out.h5.lock").exists()
    recipe_obj = parse_recipe(recipe.read_text(), path=str(recipe))
    writer = DatasetWriter(out, dataset_metadata(recipe_obj))
    assert len(writer.done_shards("train")) == kept
    writer.close()


def test_kill_9_of_the_parent_ends_its_workers_and_leaves_a_resumable_run(tmp_path):
    recipe, out = lidar_recipe(tmp_path, train=600, shard=40), tmp_path / "out.h5"  # 15 shards
    proc, log = start(recipe, out, "--workers", "2", "-q")
    deadline = time.monotonic() + 60
    while len(descendants(proc.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    workers = descendants(proc.pid)
    assert len(workers) >= 2
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert not wait_gone(workers), "workers outlived their parent (kill -9)"
    # the dead run's lock does not block the next one, which resumes and finishes
    summary = generate(parse_recipe(recipe.read_text(), path=str(recipe)), out, progress=False)
    assert summary.shards_built + summary.shards_resumed == 15 and summary.tasks["train"] >= 1


def test_a_second_run_into_the_same_output_is_refused_and_its_no_resume_deletes_nothing(tmp_path):
    recipe, out = lidar_recipe(tmp_path, train=8, shard=4), tmp_path / "out.h5"
    staging = out.with_name("out.h5.tmp")
    with output_lock(out):  # a first run holds the output
        staging.write_bytes(b"the first run's staging file")
        for extra in ((), ("--no-resume",)):
            proc, log = start(recipe, out, "-q", *extra)
            assert exit_code(proc, log, 60) == 2
            text = log.read_text()
            assert "Traceback" not in text
            assert re.search(
                rf"error: {re.escape(str(out))} is being generated by another run \(pid {os.getpid()}", text
            ), text
            assert staging.read_bytes() == b"the first run's staging file"
        with pytest.raises(OutputInUse, match="another run"):
            generate(parse_recipe(recipe.read_text(), path=str(recipe)), out, resume=False, progress=False)
    assert staging.exists()


def test_an_output_directory_and_a_negative_worker_count_are_refused_before_any_work(tmp_path):
    recipe = lidar_recipe(tmp_path, train=8, shard=4)
    folder = tmp_path / "folder"
    folder.mkdir()
    for args, expected in (
        ((str(recipe), "-o", str(folder), "--overwrite"), f"output {folder} is a directory"),
        ((str(recipe), "-o", str(tmp_path / "x.h5"), "--workers", "-3"), "must be at least 1, got -3"),
        ((str(recipe), "-o", str(tmp_path / "x.h5"), "--workers", "0"), "must be at least 1, got 0"),
    ):
        run = subprocess.run(
            [sys.executable, "-m", "voxbench.cli", "generate", *args],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
            cwd=ROOT,
            timeout=60,
        )
        assert run.returncode == 2 and expected in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder", "lidar.toml"]  # nothing staged
    assert list(folder.iterdir()) == []
    rec = parse_recipe(recipe.read_text(), path=str(recipe))
    for bad in (-3, 0, 1.5, True):
        with pytest.raises(ValueError, match="workers must be an integer of at least 1"):
            generate(rec, tmp_path / "y.h5", workers=bad, progress=False)
    with pytest.raises(ValueError, match="executor must be one of processes, dask"):
        generate(rec, tmp_path / "y.h5", executor="ray", progress=False)


def test_a_worker_killed_mid_run_ends_the_run_with_one_message_and_keeps_the_finished_shards(tmp_path):
    recipe, out = lidar_recipe(tmp_path), tmp_path / "out.h5"
    proc, log = start(recipe, out, "--workers", "2")
    workers = wait_for_progress(proc, log, 20)  # two shards
    victim = max(p for p in workers if "spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace"))
    os.kill(victim, signal.SIGKILL)
    assert exit_code(proc, log) == 2
    assert not wait_gone(workers), "workers outlived the run"
    text = log.read_text()
    assert "Traceback" not in text
    lines = messages(log)
    assert len(lines) == 1 and re.fullmatch(
        r"voxbench generate: error: a worker process ended while building a shard "
        r"\(killed, or out of memory\?\); \d+ of 40 shards kept in .*out\.h5\.tmp: "
        r"run the same command again to resume",
        lines[0],
    ), lines


def test_a_worker_dying_between_shards_is_reported_when_the_next_shard_is_submitted(tmp_path):
    # The pool is found broken by submit() rather than by a result when its worker dies after
    # handing a shard back: both paths must end in WorkerDied (CI once saw a raw BrokenProcessPool).
    import multiprocessing as mp

    from voxbench.generate.executors import WorkerDied, _run_processes

    rec = parse_recipe(lidar_recipe(tmp_path, train=80).read_text(), path="lidar.toml")
    todo = [("train", k, range(10 * k, 10 * k + 10)) for k in range(8)]  # more than the 4 first submitted
    received = []

    def record(split, shard, unit):
        received.append(shard)
        for child in mp.active_children():
            child.kill()
            child.join(timeout=10)
        time.sleep(0.5)  # let the pools' manager threads see their workers gone

    with pytest.raises(WorkerDied, match="a worker process ended while building a shard"):
        _run_processes(rec, todo, 2, record)
    # the shard that triggered the kill, and at most one other that had finished before it
    assert 1 <= len(received) <= 2 and set(received) <= set(range(8))
    assert not [c for c in mp.active_children() if c.is_alive()]


def test_an_interrupted_pool_leaves_no_worker_and_no_thread_for_an_exit_handler_to_join(tmp_path):
    # concurrent.futures joined its manager threads at exit, without a bound: one waiting on a
    # worker killed while sending its shard hung the exit for good
    import multiprocessing as mp
    import threading

    from voxbench.generate.executors import _run_processes

    rec = parse_recipe(lidar_recipe(tmp_path, train=80).read_text(), path="lidar.toml")
    todo = [("train", k, range(10 * k, 10 * k + 10)) for k in range(8)]
    threads = set(threading.enumerate())

    def record(split, shard, unit):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run_processes(rec, todo, 2, record)
    assert not [c for c in mp.active_children() if c.is_alive()]
    assert set(threading.enumerate()) <= threads


INTERRUPT = "import os, signal, time\ndef interrupt(*args, **kwargs):\n    os.kill(os.getpid(), signal.SIGINT)\n    time.sleep(30)\n"


@pytest.mark.parametrize(
    "hook, said",
    [
        (
            "import voxbench.data.writer\nvoxbench.data.writer.consolidate_shards = interrupt",
            r"interrupted by SIGINT while finalising: 4 of 4 shards kept in .*out\.h5\.tmp; to resume, run: .+",
        ),
        (
            "import voxbench.data\nvoxbench.data.open_dataset = interrupt",
            r"interrupted by SIGINT after writing .*out\.h5: the dataset is complete",
        ),
    ],
    ids=["finalising", "summarising"],
)
def test_a_sigint_once_every_shard_is_built_says_what_was_kept(tmp_path, hook, said):
    recipe, out = lidar_recipe(tmp_path, train=40), tmp_path / "out.h5"  # 4 shards
    proc, log = start(recipe, out, "-q", code=INTERRUPT + hook)
    assert exit_code(proc, log, 120) == 130, log.read_text()
    lines = messages(log)
    assert len(lines) == 1 and re.fullmatch(f"voxbench generate: {said}", lines[0]), lines
    assert not out.with_name("out.h5.finalizing").exists()
    if "finalising" in said:  # the next run only finalises
        summary = generate(parse_recipe(recipe.read_text(), path=str(recipe)), out, progress=False)
        assert (summary.shards_resumed, summary.shards_built) == (4, 0)
    else:
        assert out.exists() and not out.with_name("out.h5.tmp").exists()
