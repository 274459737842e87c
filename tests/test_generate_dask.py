"""The Dask executor: the same shards as tasks of a dask.distributed cluster give the same content
hash as one process, a worker killed mid-shard changes nothing, and without the extra the
executor names it."""

import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from voxbench.generate import MissingExtra, generate
from voxbench.recipes import parse_recipe

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


def tiny(name: str, **sizes) -> object:
    text = (GENERATORS / f"{name}.toml").read_text()
    for key, value in sizes.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    return parse_recipe(text, path=f"tiny-{name}.toml")


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


def test_dask_gives_the_content_hash_of_one_process(tmp_path, cluster):
    lidar = tiny("modelnet40-lidar-mini", train=8, val=0, test=4, shard_size=4)
    one = generate(lidar, tmp_path / "one.h5", workers=1, progress=False)
    on_dask = generate(
        lidar, tmp_path / "dask.h5", executor="dask", scheduler=cluster.scheduler_address, progress=False
    )
    assert on_dask.content_hash == one.content_hash and on_dask.shards_built == 3
    # a scene recipe: shards of one sequence go to one worker, any order of arrival
    forest = tiny("forest-mini", train=4, val=0, test=0, shard_size=1, frames_per_sequence=2)
    one = generate(forest, tmp_path / "f1.h5", workers=1, progress=False)
    on_dask = generate(forest, tmp_path / "fd.h5", executor="dask", scheduler=cluster.scheduler_address, progress=False)
    assert on_dask.content_hash == one.content_hash


def test_a_worker_killed_mid_shard_is_retried_and_changes_nothing(tmp_path, cluster):
    from distributed import Client

    # shards of ~1 s (object tasks take ~8 ms each): long enough for the monitor to catch one in flight
    recipe = tiny("modelnet40-lidar-mini", train=400, val=0, test=0, shard_size=100)
    reference = generate(recipe, tmp_path / "one.h5", workers=1, progress=False).content_hash
    killed: list = []

    def kill_a_busy_worker() -> None:
        with Client(cluster.scheduler_address) as client:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not killed:
                busy = {
                    a: keys
                    for a, keys in client.processing().items()
                    if any(str(k).startswith("voxbench-shard-") for k in keys)
                }
                if busy:
                    address = sorted(busy)[0]
                    pid = client.run(os.getpid, workers=[address])[address]
                    time.sleep(0.2)  # the worker is inside the shard (its first build imports the simulator)
                    still = client.processing().get(address, ())
                    if any(str(k).startswith("voxbench-shard-") for k in still):
                        os.kill(pid, signal.SIGKILL)
                        killed.append((address, pid))
                time.sleep(0.02)

    monitor = threading.Thread(target=kill_a_busy_worker)
    monitor.start()
    summary = generate(
        recipe, tmp_path / "dask.h5", executor="dask", scheduler=cluster.scheduler_address, progress=False
    )
    monitor.join()
    assert killed, "no worker was caught inside a shard"
    assert summary.content_hash == reference and summary.shards_built == 4


def test_the_dask_executor_without_the_extra_names_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask", None)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    recipe = tiny("modelnet40-lidar-mini", train=4, val=0, test=0, shard_size=4)
    with pytest.raises(MissingExtra, match=r"optional extra 'dask'.*pip install 'voxbench\[dask\]'"):
        generate(recipe, tmp_path / "x.h5", executor="dask", progress=False)
    assert list(tmp_path.iterdir()) == []  # refused before any work
    with pytest.raises(ValueError, match="needs executor='dask'"):
        generate(recipe, tmp_path / "x.h5", scheduler="tcp://127.0.0.1:8786", progress=False)


def test_a_scheduler_that_does_not_answer_is_a_named_error(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import socket

    from voxbench.generate import executors as gen

    monkeypatch.setattr(gen, "DASK_CONNECT_TIMEOUT_S", 2)
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    recipe = tiny("modelnet40-lidar-mini", train=4, val=0, test=0, shard_size=4)
    with pytest.raises(ValueError, match=rf"--scheduler tcp://127.0.0.1:{port}: no dask scheduler answered within 2 s"):
        generate(recipe, tmp_path / "x.h5", executor="dask", scheduler=f"tcp://127.0.0.1:{port}", progress=False)
    assert list(tmp_path.iterdir()) == []  # nothing staged
