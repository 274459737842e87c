"""Table II on a dask.distributed LocalCluster (voxbench.dask_calls): the same rows as on two local processes, for the
test pairs, the odometry and the tuning candidates, and through ``run_leaderboard(executor="dask")``."""

import pandas as pd
import pytest

pytest.importorskip("dask.distributed")

from voxbench.scan.filters import standard_filters  # noqa: E402
from voxbench.scan.table import run_scan_tables  # noqa: E402

# everything but the times, which depend on where a row ran
SAME = ["dataset", "frame", "method", "kind", "forward_m", "lateral_m", "vertical_m", "rotation_rad", "n_voxels"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from tiny_forest import generate_tiny_forest

    return generate_tiny_forest(
        tmp_path_factory.mktemp("dask-table"), train=0, val=2, test=2, shard_size=1, frames_per_sequence=2
    )


@pytest.fixture(scope="module")
def client():
    from voxbench.generate.executors import dask_client

    with dask_client(None, 2) as c:
        yield c


@pytest.fixture(autouse=True)
def no_cache(monkeypatch):
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", "")  # every row computed where it runs, none read back


def _tables(tiny, split="test"):
    recipe, path = tiny
    filters = standard_filters(None, early_iterations=(2,))
    peers = ("small_gicp-gicp", "kiss-icp-odometry")
    return [dict(recipe=recipe, split=split, filters=filters, peers=peers, dataset=path, floor=True)]


def test_the_rows_on_a_local_cluster_are_those_of_two_processes(tiny, client):
    (local,) = run_scan_tables(_tables(tiny), workers=2, progress=False)
    (on_dask,) = run_scan_tables(_tables(tiny), client=client, progress=False)
    assert len(local) == len(on_dask) > 0 and (on_dask["kind"] == "odometry").any()
    pd.testing.assert_frame_equal(local[SAME], on_dask[SAME])
    assert on_dask.attrs["poses"].keys() == local.attrs["poses"].keys()


def test_tuning_candidates_on_the_cluster_choose_as_locally(tiny, client, tmp_path):
    from voxbench.leaderboard.table_ii import tune_scenes
    from voxbench.scan.tuning import load_protocol

    recipe, path = tiny
    protocol = load_protocol()
    specs = [(recipe, path, None, "", False)]
    local = tune_scenes(specs, tmp_path / "a", workers=2, progress=False, protocol=protocol)
    on_dask = tune_scenes(specs, tmp_path / "b", progress=False, protocol=protocol, client=client)
    name = recipe.dataset.name
    assert local[name].chosen == on_dask[name].chosen
    scores = ["row", "candidate", protocol.criterion]
    pd.testing.assert_frame_equal(local[name].scores[scores], on_dask[name].scores[scores])


def test_a_call_that_fails_on_the_cluster_is_raised_here(tiny, client):
    from voxbench.dask_calls import run_calls_dask

    def boom(x):
        raise RuntimeError(f"no {x}")

    with pytest.raises(RuntimeError, match="no coffee"):
        run_calls_dask([("k", boom, ("coffee",))], client, lambda key, result: None)
