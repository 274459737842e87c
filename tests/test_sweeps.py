"""Sweeps (findings d, e): the shipped sweep recipes vary one field; run_sweep's rows; the plot and the files."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from voxbench.recipes import load_recipe, parse_recipe
from voxbench.plots.tables import plot_sweep
from voxbench.scan.sweeps import SWEEPS, run_sweep, sweep_markdown, swept_parameter, write_sweep

GENERATORS = Path(__file__).resolve().parents[1] / "generators"
EXPECTED = {
    "speed": ("scene.speed_mps", [5.0, 10.0, 20.0, 30.0]),
    "foliage": ("scene.params.leaf_size_m", [0.15, 0.30, 0.45, 0.60]),
}


@pytest.mark.parametrize("quick", [False, True], ids=["full", "mini"])
@pytest.mark.parametrize("name", list(SWEEPS))
def test_shipped_sweep_recipes_differ_only_in_the_swept_field(name, quick):
    paths = SWEEPS[name].recipe_paths(GENERATORS, quick=quick)
    field, values = swept_parameter(paths)
    assert (field, values) == EXPECTED[name]
    for p in paths:
        r = load_recipe(p)
        assert r.dataset.name == p.stem and r.scene.generator == "forest" and r.scene.compensation == "ego"
        assert set(r.split_sizes) == {"test"}  # no train or val
        assert r.split_sizes["test"] == (100 if not quick else r.scene.frames_per_sequence)  # 4 sequences of 25
        assert r.scene.speed_mps[0] == r.scene.speed_mps[1]  # constant speed


def test_a_sweep_has_100_frames_a_setting_and_its_quick_run_two():
    for spec in SWEEPS.values():
        for p in spec.recipe_paths(GENERATORS):
            assert load_recipe(p).splits.test == 100  # the interval of a ratio to 2-sigma needs them
        for p in spec.recipe_paths(GENERATORS, quick=True):
            assert load_recipe(p).splits.test == 2


def _variant(old: str, new: str):
    text = (GENERATORS / "forest-speed-05-mini.toml").read_text()
    assert old in text
    return parse_recipe(text.replace(old, new), path=f"{new}.toml")


def test_recipes_differing_in_two_fields_or_none_are_refused():
    base = load_recipe(GENERATORS / "forest-speed-05-mini.toml")
    two = _variant("speed_mps = [5.0, 5.0]", "speed_mps = [9.0, 9.0]\nstart_s = 2.0")
    with pytest.raises(ValueError, match=r"differ in 2 fields \(scene\.speed_mps, scene\.start_s\)"):
        swept_parameter([base, two])
    with pytest.raises(ValueError, match="differ in no field"):
        swept_parameter([base, _variant('name = "forest-speed-05-mini"', 'name = "other"')])
    with pytest.raises(ValueError, match=r"scene\.speed_mps = \(4\.0, 9\.0\) is not one number"):
        swept_parameter([base, _variant("speed_mps = [5.0, 5.0]", "speed_mps = [4.0, 9.0]")])


def d2d_itself(batch):
    """A translation 'estimator' that returns the D2D estimate: its monitor statistic is 0, it rejects nothing."""
    return np.asarray(batch.d2d_full, dtype=np.float64)


@pytest.fixture(scope="module")
def sweep():
    paths = [GENERATORS / "forest-speed-05-mini.toml", GENERATORS / "forest-speed-30-mini.toml"]
    return run_sweep(paths, estimator=d2d_itself, max_frames=2, check_regeneration=False)


def test_run_sweep_gives_a_row_per_value_and_method_with_finite_figures(sweep):
    assert list(zip(sweep["value"], sweep["method"])) == [
        (v, m) for v in (5.0, 30.0) for m in ("none", "2sigma", "2sigma+dnn", "oracle")
    ]
    assert (sweep["parameter"] == "scene.speed_mps").all() and (sweep["frames"] == 2).all()
    for col in ("rms_forward_m", "rms_forward_m_low", "rms_forward_m_high", "rms_translation_m", "rejected_share"):
        assert np.isfinite(sweep[col]).all(), col
    assert (sweep["rms_forward_m_low"] <= sweep["rms_forward_m"]).all()
    assert (sweep["rms_forward_m"] <= sweep["rms_forward_m_high"]).all()
    assert (sweep["rms_forward_m"] <= sweep["rms_translation_m"]).all()
    assert (sweep.loc[sweep["method"] == "none", "rejected_share"] == 0).all()
    assert (sweep.loc[sweep["method"] == "oracle", "rejected_share"] > 0).all()
    assert sweep.attrs["notes"] == []


def test_rms_and_ratios_are_those_of_the_frame_errors(sweep):
    frames = pd.DataFrame(sweep.attrs["frames"])
    for v in (5.0, 30.0):
        f = frames[frames["value"] == v]
        e = {
            m: f.loc[f["method"] == m].sort_values("frame")["forward_m"].to_numpy()
            for m in ("none", "2sigma", "oracle")
        }
        row = sweep[(sweep["value"] == v) & (sweep["method"] == "oracle")].iloc[0]
        assert row["rms_forward_m"] == pytest.approx(np.sqrt(np.mean(e["oracle"] ** 2)), rel=1e-12)
        assert row["ratio_to_none"] == pytest.approx(
            np.sqrt(np.sum(e["oracle"] ** 2) / np.sum(e["none"] ** 2)), rel=1e-12
        )
        assert row["ratio_to_2sigma"] == pytest.approx(
            np.sqrt(np.sum(e["oracle"] ** 2) / np.sum(e["2sigma"] ** 2)), rel=1e-12
        )
        none = sweep[(sweep["value"] == v) & (sweep["method"] == "none")].iloc[0]
        assert np.isnan(none["ratio_to_none"])


def test_a_dnn_that_agrees_with_d2d_leaves_the_2sigma_row_unchanged(sweep):
    two = sweep[sweep["method"] == "2sigma"].reset_index(drop=True)
    dnn = sweep[sweep["method"] == "2sigma+dnn"].reset_index(drop=True)
    for col in ("rms_forward_m", "rms_translation_m", "rejected_share"):
        np.testing.assert_array_equal(dnn[col], two[col])
    np.testing.assert_allclose(dnn["ratio_to_2sigma"], 1.0, rtol=1e-12)


def test_without_an_estimator_the_dnn_row_is_left_out_and_said_so():
    df = run_sweep(
        [GENERATORS / "forest-foliage-15cm-mini.toml", GENERATORS / "forest-foliage-60cm-mini.toml"],
        methods=("none", "2sigma+dnn"),
        max_frames=1,
        check_regeneration=False,
    )
    assert list(df["method"]) == ["none", "none"] and list(df["value"]) == [0.15, 0.60]
    assert "2sigma+dnn row is left out" in df.attrs["notes"][0]
    with pytest.raises(ValueError, match="unknown method 'ransac'"):
        run_sweep(
            [GENERATORS / "forest-speed-05-mini.toml", GENERATORS / "forest-speed-30-mini.toml"], methods=("ransac",)
        )


def test_plot_and_files_are_written(sweep, tmp_path):
    png = plot_sweep(sweep, tmp_path / "plot" / "speed.png", "sensor speed (m/s)")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    paths = write_sweep(sweep, tmp_path / "out", SWEEPS["speed"], quick=True)
    assert sorted(p.name for p in paths.values()) == ["speed-frames.csv", "speed.csv", "speed.md", "speed.png"]
    back = pd.read_csv(paths["csv"])
    np.testing.assert_allclose(back["rms_forward_m"], sweep["rms_forward_m"], rtol=1e-12)
    assert len(pd.read_csv(paths["frames"])) == 2 * 2 * 4  # values x frames x methods
    md = paths["md"].read_text()
    assert "![Speed sweep (quick: -mini recipes)](speed.png)" in md
    for m in ("none", "2sigma", "2sigma+dnn", "oracle"):
        assert f"| {m} " in md
    assert sweep_markdown(sweep, title="t").count("forest-speed-30-mini") == 4


def test_sweep_dnn_takes_the_checkpoint_that_names_the_base_dataset(tmp_path, monkeypatch):
    from voxbench.data import open_dataset
    from voxbench.estimators import DatasetIdentity, load
    from voxbench.generate import default_output
    from voxbench.leaderboard.sweeps import sweep_dnn

    monkeypatch.setenv("VOXBENCH_DATA_DIR", str(tmp_path / "data"))
    text = (GENERATORS / "forest-mini.toml").read_text()
    for old, new in (("train = 6", "train = 1"), ("val = 2", "val = 1"), ("test = 4", "test = 0")):
        assert old in text
        text = text.replace(old, new)
    base = tmp_path / "forest-mini.toml"
    base.write_text(text)
    checkpoints = tmp_path / "checkpoints"
    dnn, note = sweep_dnn(base, checkpoints=checkpoints)  # no dataset: nothing made, said
    assert dnn is None and "is not generated" in note and not default_output(load_recipe(base)).exists()
    dnn, note = sweep_dnn(base, checkpoints=checkpoints, generate=True)  # a dataset, no checkpoint names it
    assert dnn is None and "no checkpoint trained on voxbench/forest-mini-v3" in note and "trains nothing" in note
    with open_dataset(default_output(load_recipe(base))) as ds:
        identity = DatasetIdentity.of(ds)
    net = load("baselines/pointnet", weights=None)
    net.save(
        checkpoints / "forest-mini", card={"dataset_id": identity.dataset_id, "content_hash": identity.content_hash}
    )
    dnn, note = sweep_dnn(base, checkpoints=checkpoints)
    assert dnn is not None and np.isfinite(dnn.threshold_m) and dnn.threshold_m > 0
    assert str(checkpoints / "forest-mini") in note and f"{dnn.threshold_m:.3f} m picked for 5% false alarms" in note
