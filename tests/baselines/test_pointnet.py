"""Tests of baselines/pointnet: the network, its fused inference form, training, save and load."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

from _baseline_data import compact_rms, shadowed_dataset
from voxbench.estimators import TaskBatch, baseline_module, check_estimator, check_tasks, load, predict_split
from voxbench.training import train

pn = baseline_module("baselines/pointnet")


@pytest.fixture(autouse=True)
def _quiet_untrained():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*untrained")
        yield


def test_both_configurations_pass_the_contract_and_have_the_paper_widths():
    small, paper = load("baselines/pointnet"), load("baselines/pointnet", variant="paper")
    assert (small.name, small.network_config.point_layers, small.network_config.head_layers) == (
        "pointnet-small",
        (64, 64, 64),
        (512, 256, 64),
    )
    assert (
        paper.network_config.point_layers,
        paper.network_config.head_layers,
        paper.network_config.output_scale_m,
    ) == ((256, 256, 512, 1024), (1024, 1024, 512, 512, 256), 5.0)
    check_estimator(small)
    check_estimator(paper)


def test_fused_inference_equals_the_module_and_refines_twice():
    est = load("baselines/pointnet", batch_norm=True, input_frame="voxel")  # predict's input is the module's
    # give BatchNorm non-trivial statistics so that folding it is tested
    with torch.no_grad():
        for bn in est.net.point_norm:
            bn.running_mean.uniform_(-0.5, 0.5)
            bn.running_var.uniform_(0.5, 2.0)
            bn.weight.uniform_(0.5, 1.5)
            bn.bias.uniform_(-0.2, 0.2)
    est._fused = None
    t = check_tasks(0)
    ref, new = torch.from_numpy(t["points_ref"]), torch.from_numpy(t["points_new"])
    net = est.net.eval()
    with torch.no_grad():
        t1 = net.regress(net.encode(ref), net.encode(new))
        t2 = net.regress(net.encode(ref), net.encode(new + t1[:, None, :]))  # the estimate applied to the new scan
        assert torch.allclose(net(ref, new), t1 + t2, atol=1e-6)
        assert float((t1.abs()).max()) <= 5.0  # 5 tanh
    got = est.predict(TaskBatch.from_arrays(t)).translation
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, (t1 + t2).numpy(), atol=2e-5)


def test_initial_weights_depend_only_on_the_seed_and_leave_the_global_rng_alone():
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a = pn.build_network(pn.NetworkConfig(), seed=7)
    after = torch.rand(1)
    b = pn.build_network(pn.NetworkConfig(), seed=7)
    assert torch.equal(before, after)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


def test_small_pointnet_trained_for_seconds_beats_d2d_on_shadowed_objects(tmp_path):
    ds = shadowed_dataset(tmp_path / "shadowed.h5", n_train=1500, n_val=200, n_test=400, seed=1)
    est = load("baselines/pointnet", weights=None)
    card = est.fit(
        ds["train"], seed=0, val=ds["val"], epochs=6, batch_size=64, learning_rates=[3e-3], patience=0, progress=False
    )
    test = ds["test"].arrays(["t_true", "U", "L", "d2d_full"])
    net = compact_rms(predict_split(est, ds["test"]).translation, test)
    d2d = compact_rms(test["d2d_full"], test)
    prior = compact_rms(np.broadcast_to(ds["train"].arrays(["t_true"])["t_true"].mean(0), test["t_true"].shape), test)
    assert net < 0.8 * d2d, (net, d2d)
    assert net < 0.5 * prior, (net, prior)
    assert card["epochs_run"] == 6 and card["val_tasks"] == 200 and card["train_tasks"] == 1500
    assert card["dataset_id"] == "voxbench/estimator-test-v1" and len(card["content_hash"]) == 64
    assert card["val_mae_compact_m"] == min(h["val_mae_compact_m"] for h in card["history"])


def test_fit_is_deterministic_for_a_seed(tmp_path):
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=120, n_val=30, n_test=10, seed=2)
    runs = []
    for _ in range(2):
        est = load("baselines/pointnet", weights=None)
        est.fit(ds["train"], seed=3, val=ds["val"], epochs=2, batch_size=32, progress=False)
        runs.append(est.predict(ds["test"].batch()).translation)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_train_saves_a_checkpoint_and_card_that_load_back_identically(tmp_path):
    ds = shadowed_dataset(tmp_path / "d.h5", n_train=150, n_val=30, n_test=20, seed=4)
    card = train("baselines/pointnet", tmp_path / "d.h5", seed=1, epochs=2, out=tmp_path / "ckpt", progress=False)
    weights = tmp_path / "ckpt" / "weights-small.pt"
    assert weights.is_file() and card["files"] == [str(weights), str(tmp_path / "ckpt" / "card-small.json")]
    saved = json.loads((tmp_path / "ckpt" / "card-small.json").read_text())
    for key in ("dataset_id", "content_hash", "seed", "epochs_run", "wall_time_s", "val_mae_compact_m"):
        assert saved[key] == card[key], key
    assert saved["content_hash"] == ds.content_hash and saved["seed"] == 1
    torch.load(weights, weights_only=True)  # a plain state_dict
    again = load("baselines/pointnet", weights=str(weights))
    assert again.trained and again.card["content_hash"] == ds.content_hash
    # the trained estimator the CLI would have kept, rebuilt from the folder, predicts identically
    first = load("baselines/pointnet", weights=None)
    first.load_weights(weights)
    batch = ds["test"].batch()
    np.testing.assert_array_equal(again.predict(batch).translation, first.predict(batch).translation)


def test_bad_weights_and_variants_are_named(tmp_path):
    bad = tmp_path / "weights-small.pt"
    torch.save({"nonsense": torch.zeros(1)}, bad)
    with pytest.raises(Exception, match=r"pointnet-small: cannot load weights .*weights-small.pt"):
        load("baselines/pointnet", weights=str(bad))
    with pytest.raises(Exception, match="pointnet: unknown variant 'huge'"):
        load("baselines/pointnet", variant="huge")


def test_untrained_network_warns_once():
    est = load("baselines/pointnet", weights=None)
    batch = TaskBatch.from_arrays(check_tasks(0))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est.predict(batch)
        est.predict(batch)
    assert sum("untrained" in str(w.message) for w in caught) == 1


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_inference_matches_cpu():
    cpu = load("baselines/pointnet", inference={"device": "cpu"})
    gpu = load("baselines/pointnet", inference={"device": "cuda"})
    batch = TaskBatch.from_arrays(check_tasks(0))
    np.testing.assert_allclose(gpu.predict(batch).translation, cpu.predict(batch).translation, atol=1e-4)


def test_bfloat16_inference_is_close_to_float32_and_keeps_the_contract():
    f32 = load("baselines/pointnet", variant="paper")
    b16 = load("baselines/pointnet", variant="paper", inference={"precision": "bfloat16"})
    batch = TaskBatch.from_arrays(check_tasks(0))
    diff = np.abs(b16.predict(batch).translation - f32.predict(batch).translation).max()
    assert diff < 0.02  # m; a few mm typically
    check_estimator(b16)
    with pytest.raises(Exception, match="InferenceConfig.precision"):
        load("baselines/pointnet", inference={"precision": "float8"})


# --------------------------------------------------------------------------------------
# the checkpoint picked by dataset
# --------------------------------------------------------------------------------------


def _checkpoint(folder, dataset_id: str, content_hash: str, seed: int):
    """A saved network (initial weights from ``seed``) whose card names the dataset; returns its state_dict."""
    est = load("baselines/pointnet", weights=None)
    est.net = pn.build_network(est.network_config, seed)
    est.save(folder, card={"dataset_id": dataset_id, "content_hash": content_hash})
    return est.net.state_dict()


def test_loading_for_a_dataset_picks_the_checkpoint_whose_card_names_its_id_and_hash(tmp_path):
    from voxbench.estimators import DatasetIdentity

    ds = shadowed_dataset(tmp_path / "d.h5", n_train=8, n_val=4, n_test=6, seed=9)
    me = DatasetIdentity.of(ds)
    ckpt = tmp_path / "ckpt"
    _checkpoint(ckpt / "other", "voxbench/other-v1", me.content_hash, seed=1)  # another id, same hash
    _checkpoint(ckpt / "stale", me.dataset_id, "0" * 64, seed=2)  # same id, another hash: not an obstacle
    want = _checkpoint(ckpt / "match", me.dataset_id, me.content_hash, seed=3)
    for dataset in (ds, (me.dataset_id, me.content_hash), me):
        est = load("baselines/pointnet", dataset=dataset, checkpoint_dirs=[str(ckpt)])
        assert est.trained and est.checkpoint == ckpt / "match" / "card-small.json"
        assert est.card["content_hash"] == me.content_hash
        assert all(torch.equal(a, b) for a, b in zip(est.net.state_dict().values(), want.values()))
    batch = ds["test"].batch()
    hybrid = load("baselines/hybrid_filter", dataset=ds, checkpoint_dirs=[str(ckpt)])
    assert hybrid.trained and hybrid.pointnet.checkpoint == ckpt / "match" / "card-small.json"
    np.testing.assert_array_equal(hybrid.predict(batch).translation, est.predict(batch).translation)


def test_a_checkpoint_of_another_content_hash_is_refused_naming_both_hashes_and_the_train_command(tmp_path):
    from voxbench.estimators import CheckpointMismatch

    ds = shadowed_dataset(tmp_path / "d.h5", n_train=8, n_val=4, n_test=6, seed=9)
    ckpt = tmp_path / "ckpt"
    _checkpoint(ckpt / "estimator-test", ds.metadata["dataset_id"], "ab" * 32, seed=2)
    command = f"voxbench train baselines/pointnet --data voxbench/estimator-test-v1 --out {ckpt / 'estimator-test'}"
    for spec in ("baselines/pointnet", "baselines/hybrid_filter"):
        with pytest.raises(CheckpointMismatch) as info:
            load(spec, dataset=ds, checkpoint_dirs=[str(ckpt)])
        message = str(info.value)
        assert ds.content_hash[:16] in message and "abababababababab" in message
        assert command in message and info.value.train_command == command
        assert info.value.cards == (ckpt / "estimator-test" / "card-small.json",)


def test_no_checkpoint_for_the_dataset_is_refused_unless_untrained_weights_are_allowed(tmp_path):
    from voxbench.estimators import CheckpointNotFound, CheckpointMismatch

    ds = shadowed_dataset(tmp_path / "d.h5", n_train=8, n_val=4, n_test=6, seed=9)
    ckpt = tmp_path / "ckpt"
    _checkpoint(ckpt / "other", "voxbench/other-v3", ds.content_hash, seed=1)
    with pytest.raises(
        CheckpointNotFound,
        match=r"no checkpoint trained on voxbench/estimator-test-v1 .*"
        r"cards found for: voxbench/other-v3\)",
    ) as info:
        load("baselines/pointnet", dataset=ds, checkpoint_dirs=[str(ckpt)])
    assert not isinstance(info.value, CheckpointMismatch)
    assert info.value.train_command.endswith(f"--data voxbench/estimator-test-v1 --out {ckpt / 'estimator-test'}")
    est = load("baselines/pointnet", dataset=ds, checkpoint_dirs=[str(ckpt)], allow_untrained=True)
    assert not est.trained and est.checkpoint is None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est.predict(ds["test"].batch())
    assert any(info.value.train_command in str(w.message) for w in caught)
    # the default folders hold no checkpoint for this dataset either; the command writes under weights/
    with pytest.raises(CheckpointNotFound, match="--out baselines/pointnet/weights/estimator-test"):
        load("baselines/pointnet", dataset=ds)


def test_every_committed_checkpoint_is_found_by_the_dataset_its_card_names():
    import glob

    from voxbench.estimators import DatasetIdentity

    cards = sorted(glob.glob(str(pn.FOLDER / "weights" / "*" / "card-small.json")))
    if not cards:
        pytest.skip("no committed checkpoints")
    for card in cards:
        identity = DatasetIdentity.of(json.loads(open(card).read()))
        est = load("baselines/pointnet", dataset=identity)
        assert est.trained and str(est.checkpoint) == card


def test_sensor_aligned_frame_turns_with_the_scene_and_a_checkpoint_keeps_its_frame(tmp_path):
    """A task turned about the sensor's vertical axis gets the turned estimate (the network sees it
    in the same sensor-aligned frame); in the voxel frame it does not. The card's frame wins on load."""
    from scipy.spatial.transform import Rotation

    ds = shadowed_dataset(tmp_path / "d.h5", n_train=60, n_val=20, n_test=8, seed=5)
    batch = ds["test"].batch()
    Q = Rotation.from_euler("z", 0.7).as_matrix()
    arrays = ds["test"].arrays()
    turned = dict(arrays)
    for k in ("points_ref", "points_new"):
        turned[k] = (arrays[k] @ Q.T).astype(np.float32)
    for k in ("mean_ref", "mean_new", "d2d_full", "d2d_sampled", "center"):
        turned[k] = arrays[k] @ Q.T
    turned_batch = TaskBatch.from_arrays(turned)
    aligned = load("baselines/pointnet", weights=None, input_frame="sensor-aligned")
    voxel = load("baselines/pointnet", weights=None, input_frame="voxel")
    a0, a1 = aligned.predict(batch).translation, aligned.predict(turned_batch).translation
    v0, v1 = voxel.predict(batch).translation, voxel.predict(turned_batch).translation
    np.testing.assert_allclose(a1, a0 @ Q.T, atol=1e-5)
    assert np.abs(v1 - v0 @ Q.T).max() > 1e-3
    # trained in the sensor-aligned frame, loaded by a configuration that says "voxel": the card wins
    aligned.fit(ds["train"], seed=0, val=ds["val"], epochs=1, batch_size=32, progress=False)
    assert aligned.card["input_frame"] == "sensor-aligned"
    aligned.save(tmp_path / "ckpt")
    back = load("baselines/pointnet", weights=str(tmp_path / "ckpt" / "weights-small.pt"), input_frame="voxel")
    assert back.network_config.input_frame == "sensor-aligned"
    np.testing.assert_allclose(
        back.predict(turned_batch).translation, aligned.predict(turned_batch).translation, atol=1e-6
    )


def test_train_on_the_first_tasks_of_the_split_records_it_and_names_a_bad_count(tmp_path):
    shadowed_dataset(tmp_path / "d.h5", n_train=80, n_val=20, n_test=4, seed=6)
    card = train(
        "baselines/pointnet",
        tmp_path / "d.h5",
        seed=0,
        epochs=1,
        out=tmp_path / "ckpt",
        progress=False,
        max_train_tasks=40,
    )
    assert card["train_tasks"] == 40 and card["max_train_tasks"] == 40
    assert json.loads((tmp_path / "ckpt" / "card-small.json").read_text())["max_train_tasks"] == 40
    with pytest.raises(ValueError, match=r"max_train_tasks must be in 1\.\.80 .*got 81"):
        train("baselines/pointnet", tmp_path / "d.h5", epochs=1, out=tmp_path / "x", progress=False, max_train_tasks=81)
