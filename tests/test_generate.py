"""Generation: the same recipe and seed give the same content hash for any number of
workers, an interrupted run resumes to the same hash, and the CLI reports what it made."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from voxbench.data import DatasetWriter, open_dataset
from voxbench.generate import build_shard, dataset_metadata, generate, shard_plan
from voxbench.recipes import parse_recipe

GENERATORS = Path(__file__).resolve().parents[1] / "generators"


def small_uniform(train=24, val=0, test=8, shard=8, seed=1):
    text = (GENERATORS / "modelnet40-uniform-mini.toml").read_text()
    text = text.replace("train = 200", f"train = {train}").replace("val = 50", f"val = {val}")
    text = text.replace("test = 100", f"test = {test}").replace("shard_size = 50", f"shard_size = {shard}")
    text = text.replace("seed = 1", f"seed = {seed}")
    return parse_recipe(text, path="small-uniform.toml")


def test_shard_plan_covers_every_unit_once():
    recipe = small_uniform(train=20, test=7, shard=8)
    plan = shard_plan(recipe)
    assert [(s, i, len(u)) for s, i, u in plan] == [("train", 0, 8), ("train", 1, 8), ("train", 2, 4), ("test", 0, 7)]


def tiny_forest(train=5, shard=2, per_sequence=3):
    import re

    text = (GENERATORS / "forest-mini.toml").read_text()
    for key, value in (
        ("train", train),
        ("val", 0),
        ("test", 0),
        ("shard_size", shard),
        ("frames_per_sequence", per_sequence),
    ):
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
    return parse_recipe(text, path="tiny-forest.toml")


def test_scene_shards_end_where_their_sequence_ends():
    # sequences of 3 pairs, shards of 2: [0, 2) [2, 3) | [3, 5), never [2, 4) across the boundary
    plan = shard_plan(tiny_forest(train=5, shard=2, per_sequence=3))
    assert [(i, (u.start, u.stop)) for _, i, u in plan] == [(0, (0, 2)), (1, (2, 3)), (2, (3, 5))]
    # sequences a multiple of the shard size: the plan cuts every shard_size units, as before
    assert [(u.start, u.stop) for _, _, u in shard_plan(tiny_forest(train=8, shard=2, per_sequence=4))] == [
        (0, 2),
        (2, 4),
        (4, 6),
        (6, 8),
    ]


def test_a_staging_file_cut_by_the_older_plan_is_resumed_with_its_stale_shards_rebuilt(tmp_path):
    recipe = tiny_forest(train=5, shard=2, per_sequence=3)
    reference = generate(recipe, tmp_path / "ref.h5", progress=False)
    # an older voxbench cut every 2 units, across the sequences ([2, 4) spans both), recording no range
    out = tmp_path / "resumed.h5"
    writer = DatasetWriter(out, dataset_metadata(recipe))
    for shard, (lo, hi) in enumerate([(0, 2), (2, 4)]):
        unit = build_shard(recipe, "train", range(lo, hi))
        writer.write_shard("train", shard, unit.tasks, unit.frames, dropped=unit.dropped)
    writer.close()
    with pytest.warns(RuntimeWarning, match="1 staged train shards were cut otherwise than this plan"):
        summary = generate(recipe, out, progress=False)
    assert (summary.shards_resumed, summary.shards_built) == (1, 2)  # [0, 2) kept; [2, 3) and [3, 5) built
    assert summary.content_hash == reference.content_hash
    # the arrays do not depend on where the shards are cut (the hash differs only by the recipe's text)
    with (
        open_dataset(out) as a,
        open_dataset(generate(tiny_forest(shard=1), tmp_path / "s1.h5", progress=False).path) as b,
    ):
        fa, fb = a["train"].frames(), b["train"].frames()
        for key in fa:
            np.testing.assert_array_equal(fa[key], fb[key])
        ta, tb = a["train"].arrays(), b["train"].arrays()
        for key in ta:
            np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)


def test_same_hash_with_one_and_two_workers(tmp_path):
    recipe = small_uniform()
    one = generate(recipe, tmp_path / "one.h5", workers=1, progress=False)
    two = generate(recipe, tmp_path / "two.h5", workers=2, progress=False)
    assert one.content_hash == two.content_hash
    assert one.tasks == {"test": 8, "train": 24}
    other = generate(small_uniform(seed=7), tmp_path / "other.h5", progress=False)
    assert other.content_hash != one.content_hash


def test_interrupted_generation_resumes_to_the_same_hash(tmp_path):
    recipe = small_uniform()
    reference = generate(recipe, tmp_path / "ref.h5", progress=False).content_hash
    # an interrupted run: two of the four shards were written, then the process died
    out = tmp_path / "resumed.h5"
    writer = DatasetWriter(out, dataset_metadata(recipe))
    for split, shard, units in shard_plan(recipe)[:2]:
        unit = build_shard(recipe, split, units)
        writer.write_shard(split, shard, unit.tasks, unit.frames, dropped=unit.dropped)
    del writer
    assert not out.exists()  # never a half file under the final name
    summary = generate(recipe, out, progress=False)
    assert summary.shards_resumed == 2 and summary.shards_built == 2
    assert summary.content_hash == reference
    # where the run's time went: the built shards, then the finalise
    assert 0 < summary.first_shard_s <= summary.last_shard_s < summary.seconds
    assert 0 < summary.finalize_seconds < summary.seconds - summary.last_shard_s + 1e-3
    assert f"finalised in {summary.finalize_seconds:.1f} s" in summary.format()


def test_uniform_tasks_are_consistent(tmp_path):
    summary = generate(small_uniform(), tmp_path / "u.h5", progress=False)
    with open_dataset(summary.path, verify=True) as ds:
        a = ds["train"].arrays()
        np.testing.assert_allclose(a["d2d_full"], a["mean_ref"] - a["mean_new"])
        np.testing.assert_allclose(a["err_full"], a["d2d_full"] - a["t_true"])
        np.testing.assert_allclose(
            a["points_ref"].mean(axis=1) - a["points_new"].mean(axis=1), a["d2d_sampled"], atol=1e-5
        )
        # uniform sampling: the full-cloud D2D error is small next to the object's size
        assert np.sqrt(np.mean(np.sum(a["err_full"] ** 2, axis=1))) < 0.05
        assert a["L"].all()
        assert ds.metadata["dataset_id"] == "voxbench/modelnet40-uniform-mini-v2"
        assert ds.metadata["recipe"].startswith("# Experiment I")


def test_cli_generate_and_info(tmp_path):
    text = small_uniform(train=8, test=4, shard=4).text
    recipe = tmp_path / "tiny.toml"
    recipe.write_text(text)
    env = {**os.environ, "VOXBENCH_DATA_DIR": str(tmp_path / "data")}
    run = subprocess.run(
        [sys.executable, "-m", "voxbench.cli", "generate", str(recipe), "-q"], capture_output=True, text=True, env=env
    )
    assert run.returncode == 0, run.stderr
    assert "train" in run.stdout and "content hash" in run.stdout
    info = subprocess.run(
        [sys.executable, "-m", "voxbench.cli", "info", "voxbench/modelnet40-uniform-mini-v2", "--verify"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert info.returncode == 0, info.stderr
    assert "verified" in info.stdout and "8 tasks" in info.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "voxbench.cli", "generate", str(recipe).replace("tiny", "missing")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert bad.returncode == 2 and "recipe file not found" in bad.stderr
    broken = tmp_path / "broken.h5"
    broken.write_text("not hdf5")
    corrupt = subprocess.run(
        [sys.executable, "-m", "voxbench.cli", "info", str(broken)], capture_output=True, text=True, env=env
    )
    assert corrupt.returncode == 2 and "broken.h5: cannot open" in corrupt.stderr and "Traceback" not in corrupt.stderr


def test_scene_dataset_is_the_same_with_one_and_two_workers(tmp_path):
    import re

    text = (GENERATORS / "forest-mini.toml").read_text()
    for key, value in (("train", 4), ("val", 0), ("test", 0), ("shard_size", 1), ("frames_per_sequence", 2)):
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    text = text.replace("params = { length_m = 80.0 }", "params = { length_m = 60.0, width_m = 30.0 }")
    recipe = parse_recipe(text, path="tiny-forest.toml")
    one = generate(recipe, tmp_path / "one.h5", workers=1, progress=False)
    two = generate(recipe, tmp_path / "two.h5", workers=2, progress=False)
    assert one.content_hash == two.content_hash
    with open_dataset(one.path) as ds:
        frames = ds["train"].frames()
        tasks = ds["train"].arrays(["frame", "t_true", "mean_new", "bias_label"])
    assert list(frames["sequence"]) == [0, 0, 1, 1]  # two sequences of two scan pairs
    assert set(np.unique(tasks["frame"])) == {0, 1, 2, 3}
    # t_true is the true correction's displacement at each voxel's new-scan mean
    for f in range(4):
        T = frames["T_correction"][f]
        sel = tasks["frame"] == f
        m = tasks["mean_new"][sel]
        np.testing.assert_allclose(tasks["t_true"][sel], m @ T[:3, :3].T + T[:3, 3] - m, atol=1e-9)


def test_lidar_object_dataset_is_the_same_with_one_and_two_workers(tmp_path):
    import re

    text = (GENERATORS / "modelnet40-lidar-mini.toml").read_text()
    for key, value in (("train", 8), ("val", 0), ("test", 4), ("shard_size", 4)):
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    recipe = parse_recipe(text, path="tiny-lidar.toml")
    one = generate(recipe, tmp_path / "one.h5", workers=1, progress=False)
    two = generate(recipe, tmp_path / "two.h5", workers=2, progress=False)
    assert one.content_hash == two.content_hash
    with open_dataset(one.path) as ds:
        a = ds["train"].arrays(["moving_share", "overlap", "count_ref", "bias_label"])
    assert np.all(a["moving_share"] == 1.0)  # the object is the moving actor
    assert np.all((a["overlap"] >= 0) & (a["overlap"] <= 1))
    assert np.all(a["count_ref"] >= recipe.grid.min_points)


def test_shard_queue_keeps_a_worker_on_its_sequence_and_steals_from_the_end():
    import re

    from voxbench.generate import ShardQueue, shard_group

    text = (GENERATORS / "forest-mini.toml").read_text()
    for key, value in (("train", 8), ("val", 0), ("test", 0), ("shard_size", 2), ("frames_per_sequence", 4)):
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    recipe = parse_recipe(text, path="queue-forest.toml")
    plan = shard_plan(recipe)  # shards 0, 1: sequence 0; shards 2, 3: sequence 1
    assert [shard_group(recipe, s, u) for s, _, u in plan] == [("train", 0)] * 2 + [("train", 1)] * 2
    q = ShardQueue(recipe, plan)
    a, first = q.next_for(None)  # worker A starts sequence 0
    b, second = q.next_for(None)  # worker B starts the untouched sequence 1
    assert (a, first[1], b, second[1]) == (("train", 0), 0, ("train", 1), 2)
    assert q.next_for(a)[1][1] == 1  # A keeps sequence 0
    # sequence 0 done, none untouched: B's last shard is worth stealing only if building sequence
    # 1's scene costs A less than a shard's work
    assert q.next_for(a, switch_cost=lambda: 1.0) == (None, None) and len(q) == 1
    assert q.next_for(a, switch_cost=lambda: 0.5)[1][1] == 3  # A steals B's last shard
    assert q.next_for(b) == (None, None) and len(q) == 0
    objects = ShardQueue(small_uniform(), shard_plan(small_uniform()))  # no sequences: plan order
    assert [objects.next_for(None)[1][1] for _ in range(len(objects))] == [0, 1, 2, 0]


def test_switch_cost_by_hand():
    from voxbench.generate import SwitchCost

    cost = SwitchCost()
    assert cost.shards() == 0.0  # nothing measured: steal freely
    # worker 0: two shards submitted at 0; the first pays the start (5 s), the second runs 5 -> 6
    cost.done(0, "a", 0.0, 5.0)
    assert cost.shards() == 0.0  # no steady shard yet
    cost.done(0, "a", 0.0, 6.0)
    cost.done(0, "a", 5.5, 7.0)  # submitted while the previous one ran: 6 -> 7
    cost.done(0, "a", 9.0, 10.0)  # submitted after an idle spell: 9 -> 10
    assert cost.shards() == pytest.approx((5 - 1) / 1)
    # worker 1 changes group: 3 s for a 1 s shard; median switching (3 + 5) / 2 = 4 s
    cost.done(1, "b", 0.0, 3.0)
    assert cost.shards() == pytest.approx((4 - 1) / 1)


@pytest.mark.parametrize("compression, filters", [("lzf", {"lzf"}), ("none", {None})])
def test_other_compressions_give_the_same_content_hash(tmp_path, compression, filters):
    recipe = small_uniform(train=8, test=0, shard=4)
    gz = generate(recipe, tmp_path / "gz.h5", progress=False)
    other = generate(recipe, tmp_path / f"{compression}.h5", progress=False, compression=compression)
    assert gz.content_hash == other.content_hash
    with open_dataset(other.path, verify=True) as ds:
        import h5py

        with h5py.File(other.path, "r") as f:
            assert {d.compression for d in _datasets(f)} == filters
        assert len(ds["train"].arrays(["bias_label"])["bias_label"]) == 8
    with pytest.raises(ValueError, match="compression must be one of 'gzip', 'lzf', 'none', got 'zstd'"):
        generate(recipe, tmp_path / "z.h5", progress=False, compression="zstd")


def _datasets(group):
    import h5py

    for item in group.values():
        if isinstance(item, h5py.Dataset):
            if item.chunks is not None:
                yield item
        else:
            yield from _datasets(item)
