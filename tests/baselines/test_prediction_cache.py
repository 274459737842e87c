"""The leaderboard's predictions cache (voxbench.leaderboard.cache): read back bit for bit, recomputed when what
the predictions depend on changes, off with an empty VOXBENCH_CACHE_DIR; and the hybrid filter on cached
translations, equal to running its network."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from _baseline_data import shadowed_dataset
from voxbench.estimators import Prediction, baseline_module, load, predict_split
from voxbench.leaderboard import cache

hf = baseline_module("baselines/hybrid_filter")


class CountingNet:
    """A trained 'network' whose weights file holds a scale: translation = scale * d2d_sampled; counts its calls."""

    context = "voxel"
    name = "counting-net"

    def __init__(self, weights_path):
        self.weights_path, self.trained, self.calls = weights_path, True, 0

    def predict(self, batch):
        self.calls += 1
        scale = float(self.weights_path.read_text())
        return Prediction(translation=scale * batch.d2d_sampled)


@pytest.fixture
def split(tmp_path):
    return shadowed_dataset(tmp_path / "ds.h5", n_train=4, n_val=40, n_test=300, n_points=8)["test"]


def test_translations_are_read_back_bit_for_bit_and_recomputed_when_the_weights_or_data_change(
    split, tmp_path, monkeypatch
):
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", str(tmp_path / "cache"))
    weights = tmp_path / "weights.txt"
    weights.write_text("0.5")
    net = CountingNet(weights)
    first = cache.cached_translations(net, split, split_name="test", content_hash="abc")
    calls = net.calls
    assert calls >= 1 and first.dtype == np.float64 and first.shape == (len(split), 3)
    np.testing.assert_array_equal(first, predict_split(net, split).translation)
    net.calls = 0
    again = cache.cached_translations(net, split, split_name="test", content_hash="abc")
    assert net.calls == 0 and np.array_equal(again, first)  # read back, the network not run
    assert len(list((tmp_path / "cache" / "predictions").glob("*.npy"))) == 1
    cache.cached_translations(net, split, split_name="test", content_hash="abd")  # another file scored
    assert net.calls == calls
    weights.write_text("0.25")  # retrained weights: a new key
    other = cache.cached_translations(net, split, split_name="test", content_hash="abc")
    assert net.calls == 2 * calls and np.array_equal(other, first / 2)
    for entry in (tmp_path / "cache" / "predictions").glob("*.npy"):  # a damaged entry is computed again
        entry.write_bytes(b"not an array")
    assert np.array_equal(cache.cached_translations(net, split, split_name="test", content_hash="abc"), other)
    assert net.calls == 3 * calls


def test_an_untrained_network_or_an_empty_cache_variable_is_not_cached(split, tmp_path, monkeypatch):
    weights = tmp_path / "weights.txt"
    weights.write_text("1.0")
    net = CountingNet(weights)
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", "")
    cache.cached_translations(net, split, split_name="test", content_hash="abc")
    assert cache.predictions_dir() is None
    monkeypatch.setenv("VOXBENCH_CACHE_DIR", str(tmp_path / "cache"))
    net.trained = False
    assert cache.prediction_key(net, "test", "abc") is None
    cache.cached_translations(net, split, split_name="test", content_hash="abc")
    assert not (tmp_path / "cache" / "predictions").exists()
    net.trained = True
    assert cache.prediction_key(net, "test", "abc") != cache.prediction_key(net, "val", "abc")


def test_the_hybrid_filter_on_known_translations_is_the_filter_running_its_network(tmp_path):
    ds = shadowed_dataset(tmp_path / "ds.h5", n_train=20, n_val=60, n_test=50, n_points=8)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*untrained")
        net = load("baselines/mean_d2d", source="d2d_sampled")
        ran = hf.HybridFilter(net)
        ran.fit(ds["train"], val=ds["val"], train_network=False, progress=False)
        given = hf.HybridFilter(net)
        val_x = predict_split(net, ds["val"]).translation
        given.fit(ds["train"], val=ds["val"], train_network=False, progress=False, val_translation=val_x)
    assert given.threshold_m == ran.threshold_m and given.card == ran.card
    test_x = predict_split(net, ds["test"]).translation
    tasks = ds["test"].batch(np.arange(len(ds["test"])))
    np.testing.assert_array_equal(
        given.predict_from(test_x, tasks).bias_score, predict_split(ran, ds["test"]).bias_score
    )
    with pytest.raises(ValueError, match="val_translation needs the val split"):
        given.fit(ds["train"], train_network=False, progress=False, val_translation=val_x)
