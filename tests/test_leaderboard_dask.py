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


def boom(x):
    raise RuntimeError(f"no {x}")


def test_a_call_that_fails_on_the_cluster_is_raised_here(tiny, client):
    from voxbench.dask_calls import run_calls_dask

    with pytest.raises(RuntimeError, match="no coffee"):
        run_calls_dask([("k", boom, ("coffee",))], client, lambda key, result: None)


def test_the_quick_leaderboard_on_a_local_cluster_gives_the_rows_of_two_processes(tmp_path, monkeypatch):
    import re
    from pathlib import Path

    from voxbench.leaderboard import run_leaderboard

    generators = Path(__file__).resolve().parents[1] / "generators"
    for name, sizes in (
        ("forest-mini", dict(train=2, val=2, test=2, shard_size=1, frames_per_sequence=2)),
        ("control-static-mini", dict(test=2, shard_size=1, frames_per_sequence=2)),
    ):
        text = (generators / f"{name}.toml").read_text()
        for key, value in sizes.items():
            text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
        (tmp_path / f"{name}.toml").write_text(text.replace("length_m = 120.0,", "length_m = 60.0,"))
    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))
    frames = {}
    for executor in ("processes", "dask"):
        out = tmp_path / executor
        run_leaderboard(
            quick=True, out=out, recipe_dir=tmp_path, progress=False, datasets=("forest",), workers=2, executor=executor
        )
        frames[executor] = pd.read_csv(out / "scan_table.csv")
        assert "--executor dask" in (out / "README.md").read_text() or executor == "processes"
    assert len(frames["dask"]) > 20
    pd.testing.assert_frame_equal(frames["processes"][SAME], frames["dask"][SAME])
